"""Upgrades of real files made by every older antmorph (tests/data/schema*.sqlite, each made by
its tests/data/make_schema*.py), through `antmorph db upgrade`: refused until upgraded and left
as it was, then at the latest schema with every row kept, what the upgrade fills in filled, and
a schema equal to a fresh file's; the same again under a throwaway schema 7 that adds a column to
today's models (each migration reads and writes its own frozen tables, never today's models);
all of it again with each file copied into PostgreSQL; what the schema 4 file adds (a deleted
id, sessions from stored provenance); and a file on a read-only mount."""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa
from conftest import assert_one_error_line, digest

from antmorph.store import SCHEMA_VERSION, RunStatus, RunStore, StudyStore
from antmorph.store.records import Plan, PlannedTask
from antmorph.version import __version__ as antmorph_version

DATA = Path(__file__).parent / "data"
SCHEMA4 = DATA / "schema4.sqlite"


def version_of(path: Path) -> int:
    return int(path.stem.removeprefix("schema"))


OLD_FILES = sorted(DATA.glob("schema*.sqlite"), key=version_of)
"""Every file an older antmorph made: a new schema adds the previous release's file here."""

pytestmark = pytest.mark.timeout(600)

old_file = pytest.mark.parametrize("old", OLD_FILES, ids=[p.stem for p in OLD_FILES])

Table = tuple[list[str], list[tuple]]


def tables(path: Path) -> dict[str, Table]:
    """Every table's columns and rows, in rowid order (ids are rowids: a rebuild keeps them)."""
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as raw:
        names = [
            name
            for (name,) in raw.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"
            )
        ]
        found = {}
        for name in names:
            cursor = raw.execute(f"SELECT * FROM {name} ORDER BY rowid")
            found[name] = ([d[0] for d in cursor.description], cursor.fetchall())
        return found


def sequences(path: Path) -> dict[str, int]:
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as raw:
        known = raw.execute("SELECT 1 FROM sqlite_master WHERE name = 'sqlite_sequence'").fetchone()
        return dict(raw.execute("SELECT name, seq FROM sqlite_sequence")) if known else {}


def schema_sql(path: Path) -> dict[tuple[str, str], str]:
    """Each table's and index's CREATE statement, whitespace aside."""
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as raw:
        found = raw.execute("SELECT type, name, sql FROM sqlite_master WHERE sql IS NOT NULL")
        return {(kind, name): " ".join(sql.split()) for kind, name, sql in found}


def filled_in(column: str, row: dict) -> object:
    """What an upgrade puts in a column that an old row did not have: the checksum of its blob,
    the task its body had in antmorph 0.1, else NULL (nobody held it, no note, no protocol or
    episode length recorded, a body given by its ankles alone)."""
    if column.endswith("_crc32"):
        return zlib.crc32(row[column.removesuffix("_crc32")])
    if column == "task":
        ankles = [row[f"ankle_{leg}"] for leg in ("fl", "fr", "bl", "br")]
        return "walk" if ankles == [0.4] * 4 else "distance"
    return None


def assert_every_row_kept(before: dict[str, Table], after: dict[str, Table]) -> None:
    """Each old row is there with its old values and id; each column it gains is filled in."""
    for name, (columns, rows) in before.items():
        if name == "antmorph_meta":
            continue
        new_columns, new_rows = after[name]
        kept = [[row[new_columns.index(c)] for c in columns] for row in new_rows]
        assert kept == [list(row) for row in rows], name
        for row in new_rows:
            values = dict(zip(new_columns, row))
            gained = {c: values[c] for c in new_columns if c not in columns}
            assert gained == {c: filled_in(c, values) for c in gained}, (name, values)


def assert_new_tables_filled_in(before: dict[str, Table], after: dict[str, Table]) -> None:
    """A table the file did not have is empty, but for run_sessions: one record per run from
    its stored provenance (``branch`` from the generation after its merge, else ``start``)."""
    for name in set(after) - set(before):
        columns, rows = after[name]
        if name != "run_sessions":
            assert rows == [], name
            continue
        run_columns, runs = before["runs"]
        merge_columns, merges = before["merge_events"]
        merged_in = {m[0]: m[merge_columns.index("generation")] for m in merges}
        expected = []
        for session_id, run in enumerate(runs, start=1):
            run = dict(zip(run_columns, run))
            merge = run["branched_from_merge_id"]
            kind, generation = ("start", 0) if merge is None else ("branch", merged_in[merge] + 1)
            expected.append(
                (session_id, run["id"], kind, generation, run["created_at"], run["provenance"])
            )
        shown = ("id", "run_id", "kind", "generation", "recorded_at", "provenance")
        assert [tuple(row[columns.index(c)] for c in shown) for row in rows] == expected


def autoincrement_tables(path: Path) -> set[str]:
    return {name for (kind, name), sql in schema_sql(path).items() if "AUTOINCREMENT" in sql}


def new_run(store: RunStore, name: str) -> int:
    return store.create_run(
        name=name, config={"generations": 1}, seed=0, initial_assignment=np.arange(8) % 2
    )


@old_file
def test_every_old_file_upgrades_to_the_latest_schema_keeping_every_row(old, tmp_path, cli):
    """And the upgraded file is a fresh file's schema, CREATE statement by CREATE statement:
    the same tables, columns, constraints and indexes, ids never given twice."""
    version, path = version_of(old), tmp_path / "old.db"
    shutil.copyfile(old, path)
    before, counted, untouched = tables(path), sequences(path), digest(path)
    refused = cli("runs", "--db", path)
    assert_one_error_line(refused, f"has schema {version}", f"antmorph db upgrade --db {path}")
    assert digest(path) == untouched

    upgraded = cli("db", "upgrade", "--db", path)
    assert upgraded.exit_code == 0 and upgraded.stdout.strip() == f"schema {version} → 6"
    assert cli("db", "upgrade", "--db", path).stdout.strip() == "already at schema 6"
    fresh = tmp_path / "fresh.db"
    RunStore(fresh).close()
    assert schema_sql(path) == schema_sql(fresh)
    autoincrements = autoincrement_tables(fresh)
    after = tables(path)
    assert after["antmorph_meta"][1] == [(1, SCHEMA_VERSION, antmorph_version)]
    assert_every_row_kept(before, after)
    assert_new_tables_filled_in(before, after)
    # A file from before schema 5 gets an AUTOINCREMENT sequence per table at its largest id
    # present (0 for none); a later file keeps its own.
    assert sequences(path) == (
        {name: max((row[0] for row in after[name][1]), default=0) for name in autoincrements}
        if version < 5
        else counted
    )
    assert cli("db", "check", "--db", path).exit_code == 0

    with RunStore(path, create=False) as store:
        assert new_run(store, "after-upgrade") > max(row[0] for row in before["runs"][1])
        tasks = (PlannedTask("report", "report", {"out": "report"}, 0),)
        created, new = StudyStore(store).create(Plan("after-upgrade", {"seeds": [0]}, tasks))
        assert new and [t.key for t in StudyStore(store).get("after-upgrade").tasks] == ["report"]


@pytest.mark.parametrize("old", [DATA / "schema3.sqlite", SCHEMA4], ids=["schema3", "schema4"])
def test_a_table_changed_by_hand_is_refused_and_the_file_left_byte_for_byte(old, tmp_path, cli):
    """A file in its rollback journal (schemas 3 and 4 here) upgrades in it: switching it to WAL
    before the upgrade is known to commit wrote its header, so a refused upgrade changed 4 bytes
    of a file it said it left as it was."""
    path = tmp_path / "old.db"
    shutil.copyfile(old, path)
    with sqlite3.connect(path) as connection:
        connection.execute("ALTER TABLE runs ADD COLUMN extra TEXT")
    connection.close()
    untouched = digest(path)
    refused = cli("db", "upgrade", "--db", path)
    assert_one_error_line(refused, "table runs has columns it should not: extra", "by hand")
    assert digest(path) == untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.db"]


SCHEMA_7 = """
import sys

import sqlalchemy as sa

from antmorph.store import RunStore, models, schema, upgrade

# A schema 7 made as antmorph/store/schema.py says: a nullable column in today's models (here in
# every table but antmorph_meta), the version bumped, and its step, which adds the column.
tables = [t for t in models.Base.metadata.sorted_tables if t.name != "antmorph_meta"]
for table in tables:
    table.append_column(sa.Column("remark", sa.Text))


def add_remarks(connection):
    for table in tables:
        connection.exec_driver_sql(f"ALTER TABLE {table.name} ADD COLUMN remark TEXT")


schema.SCHEMA_VERSION = 7
schema.MIGRATIONS[6] = add_remarks
old, fresh = sys.argv[1:]
print(*upgrade(old))
RunStore(fresh).close()
with RunStore(old, create=False) as store:
    print(len(store.list_runs()))
"""


@old_file
def test_every_old_file_still_upgrades_once_a_schema_7_adds_a_column_to_the_models(old, tmp_path):
    """Schema 1, 3 and 4 files failed at the 4 → 5 step ("it was changed by hand") and schema 5
    files at 5 → 6 while the steps rebuilt tables from today's models. A process of its own:
    the models it changes are every other test's too."""
    path, fresh = tmp_path / "old.db", tmp_path / "fresh.db"
    shutil.copyfile(old, path)
    before = tables(path)
    done = subprocess.run(
        [sys.executable, "-c", SCHEMA_7, str(path), str(fresh)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [str(version_of(old)), "7", str(len(before["runs"][1]))]
    assert schema_sql(path) == schema_sql(fresh)
    after = tables(path)
    assert all(after[name][0][-1] == "remark" for name in after if name != "antmorph_meta")
    assert after["antmorph_meta"][1][0][1] == 7
    assert_every_row_kept(before, after)
    assert_new_tables_filled_in(before, after)


def test_the_schema4_file_gives_its_deleted_id_once_more_and_then_never(tmp_path, cli):
    """Its deleted run 4 was its newest and left no trace in the file: the next run gets 4, the
    one id given twice; from then on none is. Each run's one provenance record reads as it was
    stored by antmorph 0.3.0, and `show` lists the branch's."""
    path = tmp_path / "old.db"
    shutil.copyfile(SCHEMA4, path)
    assert cli("db", "upgrade", "--db", path).exit_code == 0
    with RunStore(path, create=False) as store:
        runs = {summary.run.name: summary.run for summary in store.list_runs()}
        assert list(runs) == ["heb-s3", "static-s1", "heb-s3-8rules"]
        for run in runs.values():
            [record] = store.provenance_history(run.id)
            assert record.provenance == run.provenance
            assert record.provenance["versions"]["antmorph"] == "0.3.0"
        again = new_run(store, "after-upgrade")
        assert again == 4
        store.set_status(again, RunStatus.FINISHED)
    assert cli("rm", "after-upgrade", "--db", path).exit_code == 0
    with RunStore(path, create=False) as store:
        assert new_run(store, "later") == 5
    shown = cli("show", "heb-s3-8rules", "--db", path)
    assert shown.exit_code == 0, shown.stderr
    assert f"branch {time_of(runs['heb-s3-8rules'].created_at)}" in shown.stdout
    assert "antmorph 0.3.0" in shown.stdout


def time_of(timestamp: float) -> str:
    import time

    return time.strftime("%Y-%m-%d %H:%M", time.localtime(timestamp))


def test_the_upgrade_of_a_file_on_a_read_only_mount_says_read_only_here(tmp_path, cli):
    from test_store import read_only_directory

    directory = read_only_directory(tmp_path)
    writable = tmp_path / "data"
    shutil.copyfile(SCHEMA4, writable / "old.db")
    current = writable / "current.db"
    RunStore(current).close()
    sqlite3.connect(current).close()  # the last connection folds the -wal in
    try:
        if directory == writable:
            writable.chmod(0o555)
        old, untouched = directory / "old.db", digest(directory / "old.db")
        refused = cli("db", "upgrade", "--db", old)
        assert_one_error_line(refused, f"{old} is read-only here", "it can be read, not changed")
        assert digest(old) == untouched
        already = cli("db", "upgrade", "--db", directory / "current.db")
        assert already.exit_code == 0 and already.stdout.strip() == "already at schema 6"
        assert sorted(p.name for p in directory.iterdir()) == ["current.db", "old.db"]
    finally:
        if directory != writable:
            subprocess.run(["umount", "--lazy", str(directory)], check=False)
        else:
            writable.chmod(0o755)


# -- PostgreSQL: the same old databases, on a server ---------------------------------------------


def portable(column_type: sa.types.TypeEngine) -> sa.types.TypeEngine:
    """A type read back from a SQLite file as the models spell it for any backend."""
    if isinstance(column_type, sa.LargeBinary):
        return sa.LargeBinary()
    if isinstance(column_type, sa.Float):
        return sa.Double()
    if isinstance(column_type, sa.JSON):
        return sa.JSON()
    return column_type


def reflected(engine: sa.Engine) -> sa.MetaData:
    metadata = sa.MetaData()
    metadata.reflect(engine)
    for table in metadata.tables.values():
        for column in table.columns:
            column.type = portable(column.type)
    return metadata


def contents(engine: sa.Engine) -> dict[str, Table]:
    """Every table's columns and rows (JSON read as values, blobs as bytes), in key order."""
    found = {}
    with engine.connect() as connection:
        for name, table in reflected(engine).tables.items():
            query = sa.select(table).order_by(*table.primary_key.columns)
            rows = [tuple(row) for row in connection.execute(query)]
            found[name] = ([column.name for column in table.columns], rows)
    return found


def load_into_postgres(old: Path, url: str) -> None:
    """An old file's tables and rows in an empty PostgreSQL database, as the antmorph that made
    the file made them there: its CREATE statements read back as tables, its rows copied, and
    each id sequence at the largest id (where SERIAL leaves it). ``runs.branched_from_merge_id``
    goes round the one circle of foreign keys (runs, merge events): filled in last."""
    source, target = sa.create_engine(f"sqlite:///{old}"), sa.create_engine(url)
    try:
        metadata = reflected(source)
        circle = "branched_from_merge_id"
        for constraint in metadata.tables["runs"].foreign_key_constraints:
            constraint.use_alter = circle in constraint.column_keys  # as the models declare it
        with source.connect() as read, target.begin() as write:
            metadata.create_all(write)
            runs = metadata.tables["runs"]
            for table in metadata.sorted_tables:
                rows = [dict(row._mapping) for row in read.execute(sa.select(table))]
                if table is runs:
                    rows = [{**row, circle: None} for row in rows]
                if rows:
                    write.execute(table.insert(), rows)
            for run_id, merge_id in read.execute(sa.select(runs.c.id, runs.c[circle])):
                write.execute(runs.update().where(runs.c.id == run_id).values({circle: merge_id}))
            for table in metadata.sorted_tables:
                if table.autoincrement_column is not None:
                    write.exec_driver_sql(
                        f"SELECT setval(pg_get_serial_sequence('{table.name}', 'id'), max(id)) "
                        f"FROM {table.name} HAVING count(*) > 0"
                    )
    finally:
        source.dispose()
        target.dispose()


def layout(url: str) -> dict[str, tuple]:
    """What PostgreSQL says of each table: its columns (type, nullable, default), primary key,
    foreign keys, unique and check constraints, and indexes."""
    engine = sa.create_engine(url)
    try:
        inspector = sa.inspect(engine)
        found = {}
        for name in inspector.get_table_names():
            columns = [
                (c["name"], str(c["type"]), c["nullable"], c.get("default"))
                for c in inspector.get_columns(name)
            ]
            keys = sorted(
                (k["constrained_columns"], k["referred_table"], k["referred_columns"], k["options"])
                for k in inspector.get_foreign_keys(name)
            )
            unique = sorted(u["column_names"] for u in inspector.get_unique_constraints(name))
            checks = sorted(
                (c["name"], c["sqltext"]) for c in inspector.get_check_constraints(name)
            )
            indexes = sorted(
                (i["name"], i["column_names"], i["unique"]) for i in inspector.get_indexes(name)
            )
            pk = inspector.get_pk_constraint(name)["constrained_columns"]
            found[name] = (columns, pk, keys, unique, checks, indexes)
        return found
    finally:
        engine.dispose()


@pytest.fixture
def postgres_pair():
    """Two fresh, empty PostgreSQL databases: one to upgrade, one to compare it with."""
    from stores import NO_PG, PG_URL, drop_postgres_database, empty_postgres_database

    if PG_URL is None:
        pytest.skip(NO_PG)
    urls = [empty_postgres_database(), empty_postgres_database()]
    try:
        yield urls
    finally:
        for url in urls:
            drop_postgres_database(url)


@pytest.mark.postgres
@old_file
def test_every_old_database_upgrades_on_postgresql_too(old, postgres_pair, tmp_path, cli):
    """The ALTER TABLE path: no table is rebuilt, ids stay where SERIAL put them."""
    url, fresh = postgres_pair
    copy = tmp_path / "old.db"
    shutil.copyfile(old, copy)  # reading the data file in place would leave a -wal beside it
    load_into_postgres(copy, url)
    source = sa.create_engine(f"sqlite:///{copy}")
    before = contents(source)
    source.dispose()
    assert_one_error_line(cli("runs", "--db", url), f"has schema {version_of(old)}")
    upgraded = cli("db", "upgrade", "--db", url)
    assert upgraded.exit_code == 0 and upgraded.stdout.strip() == f"schema {version_of(old)} → 6"
    RunStore(fresh).close()
    assert layout(url) == layout(fresh)
    engine = sa.create_engine(url)
    after = contents(engine)
    engine.dispose()
    assert_every_row_kept(before, after)
    assert_new_tables_filled_in(before, after)
    assert cli("db", "check", "--db", url).exit_code == 0
    with RunStore(url, create=False) as store:
        assert new_run(store, "after-upgrade") > max(row[0] for row in before["runs"][1])


@pytest.mark.postgres
@old_file
def test_every_old_database_upgrades_on_postgresql_under_a_schema_7(old, postgres_pair, tmp_path):
    url, fresh = postgres_pair
    copy = tmp_path / "old.db"
    shutil.copyfile(old, copy)
    load_into_postgres(copy, url)
    done = subprocess.run(
        [sys.executable, "-c", SCHEMA_7, url, fresh], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[:2] == [str(version_of(old)), "7"]
    assert layout(url) == layout(fresh)
