"""Control steps/s of the fast loop and of dm_control's Environment, against raw mj_step.

All three run in this one process on the standard body with the same random actions, in
interleaved rounds, so machine noise hits them alike. A control step is 4 mj_steps, so the
raw rate in control steps is mj_steps/s ÷ 4.

    python benchmarks/bench_env.py [--steps 5000] [--rounds 5]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from antmorph import env
from antmorph.env import N_SUBSTEPS, AntPhysics, FastLoop, Walk, morphology


def raw_physics(actions: np.ndarray) -> float:
    """mj_steps/s: the model alone, ctrl written, 4 substeps per action."""
    model = morphology.build()
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    start = time.perf_counter()
    for action in actions:
        data.ctrl[:] = action
        mujoco.mj_step(model, data, N_SUBSTEPS)
    return len(actions) * N_SUBSTEPS / (time.perf_counter() - start)


def fast_loop(actions: np.ndarray) -> float:
    """Control steps/s through FastLoop (episodes restart when they end)."""
    loop = FastLoop(AntPhysics.from_morphology(), Walk(random=0))
    loop.reset()
    start = time.perf_counter()
    for action in actions:
        if loop.step(action)[2]:
            loop.reset()
    return len(actions) / (time.perf_counter() - start)


def dm_control_environment(actions: np.ndarray) -> float:
    """Control steps/s through dm_control's Environment (it resets itself after the last step)."""
    environment = env.load(seed=0)
    environment.reset()
    start = time.perf_counter()
    for action in actions:
        environment.step(action)
    return len(actions) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="control steps per measurement")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds; median taken")
    args = parser.parse_args()
    actions = np.random.default_rng(0).uniform(-1, 1, (args.steps, 8))
    fast_loop(actions[:200])  # compile the kernels before timing
    raw, fast, dm = [], [], []
    for _ in range(args.rounds):
        raw.append(raw_physics(actions))
        fast.append(fast_loop(actions))
        dm.append(dm_control_environment(actions))
    raw_steps = float(np.median(raw))
    raw_control = raw_steps / N_SUBSTEPS
    fast_rate, dm_rate = float(np.median(fast)), float(np.median(dm))
    print(f"raw mj_step            {raw_steps:10.0f} steps/s  ({raw_control:.0f} control steps/s)")
    for label, rate in (("fast loop", fast_rate), ("dm_control Environment", dm_rate)):
        print(f"{label:<22} {rate:10.0f} control steps/s  ({rate / raw_control:.3f}x raw)")
    print(
        f"RESULT raw_mj_steps_per_s={raw_steps:.0f} fast_loop_vs_raw={fast_rate / raw_control:.3f} "
        f"dm_control_vs_raw={dm_rate / raw_control:.3f}"
    )


if __name__ == "__main__":
    main()
