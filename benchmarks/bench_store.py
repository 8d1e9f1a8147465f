"""Run-store speed: listing 1,000 runs, reading a full run's curves, writing one generation,
on SQLite and on PostgreSQL.

The full run is the paper's: 1,600 generations at population 500, each written with a
realistic checkpoint (the ES mean and Adam's two moments for 61,440 parameters, float64) and a
kept snapshot every 100 generations. Times are best-of-5 reads and the mean write (checksums
included). The PostgreSQL write is measured on ``--pg URL`` or ``$ANTMORPH_TEST_PG_URL``, else on
a throwaway local server (``.ci/postgres``) when one can be started; its run is deleted after.

    python benchmarks/bench_store.py [--runs 1000] [--generations 1600] [--pg-generations 200]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from antmorph.store import GenerationRecord, RunStore

PARAMETERS = 61_440
POPULATION = 500


def best_time(function, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def record(index: int, rng: np.random.Generator) -> GenerationRecord:
    return GenerationRecord(index, rng.normal(size=POPULATION), 0.1, 0.1, 12_288, 500_000, 20.0)


def postgres_write_ms(url: str, generations: int, checkpoint: bytes) -> float:
    """Mean time to commit one generation into a PostgreSQL database; the run is removed after."""
    rng = np.random.default_rng(1)
    with RunStore(url) as db:
        run_id = db.create_run(
            name=f"bench-{uuid.uuid4().hex[:8]}", config={}, seed=0, initial_assignment=None
        )
        start = time.perf_counter()
        for index in range(generations):
            db.record_generation(run_id, record(index, rng), checkpoint, keep_every=100)
        write_s = (time.perf_counter() - start) / generations
        db.set_status(run_id, "FINISHED")
        db.delete_runs([run_id])
    return write_s * 1e3


def postgres_url(requested: str | None):
    """(url, directory of a server started here or None); url None when there is no server."""
    url = requested or os.environ.get("ANTMORPH_TEST_PG_URL")
    if url:
        return url, None
    script = Path(__file__).resolve().parents[1] / ".ci" / "postgres"
    directory = tempfile.mkdtemp(prefix="antmorph-bench-pg.")
    started = subprocess.run([str(script), "start", directory], capture_output=True, text=True)
    if started.returncode != 0:
        print(f"no PostgreSQL server: {started.stderr.strip().splitlines()[-1:]}")
        return None, None
    return started.stdout.strip(), directory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--generations", type=int, default=1600)
    parser.add_argument("--pg", metavar="URL", help="PostgreSQL database to measure writes on.")
    parser.add_argument("--pg-generations", type=int, default=200)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    checkpoint = rng.normal(size=3 * PARAMETERS).tobytes()

    url, server = postgres_url(args.pg)
    try:
        pg_ms = math.nan if url is None else postgres_write_ms(url, args.pg_generations, checkpoint)
    finally:
        if server is not None:
            script = Path(__file__).resolve().parents[1] / ".ci" / "postgres"
            subprocess.run([str(script), "stop", server], check=False)

    with tempfile.TemporaryDirectory() as directory, RunStore(Path(directory) / "b.db") as db:
        full_run = db.create_run(name="full", config={}, seed=0, initial_assignment=None)
        start = time.perf_counter()
        for index in range(args.generations):
            db.record_generation(full_run, record(index, rng), checkpoint, keep_every=100)
        write_s = (time.perf_counter() - start) / args.generations

        for run in range(args.runs - 1):
            run_id = db.create_run(
                name=f"run-{run}", config={}, seed=run, initial_assignment=None, provenance={}
            )
            for index in range(3):
                db.record_generation(run_id, record(index, rng), b"\0" * 1024)

        listed = db.list_runs()
        assert len(listed) == args.runs and listed[0].last_generation == args.generations - 1
        curves = db.generations(full_run)
        assert curves.fitness.shape == (args.generations, POPULATION)
        list_s = best_time(db.list_runs)
        read_s = best_time(lambda: db.generations(full_run))
        size_mb = (Path(directory) / "b.db").stat().st_size / 1e6

    write_ms = write_s * 1e3
    megabytes = len(checkpoint) / 1e6
    print(
        f"write one generation (pop {POPULATION}, {megabytes:.2f} MB checkpoint): {write_ms:.2f} ms"
    )
    print(f"list {args.runs} runs: {list_s * 1e3:.1f} ms")
    print(f"read {args.generations} generations x {POPULATION} fitnesses: {read_s * 1e3:.1f} ms")
    print(f"database file: {size_mb:.1f} MB")
    print(f"PostgreSQL: write one generation: {pg_ms:.2f} ms (mean of {args.pg_generations})")
    print(
        f"RESULT list_{args.runs}_runs_s={list_s:.4f} "
        f"read_{args.generations}_generations_s={read_s:.4f} write_generation_ms={write_ms:.2f}"
    )
    print(f"RESULT pg_write_generation_ms={pg_ms:.2f} sqlite_write_generation_ms={write_ms:.2f}")


if __name__ == "__main__":
    main()
