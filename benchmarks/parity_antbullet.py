"""Parity of the MuJoCo port against pybullet's AntBulletEnv-v0 (the tables in docs/port.md).

Replays the reference action sequences of benchmarks/data/antbullet_reference_traj.json
(recorded from pybullet 3.2.7) from the same initial joint angles, and runs random-action
episodes to compare with pybullet's measured returns (``PYBULLET_RANDOM``).

    python benchmarks/parity_antbullet.py [--reference PATH] [--port-version N]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from antmorph.env import REWARD_TERMS, AntPhysics, FastLoop, Walk
from antmorph.env.morphology import PORT_VERSION

DEFAULT_REFERENCE = Path(__file__).resolve().parent / "data" / "antbullet_reference_traj.json"
PYBULLET_RANDOM = {"mean_return": 334.5, "std_return": 201.1, "mean_length": 679.0}


PORT = {"version": PORT_VERSION}  # --port-version


def replay(trajectory: dict) -> dict:
    """Run the reference actions from the reference initial angles, 200 steps, past done."""
    physics = AntPhysics.from_morphology(port_version=PORT["version"])
    task = Walk(random=0)
    task.start_from(trajectory["initial"]["joint_q"])
    loop = FastLoop(physics, task, max_steps=10**9)
    reset_obs = loop.reset().copy()
    ours, first_done = [], None
    for t, step in enumerate(trajectory["steps"]):
        obs, terms, done = loop.step(np.array(step["action"]))
        if done and first_done is None:
            first_done = t
        ours.append((obs.copy(), np.array(terms), physics.torso_position().copy()))
    ref_terms = np.array([s["reward_terms"] for s in trajectory["steps"]])
    our_terms = np.array([o[1] for o in ours])
    ref_done = next((s["t"] for s in trajectory["steps"] if s["done"]), None)
    return {
        "reset_obs_max_abs_err": float(
            np.abs(reset_obs - np.array(trajectory["initial"]["obs"])).max()
        ),
        "step1_obs_max_abs_err": float(
            np.abs(ours[0][0] - np.array(trajectory["steps"][0]["obs"])).max()
        ),
        "first_done": (first_done, ref_done),
        "sum_terms": (our_terms.sum(axis=0), ref_terms.sum(axis=0)),
        "final_torso": (ours[-1][2], np.array(trajectory["steps"][-1]["torso_xyz"])),
    }


def random_episodes(n: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Episodes of uniform random actions, seeds 0..n-1, actions from default_rng(1000 + s)."""
    physics = AntPhysics.from_morphology(port_version=PORT["version"])
    loop = FastLoop(physics, Walk())
    returns, lengths = [], []
    for seed in range(n):
        actions = np.random.default_rng(1000 + seed)
        loop.reset(seed)
        total, done = 0.0, False
        while not done:
            _, terms, done = loop.step(actions.uniform(-1.0, 1.0, 8))
            total += sum(terms)
        returns.append(total)
        lengths.append(loop.steps)
    return np.array(returns), np.array(lengths)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--port-version", type=int, default=PORT_VERSION)
    args = parser.parse_args()
    PORT["version"] = args.port_version
    print(f"port version {args.port_version}")
    reference = json.loads(args.reference.read_text())
    rows = {}
    for trajectory in reference["trajectories"]:
        result = replay(trajectory)
        rows[trajectory["name"]] = result
        ours, ref = result["sum_terms"]
        print(f"\n== {trajectory['name']} (200 steps, continuing past done) ==")
        print(f"reset obs max |err|   {result['reset_obs_max_abs_err']:.2e}")
        print(f"step-1 obs max |err|  {result['step1_obs_max_abs_err']:.2e}")
        print(f"first done (port, pybullet): {result['first_done']}")
        print(f"{'term':<16}{'port':>12}{'pybullet':>12}")
        for name, a, b in zip(REWARD_TERMS, ours, ref):
            print(f"{name:<16}{a:>12.2f}{b:>12.2f}")
        print(f"{'total':<16}{ours.sum():>12.2f}{ref.sum():>12.2f}")
        print(
            f"final torso port {np.round(result['final_torso'][0], 3)}"
            f"  pybullet {np.round(result['final_torso'][1], 3)}"
        )
    returns, lengths = random_episodes(args.episodes)
    print(f"\n== random actions, {args.episodes} episodes ==")
    print(f"returns {np.round(returns, 1).tolist()}")
    print(f"lengths {lengths.tolist()}")
    print(
        f"port     mean return {returns.mean():.1f} ± {returns.std():.1f}, "
        f"mean length {lengths.mean():.0f}, early ends {(lengths < 1000).sum()}/{len(lengths)}"
    )
    print(
        f"pybullet mean return {PYBULLET_RANDOM['mean_return']} ± "
        f"{PYBULLET_RANDOM['std_return']}, mean length {PYBULLET_RANDOM['mean_length']:.0f}, "
        "early ends 4/10"
    )
    zero, trot = rows.get("zero"), rows.get("trot")
    print(
        "RESULT "
        f"zero_first_done={zero['first_done'][0]} zero_return={zero['sum_terms'][0].sum():.2f} "
        f"trot_return={trot['sum_terms'][0].sum():.2f} "
        f"random_mean_return={returns.mean():.1f} random_mean_length={lengths.mean():.0f}"
    )


if __name__ == "__main__":
    main()
