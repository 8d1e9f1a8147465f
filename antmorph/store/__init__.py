"""The run database: every run, generation, checkpoint, merge, assignment and evaluation.

Open it with :class:`RunStore` (a path, a SQLAlchemy URL, or ``$ANTMORPH_DB`` /
``./antmorph.db``), its studies with :class:`StudyStore`; bring an older database forward with
:func:`upgrade`. The schema and how to query it without antmorph are in ``docs/database.md``.

The files: ``database.py`` (:class:`Database`: the engine, sessions and the one transaction
policy), the repositories over it (``runs.py``: runs, generations, checkpoints, merges, sessions
and holders; ``evaluations.py``: protocols and evaluations; ``admin.py``: rm, rename, tag,
note, find, check, backup; ``studies.py``: studies and their tasks), ``repository.py``
(:class:`RunStore`, the first three mixed into one class), ``models.py`` (the tables, as
``...Row`` classes), ``records.py`` (what goes in and comes out, a study's plan included),
``schema.py`` (opening, checking and upgrading the schema), ``migrations/`` (each schema step,
with the tables it touches frozen at its revision), ``engine.py`` (URLs and connection
settings), and the helpers ``arrays``, ``integrity``, ``validity``, ``liveness``,
``provenance`` and ``errors``.
"""

from __future__ import annotations

import os

from sqlalchemy.engine import URL

from antmorph.store.arrays import decode_array, decode_float64, encode_array, encode_float64
from antmorph.store.database import Database
from antmorph.store.engine import DATABASE_ENV, DEFAULT_DATABASE, database_url
from antmorph.store.errors import (
    CorruptBlobError,
    DamagedRecordError,
    DuplicateRunNameError,
    InvalidRunNameError,
    MissingDatabaseError,
    NotAnAntmorphDatabaseError,
    ReadOnlyDatabaseError,
    RunDeletedError,
    RunFinishedError,
    RunInProgressError,
    RunOfAStudyError,
    RunTakenOverError,
    SchemaTooNewError,
    SchemaTooOldError,
    StoreError,
    UnknownMergeEventError,
    UnknownRunError,
)
from antmorph.store.provenance import collect_provenance, config_hash, version_differences
from antmorph.store.records import (
    STALE,
    BranchPoint,
    BranchStart,
    Checkpoint,
    EvaluationBatch,
    EvaluationEpisode,
    GenerationCurves,
    GenerationRecord,
    Lineage,
    MergeEvent,
    MergeRecord,
    ProvenanceRecord,
    RunInfo,
    RunStatus,
    RunSummary,
    StoredProtocol,
)
from antmorph.store.repository import DEFAULT_STALE_AFTER_S, RunStore
from antmorph.store.schema import SCHEMA_VERSION, upgrade_database
from antmorph.store.studies import (
    StudyInfo,
    StudyStore,
    TaskInfo,
    TaskLostError,
    TaskState,
    UnknownStudyError,
)


def upgrade(target: str | os.PathLike[str] | URL | None = None) -> tuple[int, int]:
    """``antmorph db upgrade``: bring a database to the current schema; (old, new) versions."""
    return upgrade_database(database_url(target))


__all__ = [
    "DATABASE_ENV",
    "DEFAULT_DATABASE",
    "DEFAULT_STALE_AFTER_S",
    "SCHEMA_VERSION",
    "STALE",
    "BranchPoint",
    "BranchStart",
    "Checkpoint",
    "CorruptBlobError",
    "DamagedRecordError",
    "Database",
    "DuplicateRunNameError",
    "EvaluationBatch",
    "EvaluationEpisode",
    "GenerationCurves",
    "GenerationRecord",
    "InvalidRunNameError",
    "RunOfAStudyError",
    "Lineage",
    "MergeEvent",
    "MergeRecord",
    "MissingDatabaseError",
    "NotAnAntmorphDatabaseError",
    "ProvenanceRecord",
    "ReadOnlyDatabaseError",
    "RunDeletedError",
    "RunFinishedError",
    "RunInProgressError",
    "RunTakenOverError",
    "RunInfo",
    "RunStatus",
    "RunStore",
    "RunSummary",
    "SchemaTooNewError",
    "SchemaTooOldError",
    "StoreError",
    "StoredProtocol",
    "StudyInfo",
    "StudyStore",
    "TaskInfo",
    "TaskLostError",
    "TaskState",
    "UnknownMergeEventError",
    "UnknownRunError",
    "UnknownStudyError",
    "collect_provenance",
    "config_hash",
    "database_url",
    "decode_array",
    "decode_float64",
    "encode_array",
    "encode_float64",
    "upgrade",
    "version_differences",
]
