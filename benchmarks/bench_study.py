"""Cluster utilisation of a study, and the ES master's share of one run's generation.

Utilisation: K runs share W simulated workers, as `study run --executor ray --concurrent-runs K`
shares a cluster's actors. Each run loops generations: its population goes to the shared workers
in the executors' guided chunks (:func:`antmorph.exec.base.guided_chunks`), every episode a sleep
of the paper's episode cost, then its master sleeps the measured ES update + commit while the
other runs' episodes keep the workers busy. Time is scaled down (``--time-scale``) so the
benchmark takes seconds; the ratios do not depend on it. Utilisation = busy worker-seconds ÷
available worker-seconds (W × wall time).

Master share: the real OpenES update at the paper's size (pop 500, 61,440 parameters) and the
real commit of that generation (fitness, ES state) into a SQLite file, against the rollouts of
one generation on 64 workers (⌈500 / 64⌉ episodes of 1,000 steps of the 12,288-rule Hebbian
network, whose cost is measured here).

    python benchmarks/bench_study.py [--time-scale 0.02] [--generations 8]

Last line: ``RESULT utilisation_16=… utilisation_64=… master_share_64=… …``.
"""

from __future__ import annotations

import argparse
import math
import queue
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from antmorph.exec.base import guided_chunks

PAPER_POP = 500
PAPER_STEPS = 1000


class SimulatedCluster:
    """W worker threads taking chunks from one queue, each episode a sleep; counts busy time."""

    def __init__(self, workers: int, episode_s: float) -> None:
        self.workers, self.episode_s = workers, episode_s
        self.tasks: queue.Queue = queue.Queue()
        self.busy_s = 0.0
        self._lock = threading.Lock()
        self._threads = [threading.Thread(target=self._serve, daemon=True) for _ in range(workers)]
        for thread in self._threads:
            thread.start()

    def map(self, n_items: int) -> None:
        """One generation's episodes, in the chunks an executor makes; returns when all ran."""
        chunks = list(guided_chunks(n_items, self.workers))
        done = threading.Semaphore(0)
        for chunk in chunks:
            self.tasks.put((len(chunk), done))
        for _ in chunks:
            done.acquire()

    def _serve(self) -> None:
        while True:
            size, done = self.tasks.get()
            start = time.perf_counter()
            time.sleep(size * self.episode_s)
            with self._lock:
                self.busy_s += time.perf_counter() - start
            done.release()


def utilisation(workers: int, runs: int, generations: int, episode_s: float, master_s: float):
    cluster = SimulatedCluster(workers, episode_s)

    def run() -> None:
        for _ in range(generations):
            cluster.map(PAPER_POP)
            time.sleep(master_s)  # ES update + commit: the workers serve the other runs

    threads = [threading.Thread(target=run) for _ in range(runs)]
    start = time.perf_counter()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    wall = time.perf_counter() - start
    return cluster.busy_s / (workers * wall)


def measured_episode_s() -> float:
    """One 1,000-step training episode of the 12,288-rule Hebbian network here (best of 3)."""
    from antmorph.env.morphology import standard
    from antmorph.evolution.episode import EpisodeProblem
    from antmorph.evolution.presets import get_preset
    from antmorph.evolution.protocols import get_protocol

    config = get_preset("evolve-merge")
    spec = config.policy_spec(0)
    evaluate = EpisodeProblem.of_protocol(
        get_protocol(config.training_protocol), spec, standard(), PAPER_STEPS
    ).build()
    rng = np.random.default_rng(0)
    mean = rng.normal(0, 0.1, spec.num_params)
    evaluate(mean, 0)
    best = math.inf
    for seed in range(1, 4):
        start = time.perf_counter()
        outcome = evaluate(mean, seed)
        best = min(best, (time.perf_counter() - start) * PAPER_STEPS / max(1, outcome.steps))
    return best


def measured_master_s() -> float:
    """The ES update at the paper's size and the commit of its generation (median of 3)."""
    from antmorph.evolution.es import ESSettings, OpenES
    from antmorph.store import GenerationRecord, RunStore

    es = OpenES(seed=0, settings=ESSettings(popsize=PAPER_POP))
    state = es.init(61_440, init_std=0.1)
    times = []
    with tempfile.TemporaryDirectory() as directory, RunStore(Path(directory) / "b.db") as db:
        run_id = db.create_run(name="bench", config={}, seed=0, initial_assignment=None)
        for generation in range(3):
            fitness = np.random.default_rng(generation).normal(size=PAPER_POP)
            start = time.perf_counter()
            state = es.tell(state, fitness).state
            record = GenerationRecord(generation, fitness, 0.1, 0.1, 12288, 500_000, 1.0)
            db.record_generation(run_id, record, state.to_bytes())
            times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--time-scale", type=float, default=0.02)
    parser.add_argument("--generations", type=int, default=8)
    parser.add_argument("--runs", type=int, default=4, help="concurrent runs of the study")
    args = parser.parse_args()
    episode_s, master_s = measured_episode_s(), measured_master_s()
    print(
        f"measured: episode {episode_s:.3f} s (1,000 steps), master {master_s:.3f} s "
        f"(update + commit at pop 500 × 61,440)"
    )
    share = master_s / (master_s + math.ceil(PAPER_POP / 64) * episode_s)
    results = {
        "episode_s": round(episode_s, 3),
        "master_s": round(master_s, 3),
        "master_share_64": round(share, 3),
    }
    scaled_episode, scaled_master = episode_s * args.time_scale, master_s * args.time_scale
    for workers in (16, 64):
        for runs in (1, args.runs):
            u = utilisation(workers, runs, args.generations, scaled_episode, scaled_master)
            print(f"{workers} workers, {runs} concurrent runs: utilisation {u:.3f}")
            results[f"utilisation_{workers}" + ("_one_run" if runs == 1 else "")] = round(u, 3)
    print("RESULT " + " ".join(f"{k}={v}" for k, v in results.items()))


if __name__ == "__main__":
    main()
