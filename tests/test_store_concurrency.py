"""The store under real concurrency: parallel writers, readers during writes, SIGKILL mid-write.

Every process here is a real one (``multiprocessing`` spawn or a subprocess) on a real SQLite file.
"""

from __future__ import annotations

import multiprocessing
import os
import random
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from antmorph.store import SCHEMA_VERSION, GenerationRecord, RunStore

pytestmark = pytest.mark.e2e

POPULATION = 50


def fitness_of(generation: int) -> np.ndarray:
    """What the writers record, so any reader can check every row it sees."""
    return np.random.default_rng(generation).normal(size=POPULATION)


def record(index: int) -> GenerationRecord:
    return GenerationRecord(index, fitness_of(index), 0.1, 0.1, 12, 1000, 0.01)


def checkpoint_of(generation: int, size: int) -> bytes:
    return generation.to_bytes(4, "little") * (size // 4)


def write_run(path: str, name: str, generations: int) -> None:
    with RunStore(path) as db:
        run_id = db.create_run(name=name, config={}, seed=0, initial_assignment=None)
        for index in range(generations):
            db.record_generation(run_id, record(index), checkpoint_of(index, 10_000), keep_every=50)


def open_store(path: str) -> None:
    RunStore(path).close()


def open_and_write_for(path: str, name: str, seconds: float) -> None:
    """Open the store, add a run, close it, again and again: every open checks the file's
    schema read-only while the other process creates and deletes its -wal."""
    end, n = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        with RunStore(path) as db:
            db.create_run(name=f"{name}-{n}", config={}, seed=0, initial_assignment=None)
        n += 1


def test_opening_while_another_process_opens_and_closes_never_fails(tmp_path):
    path = str(tmp_path / "antmorph.db")
    RunStore(path).close()
    context = multiprocessing.get_context("spawn")
    workers = [
        context.Process(target=open_and_write_for, args=(path, name, 4.0)) for name in ("a", "b")
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=120)
    assert [worker.exitcode for worker in workers] == [0, 0]


def test_two_processes_write_two_runs_into_one_file(tmp_path):
    path = str(tmp_path / "antmorph.db")
    context = multiprocessing.get_context("spawn")
    writers = [context.Process(target=write_run, args=(path, f"run-{i}", 300)) for i in range(2)]
    for writer in writers:
        writer.start()
    for writer in writers:
        writer.join(timeout=120)
    assert [writer.exitcode for writer in writers] == [0, 0]
    with RunStore(path, create=False) as db:
        for summary in db.list_runs():
            curves = db.generations(summary.run.id)
            assert curves.generation.tolist() == list(range(300))
            assert (
                curves.fitness.tobytes() == np.stack([fitness_of(g) for g in range(300)]).tobytes()
            )
            assert db.latest_checkpoint(summary.run.id).state == checkpoint_of(299, 10_000)
        assert sorted(summary.run.name for summary in db.list_runs()) == ["run-0", "run-1"]


def test_concurrent_first_opens_create_the_schema_once(tmp_path):
    path = str(tmp_path / "antmorph.db")
    context = multiprocessing.get_context("spawn")
    openers = [context.Process(target=open_store, args=(path,)) for _ in range(6)]
    for opener in openers:
        opener.start()
    for opener in openers:
        opener.join(timeout=60)
    assert [opener.exitcode for opener in openers] == [0] * 6
    rows = sqlite3.connect(path).execute("SELECT schema_version FROM antmorph_meta").fetchall()
    assert rows == [(SCHEMA_VERSION,)]


WRITER = textwrap.dedent(
    """
    import sys
    from antmorph.store import RunStore
    from test_store_concurrency import checkpoint_of, record

    path, name, size = sys.argv[1], sys.argv[2], int(sys.argv[3])
    db = RunStore(path, stale_after_s=0.0)
    known = {summary.run.name: summary.run.id for summary in db.list_runs()}
    if name in known:
        run_id = known[name]
        checkpoint = db.resume_run(run_id)
        start = checkpoint.generation + 1 if checkpoint else 0
    else:
        run_id, start = db.create_run(name=name, config={}, seed=0, initial_assignment=None), 0
    for index in range(start, 100_000):
        db.record_generation(run_id, record(index), checkpoint_of(index, size), keep_every=7)
        print(index, flush=True)
    """
)


def start_writer(path: Path, name: str, checkpoint_size: int) -> subprocess.Popen:
    environment = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parent), *sys.path])
    )
    return subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), name, str(checkpoint_size)],
        stdout=subprocess.PIPE,
        text=True,
        env=environment,
    )


def committed_before_kill(writer: subprocess.Popen, at_least: int) -> list[int]:
    """Let the writer commit a few generations, SIGKILL it at a random moment, return what it
    had reported committed."""
    printed = [int(writer.stdout.readline()) for _ in range(at_least)]
    time.sleep(random.uniform(0.0, 0.05))
    os.kill(writer.pid, signal.SIGKILL)
    printed += [int(line) for line in writer.stdout.read().split()]
    writer.wait(timeout=30)
    return printed


def test_a_writer_killed_mid_transaction_loses_nothing_committed(tmp_path):
    path = tmp_path / "antmorph.db"
    checkpoint_size = 61_440 * 3 * 8  # the size of a real ES state
    reported: list[int] = []
    for _ in range(3):  # kill, resume, kill, resume, kill
        writer = start_writer(path, "killed", checkpoint_size)
        reported += committed_before_kill(writer, at_least=random.randint(3, 12))

        connection = sqlite3.connect(path)
        assert connection.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        connection.close()
        with RunStore(path, create=False) as db:
            run_id = db.get_run("killed").id
            stored = db.generations(run_id)
            last = int(stored.generation[-1])
            assert stored.generation.tolist() == list(range(last + 1))
            assert set(reported) <= set(stored.generation.tolist())
            assert last <= max(reported) + 1  # at most the one committed but not yet reported
            assert (
                stored.fitness.tobytes()
                == np.stack([fitness_of(g) for g in range(last + 1)]).tobytes()
            )
            checkpoint = db.latest_checkpoint(run_id)
            assert checkpoint.generation == last
            assert checkpoint.state == checkpoint_of(last, checkpoint_size)


def test_a_reader_sees_consistent_progress_while_a_run_writes(tmp_path):
    path = tmp_path / "antmorph.db"
    RunStore(path).close()
    writer = start_writer(path, "written", 100_000)
    writer.stdout.readline()
    seen = -1
    with RunStore(path, create=False) as db:
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            [summary] = db.list_runs()
            assert summary.last_generation >= seen
            curves = db.generations(summary.run.id)
            assert curves.generation.tolist() == list(range(len(curves.generation)))
            assert db.latest_checkpoint(summary.run.id).generation >= curves.generation[-1]
            seen = int(curves.generation[-1])
    writer.kill()
    writer.wait(timeout=30)
    assert seen > 10
