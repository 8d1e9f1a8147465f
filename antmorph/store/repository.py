"""The run store: the one object the run loop, the CLI and the reports open.

:class:`RunStore` is the repositories of runs (:mod:`antmorph.store.runs`), evaluations
(:mod:`antmorph.store.evaluations`) and database administration (:mod:`antmorph.store.admin`)
mixed into one class over one :class:`~antmorph.store.database.Database`, which owns the engine
and the transaction policy. Mixins rather than one object per repository because the three
share their helpers (run records, blob and holder checks, all on
:class:`~antmorph.store.runs.RunRepository`) and callers use one flat set of methods; each
repository also works on its own over a Database. The studies of a database are
:class:`antmorph.store.studies.StudyStore`, over a Database of its own or this store's.

Each method is one transaction. Writes take SQLite's write lock up front (``BEGIN IMMEDIATE``);
reads are deferred transactions, which in WAL mode see one consistent snapshot and never block
the writer (on PostgreSQL: REPEATABLE READ, READ ONLY). Under :meth:`RunStore.reading` every read
shares one such transaction, so a command that reads several things sees them as of one moment.
A generation, its checkpoint, its merge and the heartbeat commit together or not at all, so the
last checkpoint is always the last committed generation. Every blob is checked against its
CRC-32 when it is read (:mod:`antmorph.store.integrity`), and a run is written only by the
process that holds it (:mod:`antmorph.store.liveness`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy.engine import URL, Engine

from antmorph.store.admin import AdminRepository
from antmorph.store.database import Database
from antmorph.store.engine import database_url, sqlite_file
from antmorph.store.errors import StoreError
from antmorph.store.evaluations import EvaluationRepository
from antmorph.store.runs import DEFAULT_STALE_AFTER_S

__all__ = ["DEFAULT_STALE_AFTER_S", "RunStore", "check_database_file"]


def check_database_file(path: Path) -> None:
    """A SQLite database is a regular file, or a path where one can be made: SQLite opening a
    FIFO waits for a writer forever, and a device or a socket is no database. A StoreError in
    one line for anything else that exists there (a directory is the caller's to explain)."""
    if path.exists() and not path.is_file() and not path.is_dir():
        raise StoreError(
            f"{path} is not a regular file (a pipe, a device or a socket): give a database file"
        )


class RunStore(AdminRepository, EvaluationRepository):
    """Every run, generation, checkpoint, merge, assignment and evaluation of one database.

    ``target`` is a path, a SQLAlchemy URL, or ``None`` for ``$ANTMORPH_DB`` / ``./antmorph.db``.
    With ``create=False`` a missing database is an error instead of a new file (for commands
    that only read). The store pickles as its URL: a child process reconnects on its own.
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | URL | None = None,
        *,
        create: bool = True,
        stale_after_s: float = DEFAULT_STALE_AFTER_S,
    ) -> None:
        path = sqlite_file(database_url(target))
        if path is not None:
            check_database_file(path)
        super().__init__(Database(target, create=create), stale_after_s=stale_after_s)

    @property
    def _engine(self) -> Engine:
        """The database's engine (tests reach under the store with it)."""
        return self.db.engine

    def __getstate__(self) -> dict[str, Any]:
        return {"url": self.url, "stale_after_s": self.stale_after_s}

    def __setstate__(self, state: dict[str, Any]) -> None:
        type(self).__init__(self, state["url"], create=False, stale_after_s=state["stale_after_s"])

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.db.close()

    @contextmanager
    def reading(self) -> Iterator[RunStore]:
        """Every read of the store in this block shares one read transaction: one snapshot.

        A command that reads a run's row, its generations and its checkpoint sees them as of one
        moment, however a run writes meanwhile (SQLite: one deferred transaction in WAL mode;
        PostgreSQL: REPEATABLE READ, READ ONLY). Reentrant; writes inside it are refused.
        """
        with self.db.reading():
            yield self
