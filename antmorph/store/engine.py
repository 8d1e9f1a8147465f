"""Where the database is and how to connect to it.

SQLite is the default (``./antmorph.db``); any SQLAlchemy URL works (``postgresql://…`` for runs on
several machines). On SQLite every connection gets WAL (readers never block the writer),
``synchronous=NORMAL`` (a process crash loses nothing committed; a power cut can lose at most the
last commits, never consistency), foreign keys, a 20 s busy timeout, and transactions that take
the write lock when they begin (``BEGIN IMMEDIATE``): a deferred transaction that upgrades to a
writer mid-way fails with "database is locked" at once, whatever the timeout. A SQLite file this
process cannot write (a read-only directory or file system) is opened read-only, so reports
still work there. On PostgreSQL (psycopg 3 unless the URL names another driver) read
transactions are REPEATABLE READ and READ ONLY: one snapshot, as SQLite's WAL readers see.
A SQLite JSON value whose text does not parse reads as
:class:`~antmorph.store.integrity.UnreadableJSON`, so that the reader can name its run.
"""

from __future__ import annotations

import os
import sqlite3
import weakref
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.engine import URL, Engine, make_url

from antmorph.store.errors import ReadOnlyDatabaseError
from antmorph.store.integrity import read_json

DEFAULT_DATABASE = "antmorph.db"
"""The file used when neither an argument nor ``$ANTMORPH_DB`` names one."""

DATABASE_ENV = "ANTMORPH_DB"

BUSY_TIMEOUT_S = 20.0
"""How long a writer waits for another one's transaction before it gives up."""

READER = {"antmorph_reader": True}
"""Execution options of an engine whose transactions only read (``BEGIN DEFERRED`` on SQLite)."""

POSTGRES_READER = {"isolation_level": "REPEATABLE READ", "postgresql_readonly": True}
"""What a PostgreSQL read transaction adds: every statement in it sees one snapshot."""

_SQLITE_HEADER = b"SQLite format 3\x00"

_live_engines: weakref.WeakSet[Engine] = weakref.WeakSet()
_read_only_engines: weakref.WeakSet[Engine] = weakref.WeakSet()


def database_url(target: str | os.PathLike[str] | URL | None = None) -> URL:
    """The URL of a path or URL; ``None`` means ``$ANTMORPH_DB``, else ``./antmorph.db``."""
    if target is None:
        target = os.environ.get(DATABASE_ENV) or DEFAULT_DATABASE
    if isinstance(target, URL):
        return target
    text = os.fspath(target)
    if "://" not in text:
        return URL.create("sqlite", database=os.path.abspath(text))
    url = make_url(text)
    if url.drivername in ("postgresql", "postgres"):  # antmorph[postgres] installs psycopg 3
        url = url.set(drivername="postgresql+psycopg")
    return url


def sqlite_file(url: URL) -> Path | None:
    """The file of a SQLite URL; ``None`` for other backends and in-memory databases."""
    if url.get_backend_name() != "sqlite" or url.database in (None, "", ":memory:"):
        return None
    return Path(url.database)


def describe(url: URL) -> str:
    """How messages name the database: the file path, or the URL without its password."""
    path = sqlite_file(url)
    return str(path) if path is not None else url.render_as_string(hide_password=True)


def reader_options(url: URL) -> dict[str, object]:
    """Execution options of read transactions on this database."""
    return READER | (POSTGRES_READER if url.get_backend_name() == "postgresql" else {})


def create_engine(url: URL) -> Engine:
    """An engine with antmorph's connection policy (see the module docstring)."""
    path = sqlite_file(url)
    read_only = path is not None and path.exists() and (asks_read_only(url) or not _writable(path))
    if path is not None and not read_only:
        path.parent.mkdir(parents=True, exist_ok=True)
    if url.get_backend_name() != "sqlite":
        engine = sa.create_engine(url, pool_pre_ping=True)
    elif read_only:
        engine = sa.create_engine(
            "sqlite://",
            creator=lambda: _connect_read_only(path),
            poolclass=sa.pool.NullPool,
            json_deserializer=read_json,
        )
        event.listen(engine, "begin", _begin_sqlite_transaction)
        _read_only_engines.add(engine)
    else:
        engine = sa.create_engine(
            url, connect_args={"timeout": BUSY_TIMEOUT_S}, json_deserializer=read_json
        )
        event.listen(engine, "connect", _configure_sqlite_connection)
        event.listen(engine, "begin", _begin_sqlite_transaction)
    _live_engines.add(engine)
    return engine


def asks_read_only(url: URL) -> bool:
    """``sqlite:///PATH?mode=ro``: open the file read-only even where it could be written. A
    read-write connection switches a file that is not in WAL mode (a ``db backup`` copy) to WAL,
    which changes its bytes; ``antmorph verify`` must leave a file as it found it."""
    return url.get_backend_name() == "sqlite" and url.query.get("mode") == "ro"


def is_read_only(engine: Engine) -> bool:
    """Whether the engine was opened read-only (a SQLite file this process cannot write)."""
    return engine in _read_only_engines


def _writable(path: Path) -> bool:
    """Whether this process can write the file and create its ``-wal``/``-shm`` beside it."""
    return os.access(path, os.W_OK) and os.access(path.parent, os.W_OK | os.X_OK)


def _connect_read_only(path: Path) -> sqlite3.Connection:
    connection = open_sqlite_read_only(path)
    if connection is None:  # the schema check refused non-SQLite files before this
        raise sqlite3.DatabaseError(f"{path} is not a SQLite file")
    connection.isolation_level = None
    return connection


def open_sqlite_read_only(path: Path) -> sqlite3.Connection | None:
    """A connection that cannot change the file, or ``None`` when it is not a SQLite file.

    A WAL-mode file opened with ``mode=ro`` still gets ``-wal``/``-shm`` files created beside it;
    when there is no ``-wal`` there is nothing to replay, and ``immutable=1`` creates nothing. A
    ``-wal`` with committed data in a directory this process cannot write cannot be read safely
    (SQLite needs its ``-shm`` index): that is one :class:`ReadOnlyDatabaseError` line.
    """
    with path.open("rb") as file:
        header = file.read(100)
    if header and not header.startswith(_SQLITE_HEADER):  # an empty file is an empty database
        return None
    wal_mode = len(header) > 19 and header[18] == 2
    wal = Path(f"{path}-wal")
    try:
        replay_wal = wal_mode and wal.stat().st_size > 0
    except FileNotFoundError:  # none, or deleted just now by a writer closing it
        replay_wal = False
    shm_ready = Path(f"{path}-shm").exists() or os.access(path.parent, os.W_OK | os.X_OK)
    if replay_wal and not shm_ready:
        raise ReadOnlyDatabaseError(
            f"cannot read {path}: its {wal.name} holds committed data and {path.parent} is not "
            "writable; copy the database with its -wal file to a writable directory"
        )
    mode = "mode=ro" if not wal_mode or replay_wal else "immutable=1"
    return sqlite3.connect(f"{path.as_uri()}?{mode}", uri=True, timeout=BUSY_TIMEOUT_S)


def _configure_sqlite_connection(dbapi_connection: sqlite3.Connection, _record: object) -> None:
    # antmorph emits BEGIN itself (below); pysqlite's own implicit BEGIN would be deferred.
    dbapi_connection.isolation_level = None
    for pragma in ("journal_mode=WAL", "synchronous=NORMAL", "foreign_keys=ON"):
        dbapi_connection.execute(f"PRAGMA {pragma}")


def _begin_sqlite_transaction(connection: sa.Connection) -> None:
    reader = connection.get_execution_options().get("antmorph_reader", False)
    connection.exec_driver_sql("BEGIN DEFERRED" if reader else "BEGIN IMMEDIATE")


def _forget_inherited_connections() -> None:
    """In a forked child, drop the parent's pooled connections without closing them."""
    for engine in list(_live_engines):
        engine.dispose(close=False)


os.register_at_fork(after_in_child=_forget_inherited_connections)
