"""PostgreSQL as a shared server: first runs racing on an empty database, several writers with
readers. Real server (``$ANTMORPH_TEST_PG_URL``), real processes."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from stores import postgres_url  # noqa: F401  (the fixture)

from antmorph.evolution.checkpoints import initial_network
from antmorph.store import SCHEMA_VERSION, GenerationRecord, RunStore

FIRST_RUN = textwrap.dedent(
    """
    import sys
    import numpy as np
    from antmorph.store import GenerationRecord, RunStore

    url, name, generations = sys.argv[1], sys.argv[2], int(sys.argv[3])
    with RunStore(url) as db:  # the first open of an empty database creates the schema
        run_id = db.create_run(name=name, config={}, seed=0, initial_assignment=np.arange(12))
        for g in range(generations):
            fitness = np.random.default_rng(g).normal(size=10)
            db.record_generation(run_id, GenerationRecord(g, fitness, 0.1, 0.1, 12, 10, 0.0),
                                 bytes([g % 256]) * 5000)
    """
)


def start(url: str, name: str, generations: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", FIRST_RUN, url, name, str(generations)],
        stderr=subprocess.PIPE,
        text=True,
    )


def test_concurrent_first_runs_on_an_empty_database_all_succeed(postgres_url):  # noqa: F811
    processes = [start(postgres_url, f"first-{i}", 3) for i in range(12)]
    # and two through the real command line, racing the others
    command = [
        sys.executable,
        "-m",
        "antmorph",
        "run",
        "--preset",
        "demo",
        "--generations",
        "1",
        "--popsize",
        "2",
        "--episode-steps",
        "5",
        "--merge-at",
        "none",
        "--executor",
        "serial",
        "--db",
        postgres_url,
    ]
    processes += [
        subprocess.Popen(
            [*command, "--name", f"cli-{i}"],
            stderr=subprocess.PIPE,
            text=True,
            stdout=subprocess.DEVNULL,
        )
        for i in range(2)
    ]
    failures = []
    for process in processes:
        _, stderr = process.communicate(timeout=600)
        if process.returncode != 0:
            failures.append(stderr.strip().splitlines()[-1:])
    assert failures == []
    with RunStore(postgres_url, create=False) as db:
        names = sorted(summary.run.name for summary in db.list_runs())
        assert names == sorted([f"first-{i}" for i in range(12)] + ["cli-0", "cli-1"])
        with db._engine.connect() as connection:
            meta = connection.exec_driver_sql("SELECT schema_version FROM antmorph_meta").all()
        assert meta == [(SCHEMA_VERSION,)]
        assert db.check(network_of=initial_network) == []


def test_several_writers_with_readers_lose_nothing(postgres_url):  # noqa: F811
    RunStore(postgres_url).close()
    generations = 60
    writers = [start(postgres_url, f"writer-{i}", generations) for i in range(3)]
    reads = 0
    with RunStore(postgres_url, create=False) as db:
        while any(writer.poll() is None for writer in writers):
            with db.reading():
                for summary in db.list_runs():
                    curves = db.generations(summary.run.id)
                    done = curves.generation.size
                    assert curves.generation.tolist() == list(range(done))
                    checkpoint = db.latest_checkpoint(summary.run.id)
                    if done:
                        assert checkpoint.generation == done - 1
                        assert checkpoint.state == bytes([(done - 1) % 256]) * 5000
            reads += 1
            time.sleep(0.01)
        assert [writer.wait() for writer in writers] == [0, 0, 0], [
            writer.stderr.read() for writer in writers
        ]
        expected = np.stack([np.random.default_rng(g).normal(size=10) for g in range(generations)])
        for summary in db.list_runs():
            curves = db.generations(summary.run.id)
            assert curves.generation.tolist() == list(range(generations))
            assert curves.fitness.tobytes() == expected.tobytes()
    assert reads > 5


def test_a_generation_record_on_postgres_round_trips_special_floats(postgres_url):  # noqa: F811
    special = np.array([np.nan, np.inf, -np.inf, -0.0, 5e-324, 1e150])
    with RunStore(postgres_url) as db:
        run_id = db.create_run(name="special", config={}, seed=2**63 - 1, initial_assignment=None)
        db.record_generation(run_id, GenerationRecord(0, special, 0.1, 0.1, 0, 1, 0.0), b"s")
        assert db.generations(run_id).fitness.tobytes() == special.tobytes()
        assert db.get_run(run_id).seed == 2**63 - 1


def test_the_server_url_without_a_driver_uses_psycopg(postgres_url):  # noqa: F811
    plain = postgres_url.replace("postgresql+psycopg://", "postgresql://")
    with RunStore(plain) as db:
        assert db.url.drivername == "postgresql+psycopg"
        assert db.list_runs() == []


pytestmark = [pytest.mark.timeout(900), pytest.mark.postgres, pytest.mark.e2e]


@pytest.fixture
def own_server():
    """(URL, socket directory) of a PostgreSQL server of this test's own (.ci/postgres): the
    restart below must not cut the connections of tests on the shared server (other xdist
    workers run them meanwhile)."""
    import glob
    import tempfile

    if not glob.glob("/usr/lib/postgresql/*/bin/initdb"):
        pytest.skip("no PostgreSQL server binaries: cannot start a server to restart")
    script = Path(__file__).resolve().parents[1] / ".ci" / "postgres"
    directory = tempfile.mkdtemp(prefix="antmorph-pg-restart.")
    try:
        started = subprocess.run(
            ["bash", str(script), "start", directory],
            capture_output=True,
            text=True,
            timeout=120,
            check=True,
        )
        yield started.stdout.strip(), Path(directory)
    finally:
        subprocess.run(["bash", str(script), "stop", directory], capture_output=True, timeout=120)


def test_a_server_restart_mid_run_never_leaves_the_run_running_for_ever(own_server):
    """The writer either reconnects and goes on, or fails and exits; either way its run ends
    up resumable at once (its holder is checked), and no committed generation is lost."""
    url, socket_dir = own_server
    writer = start(url, "restarted", 100_000)
    deadline = time.monotonic() + 120
    while not generations_of(url, "restarted"):
        assert writer.poll() is None and time.monotonic() < deadline, writer.stderr.read()
        time.sleep(0.1)
    restart = Path(__file__).resolve().parents[1] / ".ci" / "postgres"
    subprocess.run([str(restart), "restart", str(socket_dir)], check=True, timeout=120)
    after_restart = generations_of(url, "restarted")
    # The event, not a guessed time: it commits again (reconnected) or it exits (failed).
    deadline = time.monotonic() + 120
    while writer.poll() is None and generations_of(url, "restarted") <= after_restart:
        assert time.monotonic() < deadline, "alive but no generation since the restart"
        time.sleep(0.05)
    if writer.poll() is None:  # it reconnected (pool_pre_ping): it is committing again
        assert generations_of(url, "restarted") > after_restart
        assert RunStore(url, create=False).get_run("restarted").state == "RUNNING"
    writer.kill()  # then it dies, as a process may at any time
    writer.wait(timeout=60)
    with RunStore(url, create=False) as db:
        run = db.get_run("restarted")
        assert run.state in ("STALE", "FAILED"), run.state  # never RUNNING with no process
        done = db.generations(run.id).generation.tolist()
        assert done == list(range(len(done)))
        checkpoint = db.resume_run(run.id)  # no flag needed
        assert checkpoint.generation == done[-1]


def generations_of(url: str, name: str) -> int:
    try:
        with RunStore(url, create=False) as db:
            return len(db.generations(db.get_run(name).id).generation)
    except Exception:
        return 0


def test_a_sqlite_file_made_after_a_postgresql_database_has_every_foreign_key(
    postgres_url,  # noqa: F811
    tmp_path,
):
    """SQLAlchemy's ALTER for the schema's one circular key (runs.branched_from_merge_id →
    merge_events) switched that key off for every later CREATE TABLE in the process: a SQLite
    file made after a PostgreSQL database lacked it."""
    import sqlite3

    first = tmp_path / "first.db"
    RunStore(first).close()
    RunStore(postgres_url).close()
    later = tmp_path / "later.db"
    RunStore(later).close()

    def keys(path):
        with sqlite3.connect(path) as connection:
            return connection.execute("PRAGMA foreign_key_list(runs)").fetchall()

    assert ("merge_events", "branched_from_merge_id") in {(k[2], k[3]) for k in keys(later)}
    assert keys(later) == keys(first)
