"""The admin repository: what ``antmorph rm``, ``rename``, ``tag``, ``note``, ``runs`` and
``db check`` / ``db backup`` do to a database.

:class:`AdminRepository` adds to :class:`~antmorph.store.runs.RunRepository`:

- :meth:`~AdminRepository.delete_runs` (runs with their branches and everything stored for
  them, in one transaction; a running run is refused and nothing is deleted);
- :meth:`~AdminRepository.rename_run`, :meth:`~AdminRepository.tag_run`,
  :meth:`~AdminRepository.note_run`;
- :meth:`~AdminRepository.find_runs` (:meth:`~antmorph.store.runs.RunRepository.list_runs`
  narrowed by state, preset, tags and a name pattern);
- :meth:`~AdminRepository.check` (every problem in the database, one line each) and
  :meth:`~AdminRepository.backup` (a consistent single-file copy of a SQLite database while
  runs write).

:func:`summary_differences` is what a generation's summary columns (``fitness_mean``, ``…_max``,
``…_min``, ``…_std``, ``nonfinite_count``) hold that its fitness vector does not give: they carry
no checksum, and ``runs``' best mean and the report's curves are drawn from them. ``db check``
compares every generation's; ``antmorph verify`` those of the runs it replays.
"""

from __future__ import annotations

import fnmatch
import math
import os
import sqlite3
import time
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy.orm import Session

from antmorph import interrupts
from antmorph.store import arrays, integrity, validity
from antmorph.store.engine import BUSY_TIMEOUT_S, open_sqlite_read_only, sqlite_file
from antmorph.store.errors import (
    InvalidRunNameError,
    RunInProgressError,
    RunOfAStudyError,
    StoreError,
)
from antmorph.store.models import (
    CheckpointRow,
    EvaluationBatchRow,
    EvaluationRow,
    GenerationRow,
    MergeEventRow,
    RuleAssignmentRow,
    RunRow,
    RunTagRow,
    StudyRow,
    StudyTaskRow,
)
from antmorph.store.records import RunInfo, RunStatus, RunSummary
from antmorph.store.runs import RunRepository, check_name, fitness_summary

MAX_TAG_LENGTH = 64

SUMMARY_COLUMNS = ("fitness_mean", "fitness_max", "fitness_min", "fitness_std", "nonfinite_count")
"""A generation's columns derived from its fitness vector, as ``record_generation`` writes them."""


class AdminRepository(RunRepository):
    """Deleting, renaming, labelling, finding, checking and backing up runs (module docstring)."""

    def delete_runs(
        self, refs: Sequence[int | str], *, confirmed: Collection[int] | None = None
    ) -> list[RunInfo]:
        """Delete runs, their branches (whose history starts in them) and everything stored for
        them, in one transaction; returns what was deleted. A running run is refused (its
        holder is alive on this host, or on another its heartbeat is fresh), and nothing is
        deleted then. Other runs are not touched. ``confirmed``: the ids the user agreed to
        delete; a branch started since is refused, not deleted unasked."""
        now = time.time()
        with self.db.transaction() as session:
            doomed: dict[int, RunRow] = {}
            for ref in refs:
                run = RunRow.find_or_raise(session, ref, self.location, for_update=True)
                for member in (run, *RunRow.descendants(session, run.id)):
                    doomed[member.id] = member
            unasked = sorted(set(doomed) - set(confirmed)) if confirmed is not None else []
            if unasked:
                listed = ", ".join(f"{i} {doomed[i].name!r}" for i in unasked)
                raise RunInProgressError(
                    f"branched since you were asked: {listed}; nothing deleted (run the "
                    "command again to be asked about every branch)"
                )
            for run in doomed.values():
                if run.status == RunStatus.RUNNING.value:
                    self._refuse_if_held(run, now, force=False, verb="delete")
            deleted = [self._run_info(run, now) for run in sorted(doomed.values(), key=_id)]
            ids = list(doomed)
            batches = sa.select(EvaluationBatchRow.id).where(EvaluationBatchRow.run_id.in_(ids))
            session.execute(sa.delete(EvaluationRow).where(EvaluationRow.batch_id.in_(batches)))
            session.execute(
                sa.update(RunRow)
                .where(RunRow.id.in_(ids))
                .values(parent_run_id=None, branched_from_merge_id=None)
            )
            for model in (
                EvaluationBatchRow,
                MergeEventRow,
                CheckpointRow,
                RuleAssignmentRow,
                GenerationRow,
                RunTagRow,
            ):
                session.execute(sa.delete(model).where(model.run_id.in_(ids)))
            session.execute(sa.delete(RunRow).where(RunRow.id.in_(ids)))
            session.expunge_all()
            return deleted

    def rename_run(self, ref: int | str, name: str) -> RunInfo:
        """Give a run a new (unique, not all-digit) name."""
        check_name(name)
        with self.db.transaction() as session:
            run = RunRow.find_or_raise(session, ref, self.location, for_update=True)
            if run.name != name:
                planned = _planned_by(session, run.name)
                if planned is not None:
                    raise RunOfAStudyError(
                        f"run {run.id} ({run.name}) is {planned}, which finds it by this name "
                        "(renamed, `study run` would train it again and `study report` miss "
                        "it); tag or note it instead"
                    )
                self._require_free_name(session, name)
                run.name = name
            return self._run_info(run, time.time())

    def tag_run(
        self, ref: int | str, add: Sequence[str] = (), remove: Sequence[str] = ()
    ) -> RunInfo:
        """Add and remove labels on a run; returns it with its tags."""
        for tag in add:
            _check_tag(tag)
        with self.db.transaction() as session:
            run = RunRow.find_or_raise(session, ref, self.location, for_update=True)
            have = {tag.tag: tag for tag in run.tags}
            for tag in remove:
                if tag in have:
                    run.tags.remove(have.pop(tag))
            for tag in add:
                if tag not in have:
                    have[tag] = RunTagRow(tag=tag)
                    run.tags.append(have[tag])
            session.flush()
            return self._run_info(run, time.time())

    def note_run(self, ref: int | str, note: str | None) -> RunInfo:
        """Set (or with ``None`` or "" clear) a run's free-text note."""
        with self.db.transaction() as session:
            run = RunRow.find_or_raise(session, ref, self.location, for_update=True)
            run.note = note or None
            return self._run_info(run, time.time())

    def find_runs(
        self,
        *,
        states: Sequence[str] = (),
        presets: Sequence[str] = (),
        tags: Sequence[str] = (),
        name: str | None = None,
        damaged: list[str] | None = None,
    ) -> list[RunSummary]:
        """:meth:`list_runs` narrowed: any of ``states`` (STALE included) and ``presets``, every
        one of ``tags``, and names matching the shell pattern ``name`` (``*``, ``?``, ``[…]``).
        ``damaged`` as for :meth:`list_runs`."""
        wanted = {state.upper() for state in states}
        return [
            summary
            for summary in self.list_runs(damaged=damaged)
            if (not wanted or summary.run.state in wanted)
            and (not presets or summary.run.preset in presets)
            and set(tags) <= set(summary.run.tags)
            and (name is None or fnmatch.fnmatchcase(summary.run.name, name))
        ]

    # -- database maintenance -------------------------------------------------------------------

    def check(self, network_of: validity.NetworkOf | None = None) -> list[str]:
        """Every problem in the database, one line each; empty when it is sound.

        ``network_of(config, seed)`` reads a run's config into its network (``antmorph db
        check`` passes :func:`antmorph.evolution.checkpoints.initial_network`); without it
        configs and blob shapes are not checked, only the JSON and the checksums.

        Each blob against its checksum (one blob in memory at a time); each generation's
        summary columns against its fitness vector (:func:`summary_differences`); what readers
        rely on beyond that (:mod:`antmorph.store.validity`: JSON objects that parse, a config
        that is a RunConfig and matches its hash, every generation from the first to the last
        with the latest checkpoint, blob shapes that fit the config, states without NaN); and
        on SQLite the file's own structure (``PRAGMA integrity_check``) and its foreign keys.
        """
        problems: list[str] = []
        with self.db.reading(), self.db.transaction(write=False) as session:
            names = dict(session.execute(sa.select(RunRow.id, RunRow.name)).all())
            problems.extend(validity.json_problems(session, self.location, names))
            for run in session.execute(sa.select(*validity.RUN_COLUMNS).order_by(RunRow.id)):
                problems.extend(validity.run_problems(session, self.location, run, network_of))
            tables = {
                model.__tablename__: model
                for model in (GenerationRow, CheckpointRow, RuleAssignmentRow, MergeEventRow)
            }
            for table, columns in integrity.BLOBS.items():
                model = tables[table]
                assert isinstance(model.__table__, sa.Table)  # declared by a class: a Table
                keys = list(model.__table__.primary_key.columns)
                position = [c for c in ("generation", "version") if c in model.__table__.c]
                for key in session.execute(sa.select(*keys).order_by(*keys)).all():
                    blobs = [model.__table__.c[name] for name in columns] + [
                        model.__table__.c[integrity.checksum_column(name)] for name in columns
                    ]
                    query = sa.select(
                        model.__table__.c.run_id,
                        *(model.__table__.c[name] for name in position),
                        *blobs,
                    ).where(*(column == value for column, value in zip(keys, key)))
                    rows = session.execute(query).all()
                    for problem in integrity.scan_rows(rows, table, names):
                        problems.append(problem.message(self.location, hint=False))
            problems.extend(_summary_problems(session, self.location, names))
            if self.db.engine.dialect.name == "sqlite":
                connection = session.connection()
                for (result,) in connection.exec_driver_sql("PRAGMA integrity_check"):
                    if result != "ok":
                        problems.append(f"{self.location}: SQLite integrity check: {result}")
                for row in connection.exec_driver_sql("PRAGMA foreign_key_check"):
                    problems.append(
                        f"{self.location}: table {row[0]} row {row[1]} refers to a missing "
                        f"row of {row[2]}"
                    )
        return problems

    def backup(self, destination: str | os.PathLike[str]) -> int:
        """A consistent single-file copy of a SQLite database, while runs write; returns its
        size in bytes. SQLite's online backup copies one snapshot; the copy is then switched out
        of WAL mode, so it is one self-contained file, and checked before it is kept.

        The source is opened as any reader is (:func:`_backup_source`), never ``immutable``: a
        writer that starts during the copy would otherwise fold its WAL into pages being copied.
        The copy is one backup step, inside one read transaction: the writers' checkpoints
        cannot move past it, and their new commits are simply not in the copy."""
        path = sqlite_file(self.url)
        if path is None:
            raise StoreError(
                f"antmorph db backup copies SQLite files; back up {self.location} with the "
                "server's tools (pg_dump)"
            )
        target = os.path.abspath(os.fspath(destination))
        if os.path.exists(target):
            raise StoreError(f"{target} exists; antmorph db backup never overwrites a file")
        partial = f"{target}.partial"
        source = self._backup_source(path)
        try:
            copy = sqlite3.connect(partial)
            try:
                source.backup(copy, pages=-1)  # one step: one snapshot, never restarted
                copy.execute("PRAGMA journal_mode=DELETE")
                verdict = copy.execute("PRAGMA integrity_check").fetchone()[0]
                orphans = copy.execute("PRAGMA foreign_key_check").fetchall()
            finally:
                copy.close()
            if verdict != "ok":
                raise StoreError(f"the copy of {self.location} failed its check: {verdict}")
            if orphans:
                raise StoreError(
                    f"the copy of {self.location} failed its check: table {orphans[0][0]} row "
                    f"{orphans[0][1]} refers to a missing row of {orphans[0][2]}"
                )
            interrupts.safe_point()  # told to stop meanwhile: no backup file, as after Ctrl-C
            os.replace(partial, target)
        except sqlite3.Error as error:
            raise StoreError(f"cannot back up {self.location} to {target}: {error}") from error
        finally:
            source.close()
            for leftover in (partial, f"{partial}-journal"):
                if os.path.exists(leftover):
                    os.remove(leftover)
        return os.path.getsize(target)

    def _backup_source(self, path: Path) -> sqlite3.Connection:
        """A connection that reads the file as every reader does, with WAL locks: it sees one
        committed state however writers commit and checkpoint meanwhile. In a directory this
        process cannot write, no ``-shm`` (the locks) can be made: it is the read-only
        connection every read there uses, which is a snapshot only while nobody writes."""
        if self.read_only:
            connection = open_sqlite_read_only(path)
            assert connection is not None  # the store's own file: a SQLite one
            return connection
        return sqlite3.connect(path, timeout=BUSY_TIMEOUT_S)


def summary_differences(
    fitness: np.ndarray, stored: Mapping[Any, Any]
) -> list[tuple[str, Any, Any]]:
    """``(column, stored, derived)`` for each of :data:`SUMMARY_COLUMNS` whose stored value is
    not what ``fitness`` gives, computed as ``record_generation`` computes it (so equal means
    the same float64; NULL, read as NaN or ``None``, matches a summary of no finite value)."""
    derived = fitness_summary(fitness)
    return [
        (column, stored[column], derived[column])
        for column in SUMMARY_COLUMNS
        if not _same_summary(stored[column], derived[column])
    ]


def _same_summary(stored: Any, derived: Any) -> bool:
    def missing(value: Any) -> bool:
        return value is None or (isinstance(value, float) and math.isnan(value))

    if missing(stored) or missing(derived):
        return missing(stored) and missing(derived)
    return bool(stored == derived)


def _summary_problems(session: Session, location: str, names: dict[int, str]) -> Iterator[str]:
    """One line for each generation whose summary columns are not what its fitness vector
    gives; a vector that fails its checksum, or holds no whole float64 value, is named
    elsewhere already (its summaries would only repeat that)."""
    columns = [GenerationRow.__table__.c[name] for name in SUMMARY_COLUMNS]
    keys = session.execute(
        sa.select(GenerationRow.run_id, GenerationRow.generation).order_by(
            GenerationRow.run_id, GenerationRow.generation
        )
    ).all()
    for run_id, generation in keys:
        row = session.execute(
            sa.select(GenerationRow.fitness, GenerationRow.fitness_crc32, *columns).where(
                GenerationRow.run_id == run_id, GenerationRow.generation == generation
            )
        ).one()
        size = len(row.fitness or b"")
        if not integrity.matches(row.fitness, row.fitness_crc32) or size == 0 or size % 8:
            continue
        found = summary_differences(arrays.decode_float64(row.fitness), row._mapping)
        if not found:
            continue
        what, stored, derived = zip(*found)
        yield (
            f"damaged data in {location}: generations.{_and(what)} of run "
            f"{names.get(run_id)!r} (id {run_id}), generation {generation}, "
            f"{'is' if len(found) == 1 else 'are'} {_and(map(_shown, stored))} where its "
            f"fitness vector gives {_and(map(_shown, derived))}"
        )


def _and(words: Iterable[str]) -> str:
    """'a', 'a and b', 'a, b and c'."""
    words = list(words)
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"


def _shown(value: Any) -> str:
    return "NULL" if value is None else repr(value)


def _id(run: RunRow) -> int:
    return run.id


def _check_tag(tag: str) -> None:
    from antmorph.text import name_problem, shown

    if not tag or name_problem(tag, "a tag") is not None or len(tag) > MAX_TAG_LENGTH:
        raise InvalidRunNameError(
            f"a tag is 1 to {MAX_TAG_LENGTH} characters without surrounding spaces or control "
            f"characters, got {shown(tag)}"
        )


def _planned_by(session: Session, name: str) -> str | None:
    """Which study task's run or branch ``name`` is ("task run/abcd/s0 of study 'medium'"), or
    None: a study finds its runs by the names its plan gives them."""
    tasks = session.execute(
        sa.select(StudyRow.name, StudyTaskRow.key, StudyTaskRow.spec)
        .join(StudyRow, StudyRow.id == StudyTaskRow.study_id)
        .where(StudyTaskRow.kind.in_(("run", "branch")))
    )
    for study, key, spec in tasks:
        if spec.get("name") == name:
            return f"task {key} of study {study!r}"
    return None
