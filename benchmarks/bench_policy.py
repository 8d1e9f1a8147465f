"""Cost of one policy step (act + learn) as a ratio to one control step of the physics.

Measured in one process, in alternating rounds, so that machine noise hits both sides alike;
each figure is the best round, since noise only ever adds time. The control step is
4 × ``mujoco.mj_step`` on the standard body under a mild trot-like control (±0.3, about 3.8
contacts per step): the cheapest of the nonzero controls tried (±0.8 and uniform random cost
1.4-1.9x more), so the ratios err on the high side. Policies: the 12,288-rule Hebbian network
(where Evolve & Merge starts), the 384-rule one (where it ends) and the static network; plus the
best plain numpy version of the Hebbian step, which shows why the kernels use numba. The kinds of
docs/models.md at the paper's size, one rule per connection, against the 12,288-rule ABCD
network: the reward-modulated one (12,288 rules, ``learn(reward)`` with a reward that never
equals its baseline, so every step updates) and the recurrent one (28,672 rules: 16,384 more
connections, W_rec of the 128-unit layer). Also reported: numba's one-off compile cost in a fresh
process with an empty cache, and its cache load after that.

    python benchmarks/bench_policy.py [--steps 2000] [--rounds 7]

Last line: ``RESULT hebbian_vs_physics=… static_vs_physics=… … modulated_vs_hebbian=…
recurrent_vs_hebbian=… …``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import mujoco
import numpy as np

from antmorph.env import morphology
from antmorph.policies import PolicySpec, build_policy

EPISODE = 1000
"""Policies restart from fresh weights every this many steps, as in an episode."""


def physics_runner(steps: int):
    model = morphology.build(morphology.standard())
    data = mujoco.MjData(model)
    t = np.arange(steps)[:, None] * 0.0165
    phase = np.array([0, 0, np.pi, np.pi, np.pi, np.pi, 0, 0])
    controls = 0.3 * np.sin(2 * np.pi * 1.5 * t + phase)

    def run() -> float:
        mujoco.mj_resetData(model, data)
        contacts = 0
        start = time.perf_counter()
        for control in controls:
            data.ctrl[:] = control
            for _ in range(4):
                mujoco.mj_step(model, data)
            contacts += data.ncon
        elapsed = time.perf_counter() - start
        if contacts == 0:
            raise RuntimeError("no contacts: the physics benchmark would be too cheap")
        return elapsed / steps

    return run


def observations(steps: int) -> np.ndarray:
    return np.clip(np.random.default_rng(0).normal(0, 1, (steps, 28)), -5, 5)


def policy_runner(spec: PolicySpec, steps: int):
    policy = build_policy(spec)
    policy.set_params(np.random.default_rng(1).normal(0, 0.1, spec.num_params))
    obs = observations(steps)
    rng = np.random.default_rng(2)
    rewards = np.random.default_rng(4).normal(1.0, 0.5, steps)  # a walk reward's scale

    def run() -> float:
        elapsed = 0.0
        for start in range(0, steps, EPISODE):
            policy.reset(rng, training=True)
            if policy.takes_reward:  # as the episode calls it
                tic = time.perf_counter()
                for o, r in zip(obs[start : start + EPISODE], rewards[start : start + EPISODE]):
                    policy.act(o)
                    policy.learn(r)
            else:
                tic = time.perf_counter()
                for o in obs[start : start + EPISODE]:
                    policy.act(o)
                    policy.learn()
            elapsed += time.perf_counter() - tic
        return elapsed / steps

    return run


def numpy_runner(spec: PolicySpec, steps: int):
    """The Hebbian step in plain numpy: in place, preallocated buffers, coefficients gathered
    once. Checked against the numba policy before it is timed."""
    layout = spec.layout
    table = np.random.default_rng(1).normal(0, 0.1, (spec.n_rules, 5))
    coeffs = [
        layout.layer_views(np.ascontiguousarray(column)) for column in table[spec.assignment].T
    ]
    flat = np.empty(layout.n_connections)
    weights = layout.layer_views(flat)
    acts = [np.empty(n) for n in layout.sizes]
    scratch = [(np.empty(s), np.empty(s)) for s in layout.shapes]
    obs = observations(steps)

    def step(o: np.ndarray) -> None:
        acts[0][:] = o
        for layer, W in enumerate(weights):
            np.tanh(acts[layer] @ W, out=acts[layer + 1])
        for layer, (W, (dw, term)) in enumerate(zip(weights, scratch)):
            A, B, C, D, eta = (c[layer] for c in coeffs)
            pre, post = acts[layer][:, None], acts[layer + 1][None, :]
            np.multiply(A, pre, out=dw)
            dw *= post
            np.multiply(B, pre, out=term)
            dw += term
            np.multiply(C, post, out=term)
            dw += term
            dw += D
            dw *= eta
            W += dw

    reference = build_policy(spec)
    reference.set_params(table)
    reference.reset(np.random.default_rng(3), training=False)
    flat[:] = reference.weights
    for o in obs[:20]:
        step(o)
        reference.act(o)
        reference.learn()
    np.testing.assert_allclose(flat, reference.weights, rtol=1e-9, atol=1e-12)

    def run() -> float:
        elapsed = 0.0
        for start in range(0, steps, EPISODE):
            flat[:] = np.random.default_rng(start).uniform(-0.1, 0.1, flat.size)
            tic = time.perf_counter()
            for o in obs[start : start + EPISODE]:
                step(o)
            elapsed += time.perf_counter() - tic
        return elapsed / steps

    return run


FIRST_BUILD = """
import time
tic = time.perf_counter()
from antmorph.policies import PolicySpec, build_policy
imported = time.perf_counter()
build_policy(PolicySpec.hebbian_random_rules(384, seed=0))
build_policy(PolicySpec.static())
print(imported - tic, time.perf_counter() - imported)
"""


def first_build_seconds() -> tuple[float, float, float]:
    """(import, cold compile, cache load) in fresh processes with a private numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        timings = []
        for _ in range(2):
            out = subprocess.run(
                [sys.executable, "-c", FIRST_BUILD], env=env, capture_output=True, text=True
            )
            out.check_returncode()
            timings.append([float(x) for x in out.stdout.split()])
    (import_s, cold_s), (_, warm_s) = timings
    return import_s, cold_s, warm_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="control steps per round")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()

    import_s, cold_s, warm_s = first_build_seconds()
    print(
        f"fresh process: import {import_s:.2f} s; first build compiles the kernels in "
        f"{cold_s:.2f} s with an empty numba cache, loads them in {warm_s:.3f} s from the cache"
    )

    per_connection = PolicySpec.hebbian_per_connection()
    runners = {
        "physics": physics_runner(args.steps),
        "hebbian_12288": policy_runner(per_connection, args.steps),
        "hebbian_384": policy_runner(
            per_connection.with_rules(384, np.arange(per_connection.n_connections) % 384),
            args.steps,
        ),
        "static": policy_runner(PolicySpec.static(), args.steps),
        "numpy_hebbian_12288": numpy_runner(per_connection, args.steps),
        "modulated_12288": policy_runner(PolicySpec.modulated(), args.steps),
        "recurrent_28672": policy_runner(PolicySpec.recurrent(), args.steps),
    }
    samples: dict[str, list[float]] = {name: [] for name in runners}
    for _ in range(args.rounds):
        for name, run in runners.items():
            samples[name].append(run())
    us = {name: min(values) * 1e6 for name, values in samples.items()}
    physics = us["physics"]
    for name, value in us.items():
        print(f"{name:>20}: {value:7.2f} µs/step  {value / physics:5.2f}x physics")
    ratios = {name: us[name] / physics for name in us}
    print(
        "RESULT "
        f"hebbian_vs_physics={ratios['hebbian_12288']:.3f} "
        f"static_vs_physics={ratios['static']:.3f} "
        f"hebbian384_vs_physics={ratios['hebbian_384']:.3f} "
        f"numpy_hebbian_vs_physics={ratios['numpy_hebbian_12288']:.3f} "
        f"physics_us={physics:.2f} compile_s={cold_s:.2f} cache_load_s={warm_s:.3f} "
        f"modulated_vs_physics={ratios['modulated_12288']:.3f} "
        f"recurrent_vs_physics={ratios['recurrent_28672']:.3f} "
        f"modulated_vs_hebbian={us['modulated_12288'] / us['hebbian_12288']:.3f} "
        f"recurrent_vs_hebbian={us['recurrent_28672'] / us['hebbian_12288']:.3f} "
        f"hebbian_us={us['hebbian_12288']:.2f} modulated_us={us['modulated_12288']:.2f} "
        f"recurrent_us={us['recurrent_28672']:.2f}"
    )


if __name__ == "__main__":
    main()
