"""Run-store speed: listing 1,000 runs, reading a full run's curves, writing one generation.

The full run is the paper's: 1,600 generations at population 500, each written with a
realistic checkpoint (the ES mean and Adam's two moments for 61,440 parameters, float64) and a
kept snapshot every 100 generations. Times are best-of-5 reads and the mean write.

    python benchmarks/bench_store.py [--runs 1000] [--generations 1600]
"""

from __future__ import annotations

import argparse
import tempfile
import time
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--generations", type=int, default=1600)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    checkpoint = rng.normal(size=3 * PARAMETERS).tobytes()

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
    print(
        f"RESULT list_{args.runs}_runs_s={list_s:.4f} "
        f"read_{args.generations}_generations_s={read_s:.4f} write_generation_ms={write_ms:.2f}"
    )


if __name__ == "__main__":
    main()
