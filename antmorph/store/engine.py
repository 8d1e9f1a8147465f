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
import stat
import threading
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


def create_engine(url: URL, *, wal: bool = True) -> Engine:
    """An engine with antmorph's connection policy (see the module docstring). ``wal=False``
    leaves a SQLite file in the journal mode it has: an upgrade of a file that is not in WAL mode
    runs in its rollback journal, so that one refused and rolled back leaves it byte for byte
    as it was (switching to WAL writes the file's header at once)."""
    path = sqlite_file(url)
    read_only = path is not None and path.exists() and (asks_read_only(url) or not _writable(path))
    if path is not None and not read_only:
        path.parent.mkdir(parents=True, exist_ok=True)
    if url.get_backend_name() != "sqlite":
        engine = sa.create_engine(url, pool_pre_ping=True)
    elif read_only:
        assert path is not None  # only a file that exists is read-only
        engine = sa.create_engine(  # one kept connection: its locks stay as long as it does
            "sqlite://",
            creator=lambda: _connect_read_only(path),
            poolclass=sa.pool.QueuePool,
            pool_size=1,
            max_overflow=READ_ONLY_OVERFLOW,
            json_deserializer=read_json,
        )
        event.listen(engine, "begin", _begin_sqlite_transaction)
        _read_only_engines.add(engine)
    else:
        engine = sa.create_engine(
            url, connect_args={"timeout": BUSY_TIMEOUT_S}, json_deserializer=read_json
        )
        event.listen(engine, "connect", _configure_sqlite_connection if wal else _configure_kept)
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


READ_ONLY_OVERFLOW = 7
"""Connections a read-only engine opens beside its kept one while threads read at once."""


def open_sqlite_read_only(path: Path, *, glance: bool = False) -> sqlite3.Connection | None:
    """A connection that cannot change the file, or ``None`` when it is not a SQLite file.

    It is a ``mode=ro`` connection, which takes SQLite's locks as every reader does, so a writer
    in another process can neither checkpoint past what it reads nor delete the ``-wal`` under
    it. On a WAL-mode file SQLite creates an empty ``-wal`` and a ``-shm`` beside it if there are
    none (the database file's bytes stay as they were). Only where no ``-shm`` exists and none
    can be made (a directory this process cannot write) is it ``immutable=1``, which takes no
    locks: a snapshot only while nobody writes, and there nobody but the file's owner can. A
    ``-wal`` with committed data in such a directory cannot be read safely at all (SQLite needs
    its ``-shm`` index): that is one :class:`ReadOnlyDatabaseError` line.

    ``glance``: one short look that must leave no file behind (the schema check of a file that
    may not be antmorph's): ``immutable=1`` wherever there is no ``-wal`` to replay, since then
    the file holds every commit; a writer starting during the look can make it fail, and the
    caller looks again (:func:`antmorph.store.schema._inspect_sqlite_file`).
    """
    header = read_header(path)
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
    immutable = wal_mode and (not shm_ready or (glance and not replay_wal))
    mode = "immutable=1" if immutable else "mode=ro"
    return sqlite3.connect(f"{path.as_uri()}?{mode}", uri=True, timeout=BUSY_TIMEOUT_S)


HEADER_SIZE = 100
"""The SQLite file header (sqlite.org/fileformat.html): the magic string, then the page size,
the write and read versions (2 in WAL mode, byte 18) and the rest."""

_kept_descriptors: dict[tuple[int, int], int] = {}
_also_kept: list[int] = []
_kept_lock = threading.Lock()


def read_header(path: str | os.PathLike[str], size: int = HEADER_SIZE) -> bytes:
    """The first ``size`` bytes of a database file, read through a descriptor this process keeps
    open for as long as it lives (``os.pread``), never one it closes.

    Why: POSIX advisory locks belong to a process and an inode, and closing *any* descriptor of
    a file drops *all* the process's locks on it ("How To Corrupt An SQLite Database File",
    §2.2, on sqlite.org). A WAL connection's SHARED lock on the database file is what tells
    another process's closing connection that it is not the last one; without it that process
    checkpoints and deletes ``-wal`` and ``-shm`` while this one still writes into them. So no
    plain ``open()``/``close()`` of a database path may ever run in a process that may hold
    SQLite connections to it: every plain read of one goes through here
    (tests/test_architecture.py walks the package for others). One descriptor per inode; one of
    a file that has since been unlinked (no path reaches it, so no lock on it can matter to a
    process that opens the path anew) is closed when the next file is first read. Anything but
    a regular file (a directory, a FIFO that would block) is refused with ``OSError``.
    """
    with _kept_lock:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            kind = IsADirectoryError if stat.S_ISDIR(info.st_mode) else OSError
            raise kind(f"{os.fspath(path)} is not a regular file")
        key = (info.st_dev, info.st_ino)
        descriptor = _kept_descriptors.get(key)
        if descriptor is None:
            _close_unlinked()
            descriptor = os.open(path, os.O_RDONLY | os.O_CLOEXEC | os.O_NONBLOCK)
            opened = os.fstat(descriptor)
            key = (opened.st_dev, opened.st_ino)  # the file may have been replaced since stat
            if key in _kept_descriptors:  # another path (a link) to a file already kept: this
                _also_kept.append(descriptor)  # one is kept too, since closing it drops locks
            else:
                _kept_descriptors[key] = descriptor
        return os.pread(descriptor, size, 0)


def _close_unlinked() -> None:
    for key, descriptor in list(_kept_descriptors.items()):
        if os.fstat(descriptor).st_nlink == 0:
            os.close(descriptor)
            del _kept_descriptors[key]


def _configure_sqlite_connection(dbapi_connection: sqlite3.Connection, _record: object) -> None:
    # antmorph emits BEGIN itself (below); pysqlite's own implicit BEGIN would be deferred.
    dbapi_connection.isolation_level = None
    for pragma in ("journal_mode=WAL", "synchronous=NORMAL", "foreign_keys=ON"):
        dbapi_connection.execute(f"PRAGMA {pragma}")


def _configure_kept(dbapi_connection: sqlite3.Connection, _record: object) -> None:
    """As :func:`_configure_sqlite_connection`, the file's journal mode left as it is."""
    dbapi_connection.isolation_level = None
    for pragma in ("synchronous=NORMAL", "foreign_keys=ON"):
        dbapi_connection.execute(f"PRAGMA {pragma}")


def is_wal_file(path: Path) -> bool:
    """Whether a SQLite file's header says WAL mode (file format bytes 18 and 19 are 2)."""
    header = read_header(path)
    return len(header) >= 20 and header[18] == 2 and header[19] == 2


def _begin_sqlite_transaction(connection: sa.Connection) -> None:
    reader = connection.get_execution_options().get("antmorph_reader", False)
    connection.exec_driver_sql("BEGIN DEFERRED" if reader else "BEGIN IMMEDIATE")


def _forget_inherited_connections() -> None:
    """In a forked child, drop the parent's pooled connections without closing them."""
    for engine in list(_live_engines):
        engine.dispose(close=False)


os.register_at_fork(after_in_child=_forget_inherited_connections)
