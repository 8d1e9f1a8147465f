"""One ES generation at pop 500 on 1 and 2 worker processes: speed-up and the master's share.

The master's part of a generation is the ES update (``tell``, which regenerates the noise rows)
plus the executor's own cost (shipping the payload, dispatching chunks, collecting results),
measured by mapping a no-op problem with the same payload. Workers rebuild their candidates from
seeds, so the master never forms the (pop × n) candidate matrix: ``ask`` costs it nothing.

``tell`` is timed inside a real `antmorph run` process (αABCD, 61,440 parameters, the same
population, 2 pool workers, short episodes), and in this one for comparison: before the noise
rows were drawn into one buffer its speed depended on the heap that a process's imports had left
(here 0.22 s of CPU and 119 page faults in an `antmorph run` process, 0.39 s and 52,688 in this
script's), so only the real master measures the master. Wall time, the master thread's CPU time
(which others' work on a shared machine inflates less) and its minor page faults are reported.

    python benchmarks/bench_es.py [--problem episode|toy] [--steps 200] [--popsize 500]

``episode`` (default): ``antmorph.evolution.episode.EpisodeProblem``, the Hebbian network with one
rule per connection (12,288 rules, 61,440 parameters) on the standard body, episodes cut at
``--steps`` (they may end earlier, when the ant falls). ``toy``: a problem of the same size doing
``--steps`` rounds of network-sized numpy work per candidate.

The share is then extrapolated to 1000-step episodes: the workers' time scaled by
1000 / (mean steps measured), the master's part unchanged, on 2 workers and on 16 (the workers'
time divided by 8, as if it scaled perfectly; the master's part does not shrink).

    python benchmarks/bench_es.py --optimizers [--popsize 500]

instead measures the master's update of each optimizer in this process: OpenES's ``tell`` (its
``ask`` is the workers', spread over them; the whole matrix is timed too, for scale) against
one CMA-ES ``ask`` + ``tell`` (cma_es.py: pycma on one BLAS thread, the state copied out and
back), at 1,920 parameters (384 ABCD rules, the demo's and Evolve & Merge's last rule set) and
61,440 (12,288 rules, αABCD's), with full covariance where it fits (1,920, and 3,840, the next
rule count up, for the threshold) and diagonal; random fitness, so no episode runs. Each CMA-ES
figure is the median of generations 1-2 (generation 0 has no eigendecomposition yet), with the
size of the state a checkpoint stores. ``RESULT`` lines, one per size.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from antmorph.evolution.cma_es import CMAES, CMASettings
from antmorph.evolution.es import ESSettings, OpenES
from antmorph.evolution.generation import GenerationPayload, GenerationProblem, evaluate_generation
from antmorph.exec import PoolExecutor

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test toys
from toy import Echo, NoisyQuadratic  # noqa: E402

N_PARAMS = 12_288 * 5
MASTER_GENERATIONS = 5  # of the run whose master's tell is timed; the median is reported
MASTER_EPISODE_STEPS = 20  # its episodes: short, only the master's update is of interest

MASTER_TELL = """
import json, resource, sys, time
from antmorph.cli import main  # first, as the `antmorph` command; tell is wrapped before it runs
from antmorph.evolution.es import OpenES

times, tell = [], OpenES.tell

def faults():
    return resource.getrusage(resource.RUSAGE_THREAD).ru_minflt

def timed_tell(self, state, fitness):
    start, cpu, faulted = time.perf_counter(), time.thread_time(), faults()
    told = tell(self, state, fitness)
    times.append((time.perf_counter() - start, time.thread_time() - cpu, faults() - faulted))
    return told

OpenES.tell = timed_tell

try:
    main(sys.argv[1:], prog_name="antmorph")
except SystemExit as end:
    if end.code:
        raise
print(json.dumps(times), file=sys.stderr)
"""


def master_tell(popsize: int, db: Path) -> tuple[float, float, float]:
    """Medians of ``tell`` in a real `antmorph run` process (αABCD: 61,440 parameters), on 2
    pool workers: the master as it runs, imports, store and executor included. Wall seconds,
    CPU seconds of the master's thread (page faults included; others' work on a shared machine
    inflates it less) and its minor page faults."""
    command = [
        sys.executable,
        "-c",
        MASTER_TELL,
        "run",
        "--preset",
        "abcd",
        "--db",
        str(db),
        "--popsize",
        str(popsize),
        "--generations",
        str(MASTER_GENERATIONS),
        "--episode-steps",
        str(MASTER_EPISODE_STEPS),
        "--workers",
        "2",
        "--quiet",
    ]
    # run in the scratch directory: a `-c` process puts its working directory first on sys.path
    result = subprocess.run(command, capture_output=True, text=True, check=True, cwd=db.parent)
    return medians(json.loads(result.stderr.strip().splitlines()[-1]))


def medians(times: list) -> tuple[float, float, float]:
    return tuple(statistics.median(column) for column in zip(*times))


def make_problem(name: str, steps: int):
    if name == "toy":
        return NoisyQuadratic(dim=N_PARAMS, steps=steps)
    from antmorph.evolution.episode import EpisodeProblem
    from antmorph.policies import PolicySpec

    spec = PolicySpec.hebbian_per_connection()
    assert spec.num_params == N_PARAMS
    return EpisodeProblem(spec, max_steps=steps)


def timed_tell(es: OpenES, state, fitness) -> tuple[float, float, int]:
    """Wall and thread CPU seconds and minor page faults of one ``tell`` in this process."""
    start, cpu = time.perf_counter(), time.thread_time()
    faulted = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
    es.tell(state, fitness)
    faults = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - faulted
    return time.perf_counter() - start, time.thread_time() - cpu, faults


def timed(fn, *args):
    start = time.perf_counter()
    result = fn(*args)
    return time.perf_counter() - start, result


OPTIMIZER_SIZES = {1_920: ("full", "diagonal"), 3_840: ("full",), 61_440: ("diagonal",)}
"""Parameters → the CMA-ES variants measured (full C at 61,440 would be 2 × 30 GB)."""


def cma_costs(n: int, popsize: int, variant: str) -> tuple[float, float]:
    """Median seconds of one CMA-ES ask + tell over generations 1-2, and the state's MB."""
    limit = n if variant == "full" else n - 1
    es = CMAES(seed=0, settings=CMASettings(popsize, 0.1, full_covariance_limit=limit))
    state, fitness, times = es.init(n, init_std=0.1), np.random.default_rng(0), []
    for _ in range(3):
        start = time.perf_counter()
        es.ask(state)
        state = es.tell(state, fitness.normal(size=popsize)).state
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:]), len(state.to_bytes()) / 1e6


def optimizer_costs(popsize: int) -> None:
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (others' work skews it)")
    for n, variants in OPTIMIZER_SIZES.items():
        es = OpenES(seed=0, settings=ESSettings(popsize=popsize))
        state = es.init(n, init_std=0.1)
        fitness = np.random.default_rng(0).normal(size=popsize)
        tell = statistics.median(timed(es.tell, state, fitness)[0] for _ in range(3))
        ask = timed(es.ask, state)[0]
        line = f"RESULT optimizers params={n} popsize={popsize} openes_tell_s={tell:.3f} "
        line += f"openes_ask_s={ask:.3f}"
        for variant in variants:
            seconds, megabytes = cma_costs(n, popsize, variant)
            print(
                f"{n:,} parameters: CMA-ES {variant} ask + tell {seconds:.3f} s, state "
                f"{megabytes:.1f} MB; OpenES tell {tell:.3f} s (ask {ask:.3f} s)",
                flush=True,
            )
            key = "cma_full" if variant == "full" else "cma_diag"
            line += f" {key}_ask_tell_s={seconds:.3f} {key}_state_mb={megabytes:.1f}"
        print(line, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", choices=("episode", "toy"), default="episode")
    parser.add_argument("--steps", type=int, default=200, help="episode length cap")
    parser.add_argument("--popsize", type=int, default=500)
    parser.add_argument(
        "--optimizers", action="store_true", help="instead: OpenES against CMA-ES, per update"
    )
    args = parser.parse_args()
    if args.optimizers:
        optimizer_costs(args.popsize)
        return

    problem = make_problem(args.problem, args.steps)
    es = OpenES(seed=0, settings=ESSettings(popsize=args.popsize))
    state = es.init(N_PARAMS, init_std=0.1)
    fitness = np.random.default_rng(0).normal(size=es.popsize)
    here, here_cpu, here_faults = medians([timed_tell(es, state, fitness) for _ in range(3)])
    with tempfile.TemporaryDirectory() as scratch:
        tell, tell_cpu, tell_faults = master_tell(es.popsize, Path(scratch) / "master.db")
    payload = GenerationPayload(state.mean, state.sigma, es.seed, state.generation, es.popsize)
    print(
        f"{args.problem} problem, {N_PARAMS} parameters, pop {es.popsize}, cap {args.steps} steps"
    )
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (others' work skews it)")
    print(
        f"master: tell {tell:.3f} s ({tell_cpu:.3f} s CPU, {tell_faults:.0f} page faults) in "
        f"an `antmorph run` process; {here:.3f} s ({here_cpu:.3f} s CPU, {here_faults:.0f} "
        "page faults) in this one"
    )

    generation, shipping, outcomes = {}, {}, {}
    for workers in (1, 2):
        with PoolExecutor(workers) as executor:
            executor.map(GenerationProblem(problem), payload, range(workers))  # build everywhere
            shipping[workers] = min(
                timed(executor.map, Echo(), payload, range(es.popsize))[0] for _ in range(3)
            )
            elapsed, outcomes[workers] = timed(evaluate_generation, executor, es, state, problem)
        generation[workers] = elapsed + tell
        print(
            f"{workers} worker(s): generation {generation[workers]:.2f} s "
            f"(evaluation {elapsed:.2f} s, of which executor overhead {shipping[workers]:.3f} s)"
        )
    assert np.array_equal(outcomes[1].fitness, outcomes[2].fitness), "results depend on workers"

    speedup = generation[1] / generation[2]
    master = tell + shipping[2]
    share = master / generation[2]
    mean_steps = float(outcomes[2].steps.mean())
    work = (generation[2] - master) * 1000 / mean_steps  # 2 workers, 1000-step episodes
    share_1000 = master / (work + master)
    share_1000_16 = master / (work * 2 / 16 + master)
    print(f"mean episode length {mean_steps:.0f} steps; speed-up 2 vs 1 worker {speedup:.2f}")
    print(
        f"master share {share:.3f} measured; with 1000-step episodes {share_1000:.3f} on 2 workers"
    )
    print(f"and {share_1000_16:.3f} on 16 workers (extrapolated)")
    print(
        f"RESULT speedup_2_workers={speedup:.3f} master_share={share:.4f} "
        f"master_share_1000_steps={share_1000:.4f} master_share_1000_steps_16_workers="
        f"{share_1000_16:.4f} tell_s={tell:.3f} tell_cpu_s={tell_cpu:.3f} "
        f"tell_faults={tell_faults:.0f} here_tell_cpu_s={here_cpu:.3f} "
        f"here_tell_faults={here_faults:.0f} mean_steps={mean_steps:.0f}"
    )


if __name__ == "__main__":
    main()
