"""Evaluation throughput on 1 and 2 worker processes: does `evaluate` use every worker?

The unit of work is the one `antmorph evaluate` maps: an evaluation episode of a Hebbian network
(one ABCD rule per connection, 61,440 parameters) on one body, in chunks of
``antmorph.evolution.evaluation.CHUNK_EPISODES`` as the command commits them. The genome is N(0,
0.1) rule parameters, as at generation 0; some of its episodes end early when the ant falls, so the
rate is given in environment steps as well as in episodes.

    python benchmarks/bench_evaluate.py [--bodies 4] [--episodes 25] [--steps 1000] [--rounds 2]

Both worker counts run in this process, alternating, best of ``--rounds``; the ratio is what to
compare between machines (target ≥ 1.8 on an idle 2-core machine).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from antmorph.env.morphology import novel, standard
from antmorph.evolution.evaluation import (
    CHUNK_EPISODES,
    EvaluationItem,
    EvaluationProblem,
    episode_seed,
)
from antmorph.exec import PoolExecutor
from antmorph.policies import PolicySpec


def one_pass(executor, problem, params, items) -> tuple[float, int]:
    """Seconds and environment steps of one evaluation, chunk by chunk as `evaluate` runs it."""
    start, steps = time.perf_counter(), 0
    for first in range(0, len(items), CHUNK_EPISODES):
        results = executor.map(problem, params, items[first : first + CHUNK_EPISODES])
        steps += sum(r.steps for r in results)
    return time.perf_counter() - start, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bodies", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=25)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()

    spec = PolicySpec.hebbian_per_connection()
    params = np.random.default_rng(0).normal(0.0, 0.1, spec.num_params)
    bodies = [standard(), *novel()][: args.bodies]
    items = [
        EvaluationItem(body, e, episode_seed(0, body, e))
        for body in bodies
        for e in range(args.episodes)
    ]
    problem = EvaluationProblem(spec, args.steps, key="bench-evaluate")
    best: dict[int, tuple[float, int]] = {}
    with PoolExecutor(1) as one, PoolExecutor(2) as two:
        for executor in (one, two):  # warm-up: workers start, numba compiles, bodies build
            executor.map(problem, params, items[: 2 * executor.workers])
        for _ in range(args.rounds):
            for workers, executor in ((1, one), (2, two)):
                seconds, steps = one_pass(executor, problem, params, items)
                if workers not in best or seconds < best[workers][0]:
                    best[workers] = (seconds, steps)
    (s1, steps1), (s2, steps2) = best[1], best[2]
    assert steps1 == steps2, "the same episodes must take the same steps on any worker count"
    episodes = len(items)
    print(f"{episodes} episodes ({steps1:,} env steps): 1 worker {s1:.2f} s, 2 workers {s2:.2f} s")
    print(
        f"RESULT evaluate_speedup_2_workers={s1 / s2:.3f} "
        f"episodes_per_s_1={episodes / s1:.2f} episodes_per_s_2={episodes / s2:.2f} "
        f"env_steps_per_s_2={steps2 / s2:.0f} mean_episode_steps={steps1 / episodes:.0f}"
    )


if __name__ == "__main__":
    main()
