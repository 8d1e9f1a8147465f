"""Round-trips, lineage, resume, stale runs and schema checks of the run store: on real SQLite
files and, where ``$ANTMORPH_TEST_PG_URL`` names a server, on real PostgreSQL databases."""

from __future__ import annotations

import dataclasses
import os
import pickle
import socket
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa
from stores import database_url  # noqa: F401  (the backend fixture)

from antmorph import store
from antmorph.evolution.checkpoints import initial_network
from antmorph.store import (
    EvaluationEpisode,
    GenerationRecord,
    MergeRecord,
    RunStatus,
    RunStore,
)
from antmorph.store import schema as store_schema

SPECIAL = np.array([np.nan, np.inf, -np.inf, -0.0, 5e-324, 1e150, 1.0 / 3.0])


def generation(index: int, fitness: np.ndarray | None = None) -> GenerationRecord:
    """Numbers as the run loop has them: numpy scalars, not Python ones."""
    if fitness is None:
        fitness = np.random.default_rng(index).normal(size=20)
    return GenerationRecord(
        generation=np.int64(index),
        fitness=fitness,
        sigma=np.float64(0.1 * 0.999**index),
        learning_rate=0.1 * 0.9999**index,
        rule_count=np.int64(12),
        env_steps=np.int64(1000 * index),
        wall_time_s=np.float32(0.5),
    )


def merge(rules_before: int = 12, rules_after: int = 6) -> MergeRecord:
    rng = np.random.default_rng(7)
    return MergeRecord(
        rule_table_before=rng.normal(size=(rules_before, 5)),
        rule_table_after=rng.normal(size=(rules_after, 5)),
        assignment=rng.integers(0, rules_after, size=48),
        inertia=1.25,
        cluster_sizes=np.full(rules_after, 2),
    )


@pytest.fixture
def db(database_url):  # noqa: F811
    with RunStore(database_url) as opened:
        yield opened


@pytest.fixture
def sqlite_db(tmp_path):
    with RunStore(tmp_path / "antmorph.db") as opened:
        yield opened


def sql(db: RunStore, statement: str, **parameters) -> list[tuple]:
    """Raw SQL through the store's own engine, on either backend (rows of a SELECT)."""
    with db._engine.begin() as connection:
        result = connection.execute(sa.text(statement), parameters)
        return [tuple(row) for row in result] if result.returns_rows else []


def new_run(db: RunStore, name: str = "run", **kwargs) -> int:
    return db.create_run(
        name=name,
        config={"pop": 20, "sigma": 0.1},
        seed=42,
        initial_assignment=np.arange(48) % 12,
        **kwargs,
    )


def assert_bits_equal(actual: np.ndarray, expected: np.ndarray) -> None:
    assert actual.dtype == np.float64
    assert actual.tobytes() == np.asarray(expected, dtype=np.float64).tobytes()


def test_arrays_round_trip_bit_exactly():
    assert_bits_equal(store.decode_float64(store.encode_float64(SPECIAL)), SPECIAL)
    table = np.stack([SPECIAL, SPECIAL[::-1]]).astype(">f8")  # big-endian in, same values out
    decoded = store.decode_array(store.encode_array(table))
    assert decoded.shape == (2, 7) and decoded.dtype == np.dtype("<f8")
    assert decoded.tobytes() == table.astype("<f8").tobytes()
    with pytest.raises(TypeError):
        store.encode_array(np.array([object()]))


def test_run_round_trip_and_lookup(db):
    run_id = new_run(db, preset="demo", provenance={"versions": {"numpy": "1"}})
    run = db.get_run(run_id)
    assert db.get_run("run") == run and db.get_run(str(run_id)) == run
    assert (run.name, run.preset, run.seed, run.status) == ("run", "demo", 42, RunStatus.RUNNING)
    assert run.config == {"pop": 20, "sigma": 0.1}
    assert run.config_hash == store.config_hash({"sigma": 0.1, "pop": 20})
    assert run.provenance == {"versions": {"numpy": "1"}}
    assert run.state == "RUNNING" and run.ended_at is None
    with pytest.raises(store.DuplicateRunNameError, match="already exists"):
        new_run(db)
    with pytest.raises(store.UnknownRunError, match="no run with name 'nope'"):
        db.get_run("nope")
    with pytest.raises(store.UnknownRunError, match="no run with id 99"):
        db.record_generation(99, generation(0), b"")
    with pytest.raises(store.UnknownMergeEventError, match="no merge event with id 5"):
        db.get_merge_event(5)


def test_default_provenance_names_the_versions(db):
    provenance = db.get_run(new_run(db)).provenance
    assert {"python", "numpy", "mujoco", "scikit-learn", "sqlalchemy", "antmorph"} <= set(
        provenance["versions"]
    )
    assert provenance["hostname"] and provenance["platform"]
    assert isinstance(provenance["threadpools"], list)
    changed = dict(provenance["versions"], numpy="0.0")
    assert store.version_differences(provenance, {"versions": changed}) == [
        f"numpy {provenance['versions']['numpy']} -> 0.0"
    ]


def test_provenance_names_the_install_not_where_it_lies_nor_its_load_order():
    """Issue 31: the interpreter's and every BLAS library's absolute path (a home directory and
    a user's name) were in every run, and the thread pools in the order the libraries happened
    to load, so that `run` and `resume` of one install recorded it differently."""
    import scipy.linalg  # noqa: F401  (a second BLAS, as a run's master has after a merge)
    from threadpoolctl import threadpool_info

    from antmorph.store.provenance import collect_provenance, thread_pools

    recorded = collect_provenance()
    paths = [recorded["executable"], *(pool["filepath"] for pool in recorded["threadpools"])]
    under = [
        path for path in paths if os.path.isabs(path) and Path(path).is_relative_to(sys.prefix)
    ]
    assert under == []  # what lies under the environment's prefix is recorded relative to it
    if Path(sys.executable).is_relative_to(sys.prefix):
        assert recorded["executable"] == Path(sys.executable).relative_to(sys.prefix).as_posix()
    loaded = threadpool_info()
    assert recorded["threadpools"] == thread_pools(loaded) == thread_pools(loaded[::-1])


def test_provenance_recorded_before_reads_as_this_install_where_it_is_this_install():
    """A record with absolute paths in load order (every run before issue 31) of this very
    install is no change from one made now; one from another environment differs by its
    interpreter, named as recorded."""
    import scipy.linalg  # noqa: F401

    from antmorph.store.provenance import collect_provenance, provenance_differences
    from antmorph.verify import Environment

    here = collect_provenance()

    def absolute(path: str) -> str:
        return path if os.path.isabs(path) else os.path.join(sys.prefix, path)

    before = here | {
        "executable": absolute(here["executable"]),
        "threadpools": [
            pool | {"filepath": absolute(pool["filepath"])} for pool in here["threadpools"][::-1]
        ],
    }
    assert before != here and provenance_differences(before, here) == []
    assert Environment.of(before).differences(Environment.of(here)) == []
    elsewhere = before | {"executable": "/home/someone/venv/bin/python3"}
    assert provenance_differences(elsewhere, here) == [
        f"executable /home/someone/venv/bin/python3 -> {here['executable']}"
    ]


def test_generation_curves_keep_every_fitness_bit_exact(db):
    run_id = new_run(db)
    fitnesses = [np.random.default_rng(g).normal(size=7) for g in range(3)] + [SPECIAL]
    for index, fitness in enumerate(fitnesses):
        db.record_generation(run_id, generation(index, fitness), b"state")
    all_nonfinite = np.full(7, np.nan)
    db.record_generation(run_id, generation(4, all_nonfinite), b"state")
    curves = db.generations(run_id)
    assert curves.generation.tolist() == [0, 1, 2, 3, 4]
    assert_bits_equal(curves.fitness, np.stack([*fitnesses, all_nonfinite]))
    finite = SPECIAL[np.isfinite(SPECIAL)]
    assert curves.fitness_mean[3] == finite.mean() and curves.fitness_max[3] == finite.max()
    assert curves.fitness_min[3] == finite.min() and curves.fitness_std[3] == finite.std()
    assert curves.nonfinite_count.tolist() == [0, 0, 0, 3, 7]
    assert np.isnan(curves.fitness_mean[4])
    assert curves.sigma[2] == 0.1 * 0.999**2 and curves.env_steps.tolist()[-1] == 4000
    summary = db.list_runs()[0]
    assert summary.last_generation == 4
    assert summary.best_mean_fitness == np.nanmax(curves.fitness_mean)


def test_a_runs_pace_is_its_last_ten_generations_median(db):
    """One slow generation (a merge's K-Means, a kept checkpoint, a resume's first) does not
    move the pace, and so the ETA, that ``runs``, ``show`` and the dashboard give; generations
    older than the last ten do not count."""
    run_id = new_run(db)
    walls = [90.0] * 9 + [30.0] * 5 + [300.0] + [30.0] * 4  # the last ten: one merge among them
    for index, wall in enumerate(walls):
        db.record_generation(run_id, dataclasses.replace(generation(index), wall_time_s=wall), b"s")
    assert db.pace(run_id) == 30.0
    db.record_generation(run_id, dataclasses.replace(generation(19), wall_time_s=0.0), b"s")
    assert db.pace(run_id) == 30.0  # a generation that took no time is not counted


def test_checkpoints_roll_and_are_kept_at_merges_and_every_k(db):
    run_id = new_run(db)
    event_id = None
    for index in range(10):
        event = db.record_generation(
            run_id,
            generation(index),
            f"state {index}".encode(),
            merge=merge() if index == 4 else None,
            keep_every=3,
        )
        event_id = event_id or event
    kept = sql(db, "SELECT generation, kept FROM checkpoints ORDER BY generation")
    expected = [(2, "periodic"), (4, "merge"), (5, "periodic"), (8, "periodic"), (9, None)]
    assert kept == expected
    latest = db.latest_checkpoint(run_id)
    assert (latest.generation, latest.state, latest.assignment_version) == (9, b"state 9", 1)
    np.testing.assert_array_equal(latest.assignment, merge().assignment)
    point = db.get_merge_event(event_id)
    assert (point.event.generation, point.event.rules_before, point.event.rules_after) == (4, 12, 6)
    assert_bits_equal(point.event.rule_table_before, merge().rule_table_before)
    assert_bits_equal(point.event.rule_table_after, merge().rule_table_after)
    assert point.event.inertia == 1.25 and point.event.cluster_sizes.tolist() == [2] * 6
    assert (point.checkpoint.generation, point.checkpoint.state) == (4, b"state 4")
    np.testing.assert_array_equal(point.checkpoint.assignment, merge().assignment)
    assert [event.id for event in db.merge_events(run_id)] == [event_id]


def test_a_generation_is_all_or_nothing(db):
    run_id = new_run(db)
    db.record_generation(run_id, generation(0), b"zero")
    with pytest.raises(store.StoreError, match="database error"):
        db.record_generation(run_id, generation(0), b"again", merge=merge())  # duplicate row
    assert db.latest_checkpoint(run_id).state == b"zero"
    assert db.merge_events(run_id) == [] and len(db.generations(run_id).generation) == 1


def test_branch_lineage_and_its_starting_checkpoint(db):
    parent = new_run(db, name="parent")
    for index in range(3):
        at_merge = merge() if index == 1 else None
        db.record_generation(parent, generation(index), bytes([index]), merge=at_merge)
    event_id = db.merge_events(parent)[0].id
    point = db.get_merge_event(event_id)
    branch = db.create_run(
        name="branch",
        config={},
        seed=42,
        initial_assignment=point.checkpoint.assignment,
        branched_from_merge_id=event_id,
    )
    grandchild = new_run(db, name="grandchild")
    start = db.latest_checkpoint(branch)
    assert (start.run_id, start.generation, start.state) == (parent, 1, bytes([1]))
    db.set_status(branch, RunStatus.INTERRUPTED)
    resumed = db.resume_run(branch)  # killed before its first generation
    assert (resumed.run_id, resumed.generation, resumed.state) == (parent, 1, bytes([1]))
    assert db.generations(parent).generation.tolist() == [0, 1, 2]
    lineage = db.lineage(branch)
    assert lineage.run.parent_run_id == parent and lineage.run.branched_from_merge_id == event_id
    assert [run.name for run in lineage.ancestors] == ["parent"]
    assert [run.name for run in db.lineage(parent).children] == ["branch"]
    assert db.lineage(grandchild).ancestors == ()


def test_resume_deletes_what_lies_beyond_the_checkpoint(db):
    run_id = new_run(db)
    for index in range(4):
        db.record_generation(run_id, generation(index), bytes([index]))
    with pytest.raises(store.RunInProgressError, match="is running"):
        db.resume_run(run_id)
    db.set_status(run_id, RunStatus.INTERRUPTED)
    assert db.get_run(run_id).ended_at is not None
    # A writer that broke the one-transaction rule: generations without their checkpoint.
    sql(
        db,
        "INSERT INTO generations SELECT run_id, generation + 10, fitness_mean, fitness_max,"
        " fitness_min, fitness_std, nonfinite_count, sigma, learning_rate, rule_count,"
        " env_steps, wall_time_s, recorded_at, fitness, fitness_crc32 FROM generations",
    )
    checkpoint = db.resume_run(run_id)
    assert (checkpoint.generation, checkpoint.state) == (3, bytes([3]))
    assert db.generations(run_id).generation.tolist() == [0, 1, 2, 3]
    run = db.get_run(run_id)
    assert run.status is RunStatus.RUNNING and run.ended_at is None
    with pytest.raises(ValueError, match="resume_run"):
        db.set_status(run_id, RunStatus.RUNNING)


def create_run_in_another_process(url: str, name: str) -> None:
    """A real process that creates a RUNNING run, holds it, and exits (as if SIGKILLed)."""
    code = (
        "import sys; from antmorph.store import RunStore; "
        "RunStore(sys.argv[1]).create_run(name=sys.argv[2], config={}, seed=0, "
        "initial_assignment=None)"
    )
    subprocess.run([sys.executable, "-c", code, url, name], check=True, timeout=120)


@pytest.mark.e2e
def test_a_run_whose_holder_is_gone_is_stale_at_once_and_resumes_without_force(db):
    create_run_in_another_process(str(db.url.render_as_string(False)), "dead")
    alive, done = new_run(db, "alive"), new_run(db, "done")
    db.set_status(done, RunStatus.FINISHED)
    states = {summary.run.name: summary.run.state for summary in db.list_runs()}
    assert states == {"dead": store.STALE, "alive": "RUNNING", "done": "FINISHED"}
    assert [run.name for run in db.stale_runs()] == ["dead"]
    dead = db.get_run("dead")
    assert dead.holder.endswith(f"@{socket.gethostname()}")
    assert db.resume_run(dead.id) is None  # no flag: its holder is gone; nothing done yet
    assert db.get_run(dead.id).holder == f"{os.getpid()}@{socket.gethostname()}"
    assert db.stale_runs() == []
    for force in (False, True):  # a live holder on this host is never overridden
        with pytest.raises(store.RunInProgressError, match=f"process {os.getpid()} on this host"):
            db.resume_run(alive, force=force)


def test_a_recycled_pid_is_not_the_holder(db):
    run_id = new_run(db)
    # The holder's pid exists (it is ours) but that process started at another moment.
    (start,) = sql(db, "SELECT holder_start FROM runs WHERE id = :id", id=run_id)[0]
    recycled = start.rsplit("/", 1)[0] + "/1"
    sql(db, "UPDATE runs SET holder_start = :start WHERE id = :id", start=recycled, id=run_id)
    assert db.get_run(run_id).state == store.STALE
    db.resume_run(run_id)
    assert db.get_run(run_id).state == "RUNNING"


def test_a_holder_on_another_host_falls_back_to_the_heartbeat(database_url):  # noqa: F811
    # The heartbeat ages by an UPDATE, not by waiting: a loaded machine cannot make a fresh
    # heartbeat look stale (a 0.5 s grace period and a 0.6 s sleep could, either way round).
    with RunStore(database_url, stale_after_s=60) as db:
        run_id = new_run(db, "elsewhere")
        sql(
            db,
            "UPDATE runs SET holder_host = 'node-17', holder_pid = 4242 WHERE id = :id",
            id=run_id,
        )
        assert db.get_run(run_id).state == "RUNNING"
        with pytest.raises(store.RunInProgressError, match="process 4242 on node-17.*heartbeat"):
            db.resume_run(run_id)
        sql(db, "UPDATE runs SET heartbeat_at = heartbeat_at - 61 WHERE id = :id", id=run_id)
        assert db.get_run(run_id).state == store.STALE
        db.resume_run(run_id)
        other = new_run(db, "forced")
        sql(db, "UPDATE runs SET holder_host = 'node-17' WHERE id = :id", id=other)
        db.resume_run(other, force=True)  # the user knows that process is dead


def test_a_process_that_lost_its_run_stops_writing_it(db):
    run_id = new_run(db)
    db.record_generation(run_id, generation(0), b"zero")
    # Another machine resumed it with --force while this process was still alive.
    sql(db, "UPDATE runs SET holder_host = 'node-17', holder_pid = 4242 WHERE id = :id", id=run_id)
    for write in (
        lambda: db.record_generation(run_id, generation(1), b"one"),
        lambda: db.heartbeat(run_id),
        lambda: db.set_status(run_id, RunStatus.FAILED),
    ):
        with pytest.raises(store.RunTakenOverError, match="now held by process 4242 on node-17"):
            write()
    assert db.generations(run_id).generation.tolist() == [0]
    assert db.get_run(run_id).status is RunStatus.RUNNING


def test_evaluations_round_trip(db):
    run_id = new_run(db)
    episodes = [
        EvaluationEpisode(name, ankles, episode, score, 1.0, 2.0, -0.5, -0.1, 0.0, 1000)
        for name, ankles in (("standard", (0.4,) * 4), ("FL-0.35", (0.35, 0.4, 0.4, 0.4)))
        for episode, score in enumerate([1.5, np.inf, np.nan])
    ]
    first = db.record_evaluation(run_id, 1599, episodes)
    second = db.record_evaluation(run_id, 600, episodes[:1])
    batches = db.evaluations(run_id)
    assert [(batch.id, batch.generation) for batch in batches] == [(first, 1599), (second, 600)]
    got = batches[0].episodes
    assert [e.score for e in got[:2]] == [1.5, np.inf] and np.isnan(got[2].score)
    assert [dataclass_without_score(e) for e in got] == list(map(dataclass_without_score, episodes))
    assert batches[1].episodes == tuple(episodes[:1])


def dataclass_without_score(episode: EvaluationEpisode) -> tuple:
    return (episode.morphology, episode.ankles, episode.episode, episode.steps, episode.progress)


def test_store_pickles_as_its_url(db):
    run_id = new_run(db)
    clone = pickle.loads(pickle.dumps(db))
    assert clone.url == db.url and clone.get_run(run_id).name == "run"
    clone.close()


def test_missing_database_is_not_created_when_asked_not_to(tmp_path):
    path = tmp_path / "missing.db"
    with pytest.raises(store.MissingDatabaseError, match="no antmorph database at"):
        RunStore(path, create=False)
    assert not path.exists()


@pytest.mark.parametrize(
    "make_file",
    [
        pytest.param(lambda path: path.write_bytes(np.random.bytes(8192)), id="random-binary"),
        pytest.param(
            lambda path: sqlite3.connect(path).execute("CREATE TABLE t (x)").connection.commit(),
            id="other-sqlite",
        ),
        pytest.param(lambda path: _wal_sqlite(path), id="other-sqlite-wal"),
    ],
)
def test_foreign_files_are_refused_and_left_untouched(tmp_path, make_file):
    path = tmp_path / "foreign.db"
    make_file(path)
    before = sorted(p.name for p in tmp_path.iterdir()), path.read_bytes()
    for attempt in (lambda: RunStore(path), lambda: store.upgrade(path)):
        with pytest.raises(store.NotAnAntmorphDatabaseError, match="left untouched"):
            attempt()
    assert (sorted(p.name for p in tmp_path.iterdir()), path.read_bytes()) == before


def _wal_sqlite(path):
    connection = sqlite3.connect(path)
    connection.execute("PRAGMA journal_mode=WAL")
    connection.execute("CREATE TABLE t (x)")
    connection.commit()
    connection.close()


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "antmorph.db"
    RunStore(path).close()
    with sqlite3.connect(path) as raw:
        raw.execute("UPDATE antmorph_meta SET schema_version = 99, library_version = '9.0'")
    for attempt in (lambda: RunStore(path), lambda: store.upgrade(path)):
        with pytest.raises(store.SchemaTooNewError, match="created by a newer antmorph"):
            attempt()


def test_older_schema_asks_for_the_upgrade_command_and_upgrades(tmp_path, monkeypatch):
    path = tmp_path / "antmorph.db"
    with RunStore(path) as db:
        run_id = new_run(db)
        db.record_generation(run_id, generation(0), b"state")
        indexes_before = _index_names(path)

    def add_notes_column(connection):
        connection.exec_driver_sql("ALTER TABLE runs ADD COLUMN notes TEXT")

    # This antmorph is one schema ahead of the file: the next schema adds runs.notes.
    current = store_schema.SCHEMA_VERSION
    monkeypatch.setattr(store_schema, "SCHEMA_VERSION", current + 1)
    monkeypatch.setitem(store_schema.MIGRATIONS, current, add_notes_column)
    with pytest.raises(store.SchemaTooOldError) as refused:
        RunStore(path)
    assert f"antmorph db upgrade --db {path}" in str(refused.value)
    assert "\n" not in str(refused.value)
    assert store.upgrade(path) == (current, current + 1)
    assert store.upgrade(path) == (current + 1, current + 1)  # idempotent
    assert _index_names(path) == indexes_before
    with RunStore(path, create=False) as db:
        assert db.generations(run_id).generation.tolist() == [0]
    columns = [row[1] for row in sqlite3.connect(path).execute("PRAGMA table_info(runs)")]
    assert "notes" in columns


def _index_names(path) -> set[str]:
    rows = sqlite3.connect(path).execute("SELECT name FROM sqlite_master WHERE type = 'index'")
    return {row[0] for row in rows}


def test_sqlite_connection_policy(sqlite_db, tmp_path):
    db = sqlite_db
    raw = sqlite3.connect(tmp_path / "antmorph.db")
    assert raw.execute("PRAGMA journal_mode").fetchone() == ("wal",)
    with db._engine.connect() as connection:
        pragma = connection.exec_driver_sql
        assert pragma("PRAGMA foreign_keys").scalar() == 1
        assert pragma("PRAGMA synchronous").scalar() == 1  # NORMAL
        assert pragma("PRAGMA busy_timeout").scalar() == 20000


# -- schema 3: integrity, consistent reads, names, management ------------------------------------


def flip_a_bit(db: RunStore, table: str, column: str, where: str) -> None:
    """Corrupt one stored blob in place, as a failing disk would: one bit, same length."""
    [(key, blob)] = sql(
        db,
        f"SELECT {'rowid' if table == 'generations' else 'id'}, {column} "
        f"FROM {table} WHERE {where}",
    )
    damaged = bytearray(blob)
    damaged[len(damaged) // 2] ^= 0x04
    key_column = "rowid" if table == "generations" else "id"
    sql(
        db,
        f"UPDATE {table} SET {column} = :blob WHERE {key_column} = :key",
        blob=bytes(damaged),
        key=key,
    )


def test_a_flipped_bit_in_any_blob_is_one_line_naming_run_generation_and_blob(sqlite_db):
    db = sqlite_db
    run_id = new_run(db, "damaged")
    for index in range(3):
        db.record_generation(
            run_id, generation(index), bytes(range(256)) * 4, merge=merge() if index == 1 else None
        )
    assert db.check(network_of=initial_network) == []
    [event] = db.merge_events(run_id)
    cases = [
        ("checkpoints", "state", "generation = 1", lambda: db.get_merge_event(event.id)),
        ("checkpoints", "state", "generation = 2", lambda: db.latest_checkpoint(run_id)),
        ("generations", "fitness", "generation = 0", lambda: db.generations(run_id)),
        ("merge_events", "rule_table_after", "generation = 1", lambda: db.merge_events(run_id)),
        ("merge_events", "cluster_sizes", "generation = 1", lambda: db.get_merge_event(event.id)),
        ("rule_assignments", "rule_index", "version = 1", lambda: db.latest_checkpoint(run_id)),
    ]
    for table, column, where, read in cases:
        flip_a_bit(db, table, column, where)
        with pytest.raises(store.CorruptBlobError) as caught:
            read()
        message = str(caught.value)
        assert f"{table}.{column} of run 'damaged' (id {run_id})" in message, message
        assert "generation" in message and "\n" not in message
        [found] = db.check(network_of=initial_network)
        assert f"{table}.{column}" in found and where.split(" = ")[1] in found
        flip_a_bit(db, table, column, where)  # the same bit again: repaired
        assert db.check(network_of=initial_network) == []


def test_runs_in_every_state_read_back(db):
    empty = new_run(db, "empty")  # no generation, no checkpoint
    curves = db.generations(empty)
    assert curves.fitness.shape == (0, 0) and curves.generation.size == 0
    assert db.latest_checkpoint(empty) is None and db.merge_events(empty) == []
    failed = new_run(db, "failed")
    db.record_generation(failed, generation(0), b"s")
    db.set_status(failed, RunStatus.FAILED)
    states = {s.run.name: (s.run.state, s.last_generation) for s in db.list_runs()}
    assert states == {"empty": ("RUNNING", None), "failed": ("FAILED", 0)}


def test_reading_shares_one_snapshot_and_is_reentrant(database_url):  # noqa: F811
    with RunStore(database_url) as writer, RunStore(database_url, create=False) as reader:
        run_id = new_run(writer)
        writer.record_generation(run_id, generation(0), b"zero")
        with reader.reading():
            before = reader.generations(run_id).generation.tolist()
            writer.record_generation(run_id, generation(1), b"one")  # commits meanwhile
            with reader.reading():
                assert reader.latest_checkpoint(run_id).state == b"zero"
            assert reader.list_runs()[0].last_generation == 0
            assert reader.generations(run_id).generation.tolist() == before == [0]
            with pytest.raises(RuntimeError, match="write inside reading"):
                reader.heartbeat(run_id)
        assert reader.latest_checkpoint(run_id).state == b"one"


def test_names_that_would_read_as_ids_are_refused(db):
    for bad in ("1", "007", "", "   "):
        with pytest.raises(store.InvalidRunNameError):
            new_run(db, bad)
    run_id = new_run(db, "[/]")
    with pytest.raises(store.InvalidRunNameError, match="would read as a run id"):
        db.rename_run(run_id, "42")
    assert db.get_run("[/]").id == run_id and db.get_run(str(run_id)).name == "[/]"


def test_rename_tag_and_note(db):
    first, second = new_run(db, "first"), new_run(db, "second")
    assert db.rename_run(first, "renamed").name == "renamed"
    with pytest.raises(store.DuplicateRunNameError):
        db.rename_run(first, "second")
    assert db.tag_run(first, add=["paper", "seed-1"]).tags == ("paper", "seed-1")
    assert db.tag_run(first, add=["paper"], remove=["seed-1"]).tags == ("paper",)
    db.tag_run(second, add=["paper", "ablation"])
    assert db.note_run(second, "σ too high [red]").note == "σ too high [red]"
    assert db.get_run(second).note == "σ too high [red]"
    assert db.note_run(second, "").note is None
    assert [s.run.name for s in db.find_runs(tags=["paper"])] == ["renamed", "second"]
    assert [s.run.name for s in db.find_runs(tags=["paper", "ablation"])] == ["second"]
    assert [s.run.name for s in db.find_runs(name="re*")] == ["renamed"]
    assert [s.run.name for s in db.find_runs(states=["finished"])] == []
    with pytest.raises(store.InvalidRunNameError):
        db.tag_run(first, add=[" padded "])


def test_delete_takes_branches_and_nothing_else(db):
    parent = new_run(db, "parent")
    for index in range(3):
        db.record_generation(
            parent, generation(index), bytes([index]), merge=merge() if index == 1 else None
        )
    db.set_status(parent, RunStatus.FINISHED)
    [event] = db.merge_events(parent)
    child = db.create_run(
        name="child",
        config={},
        seed=42,
        initial_assignment=np.arange(48) % 6,
        branched_from_merge_id=event.id,
    )
    db.record_generation(child, generation(2), b"c")
    db.set_status(child, RunStatus.FINISHED)
    other = new_run(db, "other")
    db.record_generation(other, generation(0), b"o")
    db.tag_run(other, add=["keep"])
    db.set_status(other, RunStatus.FINISHED)
    db.record_evaluation(
        child,
        2,
        [EvaluationEpisode("standard", (0.4,) * 4, 0, 1.0, 1.0, 2.0, -0.5, -0.1, 0.0, 10, "walk")],
    )
    before = export_all(db, other)
    busy = new_run(db, "busy")
    with pytest.raises(store.RunInProgressError):
        db.delete_runs(["busy"])
    assert [r.name for r in db.branches("parent")] == ["child"]
    deleted = db.delete_runs(["parent"])
    assert [r.name for r in deleted] == ["parent", "child"]
    assert [s.run.name for s in db.list_runs()] == ["other", "busy"]
    assert export_all(db, other) == before
    assert db.check(network_of=initial_network) == []
    for table in (
        "generations",
        "checkpoints",
        "merge_events",
        "rule_assignments",
        "evaluation_batches",
    ):
        runs_left = {row[0] for row in sql(db, f"SELECT DISTINCT run_id FROM {table}")}
        assert runs_left <= {other, busy}, table


def export_all(db: RunStore, run_id: int) -> tuple:
    curves = db.generations(run_id)
    info = db.get_run(run_id)
    return (info, curves.fitness.tobytes(), db.latest_checkpoint(run_id).state)


def read_only_directory(tmp_path: Path) -> Path:
    """A directory this process cannot write: chmod for a normal user; a read-only bind mount
    for root (which ignores permissions); skip where neither is possible."""
    source, view = tmp_path / "data", tmp_path / "view"
    source.mkdir()
    view.mkdir()
    if os.geteuid() != 0:
        return source
    mounted = subprocess.run(["mount", "--bind", str(source), str(view)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot make a read-only directory as root here: {mounted.stderr!r}")
    subprocess.run(["mount", "-o", "remount,ro,bind", str(view)], check=True)
    return view


@pytest.fixture
def read_only_dir(tmp_path):
    directory = read_only_directory(tmp_path)
    writable = tmp_path / "data"
    yield directory, writable
    if directory != writable:  # lazily: an engine this process caches may still hold the file
        subprocess.run(["umount", "--lazy", str(directory)], check=False)
    else:
        writable.chmod(0o755)


def test_a_database_in_a_read_only_directory_can_be_read(read_only_dir):
    directory, writable = read_only_dir
    with RunStore(writable / "antmorph.db") as db:
        run_id = new_run(db)
        db.record_generation(run_id, generation(0), b"zero")
        db.set_status(run_id, RunStatus.FINISHED)
    if directory == writable:
        writable.chmod(0o555)
    with RunStore(directory / "antmorph.db", create=False) as db:
        assert db.read_only
        with db.reading():
            assert db.generations(run_id).generation.tolist() == [0]
            assert db.check(network_of=initial_network) == []
        with pytest.raises(store.ReadOnlyDatabaseError, match="read-only here"):
            db.rename_run(run_id, "other")
    assert sorted(p.name for p in directory.iterdir()) == ["antmorph.db"]


def test_backup_is_one_consistent_file_while_a_run_writes(tmp_path):
    path = tmp_path / "antmorph.db"
    with RunStore(path) as db:
        run_id = new_run(db)
        for index in range(5):
            db.record_generation(run_id, generation(index), bytes([index]) * 1000)
        # The generations so far sit in the -wal file: copying antmorph.db alone would lose them.
        assert Path(f"{path}-wal").stat().st_size > 0
        size = db.backup(tmp_path / "copy.db")
        with pytest.raises(store.StoreError, match="never overwrites"):
            db.backup(tmp_path / "copy.db")
        db.record_generation(run_id, generation(5), b"later")
    assert size == (tmp_path / "copy.db").stat().st_size
    assert not (tmp_path / "copy.db-wal").exists()
    with sqlite3.connect(tmp_path / "copy.db") as raw:
        assert raw.execute("PRAGMA journal_mode").fetchone() == ("delete",)
    with RunStore(tmp_path / "copy.db", create=False) as copy:
        assert copy.generations(run_id).generation.tolist() == [0, 1, 2, 3, 4]
        assert copy.check(network_of=initial_network) == []


def test_ctrl_c_inside_a_commit_reaches_the_caller_as_ctrl_c(db):
    """A KeyboardInterrupt that lands inside ``commit()`` after the database committed (here:
    in SQLAlchemy's after-commit step) leaves a session that refuses a rollback. The interrupt
    must still reach the caller, so that the command prints `interrupted:` and exits 130, not
    "database error: This session is in 'committed' state" and 1 (seen once in a full run of
    tests/test_manage.py's live-run test); what was committed stays committed."""
    from sqlalchemy import event
    from sqlalchemy.orm import Session

    def interrupt(session) -> None:
        event.remove(Session, "after_commit", interrupt)  # once
        raise KeyboardInterrupt

    event.listen(Session, "after_commit", interrupt)
    try:
        with pytest.raises(KeyboardInterrupt):
            new_run(db, "interrupted-in-commit")
    finally:
        if event.contains(Session, "after_commit", interrupt):
            event.remove(Session, "after_commit", interrupt)
    assert db.get_run("interrupted-in-commit").name == "interrupted-in-commit"
