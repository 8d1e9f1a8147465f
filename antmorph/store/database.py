"""One open database: its engine, its sessions and the one place that commits and rolls back.

Every repository (:mod:`antmorph.store.runs`, :mod:`~antmorph.store.evaluations`,
:mod:`~antmorph.store.admin`, :mod:`~antmorph.store.studies`) runs each of its operations in
one :meth:`Database.transaction`:

- a write (``write=True``) takes SQLite's write lock up front (``BEGIN IMMEDIATE``, set on the
  engine by :mod:`antmorph.store.engine`; another writer waits up to
  :data:`~antmorph.store.engine.BUSY_TIMEOUT_S`); on a database opened read-only it is refused
  at once with :class:`~antmorph.store.errors.ReadOnlyDatabaseError`, before a session opens;
- a read (``write=False``) is a deferred transaction, which in WAL mode sees one consistent
  snapshot and never blocks the writer (on PostgreSQL: REPEATABLE READ, READ ONLY);
- the block's end commits; an exception rolls back, and a database error
  (:class:`~sqlalchemy.exc.SQLAlchemyError`) becomes one :class:`~antmorph.store.errors.StoreError`
  line: ``database error in <location>: <first line of the driver's message>``.

A process has one engine per database however many ``Database`` objects it opens on it (a
study's slots, its heartbeat, a notebook's read and write clients): they share it, and the last
one to close disposes of it. On SQLite that is what keeps the process's file locks where SQLite
expects them (:func:`~antmorph.store.engine.read_header` says why locks are fragile); everywhere
it saves a pool of connections per opener.

Under :meth:`Database.reading` every transaction of this thread shares one read transaction,
so a command that reads several things sees them as of one moment; a write there is a
``RuntimeError``. The snapshot is per thread (:class:`threading.local`): threads sharing a
Database each get their own sessions.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass

from sqlalchemy.engine import URL, Engine
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from antmorph.store.engine import (
    asks_read_only,
    database_url,
    describe,
    is_read_only,
    reader_options,
    sqlite_file,
)
from antmorph.store.errors import ReadOnlyDatabaseError, StoreError
from antmorph.store.schema import open_database


class Database:
    """The engine and sessions of one database, and its transaction policy (module docstring).

    ``target`` is a path, a SQLAlchemy URL, or ``None`` for ``$ANTMORPH_DB`` / ``./antmorph.db``.
    Opening checks the schema (:func:`~antmorph.store.schema.open_database`); with
    ``create=False`` a missing database is an error instead of a new file.
    """

    def __init__(
        self, target: str | os.PathLike[str] | URL | None = None, *, create: bool = True
    ) -> None:
        self.url = database_url(target)
        self.location = describe(self.url)
        """How messages name the database (the path, or the URL without its password)."""
        shared = _acquire(self.url, create=create)
        self._shared: _SharedEngine | None = shared  # None once closed
        self.engine: Engine = shared.engine
        self.read_only = is_read_only(self.engine)
        self._writes = sessionmaker(self.engine, expire_on_commit=False)
        self._reads = sessionmaker(
            self.engine.execution_options(**reader_options(self.url)), expire_on_commit=False
        )
        self._local = threading.local()  # the snapshot session of reading(), per thread

    def close(self) -> None:
        """Let go of the shared engine (disposed when its last user closes). Idempotent."""
        shared, self._shared = self._shared, None
        if shared is not None:
            _release(shared)

    @contextmanager
    def reading(self) -> Iterator[None]:
        """Every transaction of this thread in this block shares one read transaction: one
        snapshot. Reentrant; writes inside it are refused."""
        if getattr(self._local, "snapshot", None) is not None:
            yield
            return
        session = self._reads()
        self._local.snapshot = session
        try:
            yield
        finally:
            self._local.snapshot = None
            try:
                session.rollback()
            finally:
                session.close()

    @contextmanager
    def transaction(self, *, write: bool = True) -> Iterator[Session]:
        """The one place that commits, rolls back and translates database errors."""
        snapshot = getattr(self._local, "snapshot", None)
        if snapshot is not None:
            if write:
                raise RuntimeError("RunStore: a write inside reading()")
            try:
                yield snapshot
            except SQLAlchemyError as error:
                raise self.error(error) from error
            return
        if write and self.read_only:
            raise ReadOnlyDatabaseError.here(self.location)
        session = (self._writes if write else self._reads)()
        try:
            yield session
            session.commit()
        except SQLAlchemyError as error:
            _roll_back(session)
            raise self.error(error) from error
        except BaseException:
            _roll_back(session)
            raise
        finally:
            session.close()

    def error(self, error: SQLAlchemyError) -> StoreError:
        """A database error as one line naming the database."""
        reason = str(getattr(error, "orig", None) or error).strip().splitlines()
        return StoreError(f"database error in {self.location}: {reason[0] if reason else error}")


@dataclass
class _SharedEngine:
    """The one engine of a database in this process, and how many ``Database`` objects use it."""

    key: object
    engine: Engine
    users: int = 0


_shared: dict[object, _SharedEngine] = {}
_shared_lock = threading.Lock()


def _engine_key(url: URL) -> object | None:
    """What makes two URLs one database: a SQLite file's inode (whatever path reaches it) and
    whether it is opened read-only; any other URL as written. ``None``: no such file yet."""
    path = sqlite_file(url)
    if path is None:
        return url.render_as_string(hide_password=False)
    try:
        info = os.stat(path)
    except OSError:
        return None
    return (info.st_dev, info.st_ino, asks_read_only(url))


def _acquire(url: URL, *, create: bool) -> _SharedEngine:
    """The shared engine of ``url``, opened (its schema checked) by the first user. A file
    replaced since (another inode at the path) gets an engine of its own."""
    with _shared_lock:
        key = _engine_key(url)
        shared = _shared.get(key) if key is not None else None
        if shared is None:
            engine = open_database(url, create=create)
            key = _engine_key(url)
            shared = _shared.get(key)
            if shared is None:
                shared = _shared[key] = _SharedEngine(key, engine)
            else:  # a path that did not exist a moment ago, made by this very open
                engine.dispose()
        shared.users += 1
        return shared


def _release(shared: _SharedEngine) -> None:
    with _shared_lock:
        shared.users -= 1
        if shared.users > 0:
            return
        if _shared.get(shared.key) is shared:
            del _shared[shared.key]
    shared.engine.dispose()


def _roll_back(session: Session) -> None:
    """Roll back on the way out of a failed block, never hiding why it failed. A Ctrl-C that
    lands inside ``commit()`` after the database committed (in SQLAlchemy's after-commit step)
    leaves a session that refuses a rollback ("This session is in 'committed' state"); the
    transaction has ended either way, and the interrupt is what the user must see, not that."""
    with suppress(SQLAlchemyError):
        session.rollback()
