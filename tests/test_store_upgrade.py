"""The schema 4 → 5 upgrade (antmorph 0.3 → 0.4) of a real file made by antmorph 0.3.0
(tests/data/make_schema4.py), through `antmorph db upgrade`: every row kept, ids never given
again, one provenance record per run; and the upgrade of a file on a read-only mount."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_error_line, digest
from stores import postgres_url  # noqa: F401  (the PostgreSQL fixture)

from antmorph.store import RunStatus, RunStore
from antmorph.version import __version__ as antmorph_version

SCHEMA4 = Path(__file__).parent / "data" / "schema4.sqlite"


def rows(path: Path) -> dict[str, list[tuple]]:
    """Every row of every table, in rowid order (ids are rowids: a rebuild keeps them)."""
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as raw:
        tables = [
            name
            for (name,) in raw.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"
            )
        ]
        return {t: raw.execute(f"SELECT * FROM {t} ORDER BY rowid").fetchall() for t in tables}


def schema_sql(path: Path) -> dict[tuple[str, str], str]:
    """Each table's and index's CREATE statement, whitespace aside."""
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as raw:
        found = raw.execute("SELECT type, name, sql FROM sqlite_master WHERE sql IS NOT NULL")
        return {(kind, name): " ".join(sql.split()) for kind, name, sql in found}


def new_run(store: RunStore, name: str) -> int:
    return store.create_run(
        name=name, config={"generations": 1}, seed=0, initial_assignment=np.arange(8) % 2
    )


def test_a_schema4_file_upgrades_keeping_every_row_and_never_giving_an_id_again(tmp_path, cli):
    path = tmp_path / "old.db"
    shutil.copyfile(SCHEMA4, path)
    before, untouched = rows(path), digest(path)
    refused = cli("runs", "--db", path)
    assert_one_error_line(refused, "has schema 4", f"antmorph db upgrade --db {path}")
    assert digest(path) == untouched

    upgraded = cli("db", "upgrade", "--db", path)
    assert upgraded.exit_code == 0 and upgraded.stdout.strip() == "schema 4 → 6"
    assert cli("db", "upgrade", "--db", path).stdout.strip() == "already at schema 6"
    after = rows(path)
    # Schema 6 gives every evaluation episode one more column, the parameters of its body
    # beyond the ankles: NULL for every episode stored before (tests/test_morphology_harsh.py).
    assert {row[-1] for row in after["evaluations"]} == {None}
    after["evaluations"] = [row[:-1] for row in after["evaluations"]]
    assert {table: after[table] for table in before if table != "antmorph_meta"} == {
        table: before[table] for table in before if table != "antmorph_meta"
    }
    assert after["antmorph_meta"] == [(1, 6, antmorph_version)]
    fresh = tmp_path / "fresh.db"
    RunStore(fresh).close()
    assert schema_sql(path) == schema_sql(fresh)  # the upgraded schema is the current one
    from antmorph.store.schema import NEVER_REUSED_TABLES

    with sqlite3.connect(path) as raw:
        sequences = dict(raw.execute("SELECT name, seq FROM sqlite_sequence"))
    largest = {
        model.__tablename__: max(row[0] for row in before[model.__tablename__])
        for model in NEVER_REUSED_TABLES
    }
    assert sequences == {**largest, "run_sessions": 3}
    assert cli("db", "check", "--db", path).exit_code == 0

    with RunStore(path, create=False) as store:
        runs = {summary.run.name: summary.run for summary in store.list_runs()}
        assert list(runs) == ["heb-s3", "static-s1", "heb-s3-8rules"]
        [event] = store.merge_events(runs["heb-s3"].id)
        for name, kind, generation in (
            ("heb-s3", "start", 0),
            ("static-s1", "start", 0),
            ("heb-s3-8rules", "branch", event.generation + 1),
        ):
            [record] = store.provenance_history(runs[name].id)
            assert (record.kind, record.generation) == (kind, generation)
            assert record.provenance == runs[name].provenance
            assert record.at == runs[name].created_at
            assert record.provenance["versions"]["antmorph"] == "0.3.0"
        # The deleted run 4 left no trace in the file: its id is the one id given once more.
        # From here on, none is.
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
            import subprocess

            subprocess.run(["umount", str(directory)], check=False)
        else:
            writable.chmod(0o755)


pytestmark = pytest.mark.timeout(600)


@pytest.mark.postgres
def test_a_schema4_postgresql_database_gets_its_provenance_records(postgres_url, cli):  # noqa: F811
    """PostgreSQL's ids were never reused: its upgrade adds run_sessions only, one record per
    run from its stored provenance. The schema 4 database is this schema less run_sessions and
    less schema 6's column of evaluations, which the upgrade then adds too."""
    import sqlalchemy as sa

    with RunStore(postgres_url) as store:
        first = new_run(store, "first")
        store.set_status(first, RunStatus.FINISHED)
        second = store.create_run(
            name="second",
            config={},
            seed=1,
            initial_assignment=None,
            provenance={"versions": {"antmorph": "0.3.0"}},
        )
        store.set_status(second, RunStatus.FINISHED)
        with store._engine.begin() as connection:
            connection.execute(sa.text("DROP TABLE run_sessions"))
            connection.execute(sa.text("ALTER TABLE evaluations DROP COLUMN body_parameters"))
            connection.execute(sa.text("UPDATE antmorph_meta SET schema_version = 4"))
    assert_one_error_line(cli("runs", "--db", postgres_url), "has schema 4")
    upgraded = cli("db", "upgrade", "--db", postgres_url)
    assert upgraded.exit_code == 0 and upgraded.stdout.strip() == "schema 4 → 6"
    with RunStore(postgres_url, create=False) as store:
        for run_id in (first, second):
            [record] = store.provenance_history(run_id)
            run = store.get_run(run_id)
            assert (record.kind, record.generation, record.at) == ("start", 0, run.created_at)
            assert record.provenance == run.provenance
        assert new_run(store, "third") > second
    assert cli("db", "check", "--db", postgres_url).exit_code == 0
