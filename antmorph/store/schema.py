"""Schema versioning: create a fresh database, refuse what is not ours, upgrade old ones.

A home-made scheme rather than Alembic: the ``antmorph_meta`` row (schema version + library
version, a layout that never changes) is read with a read-only connection before anything else
touches the file, so a foreign file is refused without a byte changed; the models are the single
source of the current schema (``create_all``); and each schema change is one step of
:data:`~antmorph.store.migrations.MIGRATIONS`, a module that declares the tables it reads and
writes as they were at its revision (never today's models, so a later schema cannot break an
earlier step), applied inside one ``BEGIN IMMEDIATE`` transaction (SQLite DDL is transactional,
so a killed upgrade leaves the old schema intact). This needs no dependency, no script directory
shipped as package data, and nothing imported at CLI start-up beyond SQLAlchemy.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy.engine import URL, Engine

from antmorph.store.engine import (
    READER,
    create_engine,
    describe,
    is_read_only,
    is_wal_file,
    open_sqlite_read_only,
    sqlite_file,
)
from antmorph.store.errors import (
    MissingDatabaseError,
    NotAnAntmorphDatabaseError,
    ReadOnlyDatabaseError,
    SchemaTooNewError,
    SchemaTooOldError,
    StoreError,
)
from antmorph.store.migrations import MIGRATIONS
from antmorph.store.models import Base, MetaRow
from antmorph.text import command
from antmorph.version import __version__

SCHEMA_VERSION = 6
"""The schema the models describe. Bump it with every change and add its step to
:data:`~antmorph.store.migrations.MIGRATIONS` (a module of its own, with its tables frozen)."""


_META_QUERY = f"SELECT schema_version, library_version FROM {MetaRow.__tablename__} WHERE id = 1"


@dataclass(frozen=True)
class SchemaState:
    """What a database holds: ``schema_version`` is ``None`` for an empty one."""

    schema_version: int | None
    library_version: str | None = None


def upgrade_command(location: str) -> str:
    return f"antmorph db upgrade --db {location}"


def open_database(url: URL, *, create: bool) -> Engine:
    """An engine on a database of the current schema, created first if empty and ``create``.

    Raises :class:`MissingDatabaseError`, :class:`NotAnAntmorphDatabaseError`,
    :class:`SchemaTooOldError` or :class:`SchemaTooNewError` with a one-line message.
    """
    location = describe(url)
    engine = _engine_on_existing(url, location, allow_empty=create, require_current=True)
    try:
        with engine.execution_options(**READER).connect() as connection:
            state = _state_of(connection, location)
        if state.schema_version is None:
            if not create:
                raise MissingDatabaseError(f"no antmorph database at {location}")
            state = _initialize(engine, location)
        _require_current(state, location)
    except BaseException:
        engine.dispose()
        raise
    return engine


def upgrade_database(url: URL) -> tuple[int, int]:
    """Bring a database to the current schema; returns (old, new) versions. Idempotent.

    This is what ``antmorph db upgrade --db PATH`` calls. A database this process can only
    read (:class:`ReadOnlyDatabaseError`) is refused as every other write is, unless it is
    current already.
    """
    location = describe(url)
    path = sqlite_file(url)
    keep_journal = path is not None and path.exists() and not is_wal_file(path)
    engine = _engine_on_existing(url, location, allow_empty=False, wal=not keep_journal)
    try:
        if is_read_only(engine):
            return _upgrade_read_only(engine, location)
        with (
            engine.connect() as connection,
            _foreign_keys_off(connection),
            connection.begin(),  # BEGIN IMMEDIATE: one upgrader at a time
        ):
            _lock_schema(connection)
            state = _state_of(connection, location)
            if state.schema_version is None:
                raise MissingDatabaseError(f"no antmorph database at {location}")
            old = state.schema_version
            if old > SCHEMA_VERSION:
                _require_current(state, location)
            for version in range(old, SCHEMA_VERSION):
                if version not in MIGRATIONS:
                    raise StoreError(f"no upgrade from schema {version} of {location}")
                MIGRATIONS[version](connection)
            connection.execute(
                sa.update(MetaRow)
                .where(MetaRow.id == 1)
                .values(schema_version=SCHEMA_VERSION, library_version=__version__)
            )
            _require_foreign_keys(connection, location)
        if keep_journal:  # committed: now the file takes antmorph's journal mode (outside
            driver = engine.raw_connection()  # a transaction, so on the driver's connection)
            try:
                driver.execute("PRAGMA journal_mode=WAL")
            finally:
                driver.close()
    finally:
        engine.dispose()
    return old, SCHEMA_VERSION


def _upgrade_read_only(engine: Engine, location: str) -> tuple[int, int]:
    with engine.execution_options(**READER).connect() as connection:
        state = _state_of(connection, location)
    if state.schema_version is None:
        raise MissingDatabaseError(f"no antmorph database at {location}")
    if state.schema_version > SCHEMA_VERSION:
        _require_current(state, location)
    if state.schema_version < SCHEMA_VERSION:
        raise ReadOnlyDatabaseError.here(location)
    return SCHEMA_VERSION, SCHEMA_VERSION


@contextmanager
def _foreign_keys_off(connection: sa.Connection) -> Iterator[None]:
    """SQLite's foreign keys off for an upgrade that rebuilds tables (a ``DROP TABLE`` would
    otherwise orphan every row that refers to it). The pragma is ignored inside a transaction,
    so it goes to the driver's connection before the upgrade begins."""
    if connection.dialect.name != "sqlite":
        yield
        return
    driver = connection.connection.dbapi_connection
    assert driver is not None  # a connection in use holds its driver's
    driver.execute("PRAGMA foreign_keys=OFF")
    try:
        yield
    finally:
        driver.execute("PRAGMA foreign_keys=ON")


def _require_foreign_keys(connection: sa.Connection, location: str) -> None:
    """Refuse to commit an upgrade that left a row referring to a missing one."""
    if connection.dialect.name != "sqlite":
        return
    for table, rowid, parent, _ in connection.exec_driver_sql("PRAGMA foreign_key_check"):
        raise StoreError(
            f"cannot upgrade {location}: table {table} row {rowid} refers to a missing row of "
            f"{parent}; it was left as it was (`{command('db', 'check')}` lists such rows)"
        )


def _engine_on_existing(
    url: URL, location: str, *, allow_empty: bool, require_current: bool = False, wal: bool = True
) -> Engine:
    """An engine, once a SQLite file has been checked read-only: a read-write connection
    switches the file to WAL, which a foreign file must never see, nor one of another schema
    that is refused (it stays byte for byte as it was until `antmorph db upgrade`)."""
    state = _inspect_sqlite_file(url)
    if state is not None and state.schema_version is None and not allow_empty:
        raise MissingDatabaseError(f"no antmorph database at {location}")
    if state is not None and require_current:
        _require_current(state, location)
    return create_engine(url, wal=wal)


INSPECT_ATTEMPTS = 5
"""Reads of a file's schema before giving up on it. The read-only connection's mode depends on
whether a ``-wal`` exists, which a writer in another process can change under it (it creates
one as it starts, deletes it as it closes): a read that fails so is tried again."""


def _inspect_sqlite_file(url: URL) -> SchemaState | None:
    """The state of an existing SQLite file, read without changing it; ``None`` if not a file.

    A missing file reads as empty: creating it is then safe.
    """
    path = sqlite_file(url)
    if path is None:
        return None
    location = str(path)
    for attempt in range(1, INSPECT_ATTEMPTS + 1):
        try:
            return _read_sqlite_state(path, location)
        except sqlite3.DatabaseError as error:
            if attempt == INSPECT_ATTEMPTS:
                raise NotAnAntmorphDatabaseError(
                    f"{location} is not a readable SQLite database ({error}); it was left untouched"
                ) from error
            time.sleep(0.02 * attempt)  # a writer in another process opening or closing it
    raise AssertionError("unreachable")


def _read_sqlite_state(path: Path, location: str) -> SchemaState:
    if not path.exists():
        return SchemaState(None)
    connection = open_sqlite_read_only(path, glance=True)
    if connection is None:
        raise NotAnAntmorphDatabaseError(
            f"{location} is not an antmorph database (not a SQLite file); it was left untouched"
        )
    try:
        tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master")}
        return _state_from(tables, lambda: connection.execute(_META_QUERY).fetchone(), location)
    finally:
        connection.close()


def _state_of(connection: sa.Connection, location: str) -> SchemaState:
    tables = set(sa.inspect(connection).get_table_names())
    return _state_from(tables, lambda: connection.exec_driver_sql(_META_QUERY).first(), location)


def _state_from(
    tables: set[str], read_meta: Callable[[], tuple[int, str] | None], location: str
) -> SchemaState:
    tables = {name for name in tables if not name.startswith("sqlite_")}
    if not tables:
        return SchemaState(None)
    meta = read_meta() if MetaRow.__tablename__ in tables else None
    if meta is None:
        shown = ", ".join(sorted(tables)[:5])
        raise NotAnAntmorphDatabaseError(
            f"{location} is not an antmorph database (it has tables {shown} and no "
            f"{MetaRow.__tablename__}); it was left untouched"
        )
    return SchemaState(int(meta[0]), str(meta[1]))


def _initialize(engine: Engine, location: str) -> SchemaState:
    """Create the schema unless a concurrent opener did: the check and the creation share one
    ``BEGIN IMMEDIATE`` transaction (on PostgreSQL, one holding the schema lock), so first-time
    opens cannot race."""
    with engine.begin() as connection:
        _lock_schema(connection)
        state = _state_of(connection, location)
        if state.schema_version is None:
            _create_all(connection)
            connection.execute(
                sa.insert(MetaRow).values(
                    id=1, schema_version=SCHEMA_VERSION, library_version=__version__
                )
            )
            state = SchemaState(SCHEMA_VERSION, __version__)
    return state


SCHEMA_LOCK = 0x616E746D6F727068  # "antmorph"
"""The PostgreSQL advisory lock that creating or upgrading the schema holds."""


def _create_all(connection: sa.Connection) -> None:
    """Today's tables, and nothing changed for the next database this process creates.

    On a dialect with ``ALTER TABLE ... ADD CONSTRAINT`` (PostgreSQL) SQLAlchemy adds a
    ``use_alter`` foreign key (``runs.branched_from_merge_id``, the one circle of the schema)
    after the tables, and its ``AddConstraint`` disables the constraint's inline form for good
    (``_create_rule``): a SQLite file created later in the same process lacked the key (and
    "upgraded equals fresh" failed whenever a PostgreSQL test had run first). The rule is put
    back as it was."""
    circular = [
        constraint
        for table in Base.metadata.tables.values()
        for constraint in table.foreign_key_constraints
        if constraint.use_alter
    ]
    rules = [getattr(constraint, "_create_rule", None) for constraint in circular]
    try:
        Base.metadata.create_all(connection)
    finally:
        for constraint, rule in zip(circular, rules, strict=True):
            constraint._create_rule = rule


def _lock_schema(connection: sa.Connection) -> None:
    """Serialise schema changes. SQLite's ``BEGIN IMMEDIATE`` already holds the write lock; on
    PostgreSQL two first-time openers would both create the tables (a unique violation in the
    system catalogues) without this transaction-scoped advisory lock. The check that follows it
    then sees what the other opener committed."""
    if connection.dialect.name == "postgresql":
        connection.execute(sa.text("SELECT pg_advisory_xact_lock(:key)"), {"key": SCHEMA_LOCK})


def _require_current(state: SchemaState, location: str) -> None:
    version = state.schema_version
    if version is not None and version < SCHEMA_VERSION:
        raise SchemaTooOldError(
            f"{location} has schema {version} (antmorph {state.library_version}); this antmorph "
            f"{__version__} needs schema {SCHEMA_VERSION}: back it up, then run "
            f"`{upgrade_command(location)}`"
        )
    if version is not None and version > SCHEMA_VERSION:
        raise SchemaTooNewError(
            f"{location} was created by a newer antmorph ({state.library_version}, schema "
            f"{version}); this is antmorph {__version__} (schema {SCHEMA_VERSION}): upgrade "
            "antmorph to open it"
        )
