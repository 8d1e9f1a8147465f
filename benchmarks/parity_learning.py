"""Where evolution goes: the port and pybullet's AntBulletEnv-v0 side by side (docs/port.md).

The same network code, genomes, OpenES and episode seeds on both engines; only the physics
differs. Three parts, each printed as a table:

(c) **evolution side by side**: the same OpenES (seed, population, σ, learning rate) on both
    engines for a static network and an αABCD Hebbian one, the population-mean fitness every
    tenth generation and the falls (episodes ended before the time limit) per engine;
(a) **replays at saturated actions**: the evolved means (every tenth generation, both engines,
    both models) replayed on both engines from the same seeds: per-joint mean |q̇|, reward
    terms, falls and the mean |action| (how saturated the controller is);
(b) **cross-evaluation**: each engine's final means scored on both engines.

It ends in one ``RESULT`` line: ``joint_speed_ratio`` (of the port / pybullet ratios of mean
|q̇|, eight joints × two models, the one furthest from 1), ``electricity_ratio`` (the same over
the two models), ``fall_ratio_hebbian`` (falls in the
Hebbian evolution, port / pybullet) and ``curve_gap`` (the largest relative gap of the
population-mean curves at every tenth generation, over both models).

Needs pybullet and gym 0.23.1 (``pip install 'antmorph[parity]'``), never the tool itself.

    python benchmarks/parity_learning.py [--generations 100] [--popsize 32] [--steps 300]
        [--port-version 2] [--workers 2] [--replay-seeds 3] [--cache DIR]

pybullet runs at about a third of the port's speed, so its evolutions (which do not depend on
the port version) are kept in ``--cache`` and reused when the same settings come again.
"""

from __future__ import annotations

import argparse
import functools
import multiprocessing as mp
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from antmorph.env import JOINTS, REWARD_TERMS
from antmorph.env.morphology import PORT_VERSION, standard
from antmorph.evolution import seeding
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import Episode
from antmorph.evolution.es import candidate
from antmorph.evolution.loop import es_of
from antmorph.evolution.seeding import Purpose
from antmorph.policies import PolicySpec, build_policy

ENGINES = ("port", "pybullet")
MODELS = ("static", "hebbian")
EVERY = 10  # generations between points of the curves and replayed means
ELECTRICITY = REWARD_TERMS.index("electricity")


@dataclass(frozen=True)
class Stats:
    """One episode: what the tables need."""

    fitness: float
    steps: int
    fell: bool
    terms: np.ndarray  # summed reward terms
    speed: np.ndarray  # mean |q̇| per joint
    saturation: float  # mean |action|


# -- one episode on each engine ---------------------------------------------------------------


class BulletEpisode:
    """antmorph's network on AntBulletEnv-v0, run as ``rollout.Episode`` runs the port: the
    same seed split (body's initial angles, network), the same step order, fall = done.

    ``lean`` (the default) plays pybullet_envs' Ant with fewer calls into pybullet and the
    same numbers (``_lean``); ``lean=False`` plays it as shipped."""

    def __init__(self, spec: PolicySpec, max_steps: int, lean: bool = True) -> None:
        import gym
        import pybullet_envs  # noqa: F401  (registers AntBulletEnv-v0)

        self.env = gym.make("AntBulletEnv-v0").unwrapped
        self.policy = build_policy(spec)
        self.max_steps = max_steps
        self.lean = lean

    def _reset(self, params: np.ndarray, seed: int) -> np.ndarray:
        body_stream, network_stream = np.random.SeedSequence(seed).spawn(2)
        env, policy = self.env, self.policy
        env.np_random = np.random.default_rng(body_stream)  # gym 0.23.1's generator type
        policy.set_params(params)
        policy.reset(np.random.default_rng(network_stream), training=True)
        env.robot.np_random = env.np_random
        observation = env.reset()
        if self.lean:
            _lean(env)
        return observation

    def run(self, params: np.ndarray, seed: int) -> Stats:
        speeds, saturation = np.zeros(8), [0.0]
        robot = self.env.robot  # its joints are the reset's

        def observe(action: np.ndarray) -> None:
            speeds[:] += np.abs([j.current_position()[1] for j in robot.ordered_joints])
            saturation[0] += float(np.abs(np.clip(action, -1, 1)).mean())

        totals, steps, done = self._episode(params, seed, observe)
        return Stats(
            float(totals.sum()), steps, done, totals, speeds / steps, saturation[0] / steps
        )

    def play(self, params: np.ndarray, seed: int) -> tuple[float, int]:
        """(fitness, steps) of ``run``'s episode, without its observations (training's cost)."""
        totals, steps, _ = self._episode(params, seed)
        return float(totals.sum()), steps

    def _episode(self, params: np.ndarray, seed: int, observe=None) -> tuple[np.ndarray, int, bool]:
        """The summed reward terms, the steps and whether it fell; ``observe(action)`` after
        each step's physics."""
        env, policy = self.env, self.policy
        observation = self._reset(params, seed)
        totals, steps = np.zeros(len(REWARD_TERMS)), 0
        while True:
            action = policy.act(observation)
            observation, _, done, _ = env.step(action)
            totals += env.rewards
            if observe is not None:
                observe(action)
            steps += 1
            if done or steps >= self.max_steps:
                break
            policy.learn()
        return totals, steps, bool(done)


def _lean(env) -> None:
    """pybullet_envs' Ant with the same numbers and fewer calls: its bullet client keeps the
    functions it looks up (each call otherwise wraps one anew), and the robot reads its 22
    parts' poses and its 8 joints' states in one call per body and sets its 8 torques in one.

    pybullet_envs spends about three quarters of an Ant step in Python around the physics
    (``calc_state`` alone makes 33 calls into pybullet). This keeps every value and every
    arithmetic step of ``WalkerBase.calc_state`` and ``apply_action``, so observations,
    rewards and episodes are the shipped ones to the last bit (``pybullet_run.py
    --check-lean`` plays both side by side). Idempotent: called after every reset."""
    client = env._p
    if not isinstance(client, _keeping_client()):
        client.__class__ = _keeping_client()
    robot = env.robot
    if getattr(robot, "_lean_parts", None) is not robot.parts:
        parts = [(part.bodies[part.bodyIndex], part.bodyPartIndex) for part in robot.parts.values()]
        bodies = {body for body, _ in parts}
        joints = {j.bodies[j.bodyIndex] for j in robot.ordered_joints}
        base = robot.robot_body
        if len(joints) != 1 or base.bodyPartIndex != -1:
            raise RuntimeError("_lean expects the Ant: its joints on one body, the torso its base")
        robot._lean_parts = robot.parts
        robot._lean_layout = _Layout(
            parts=parts,
            links={b: [link for body, link in parts if body == b and link >= 0] for b in bodies},
            joint_body=joints.pop(),
            joint_indices=[j.jointIndex for j in robot.ordered_joints],
            limits=[(j.lowerLimit, j.upperLimit) for j in robot.ordered_joints],
            base=base.bodies[base.bodyIndex],
        )
        robot.calc_state = _lean_calc_state.__get__(robot)
        robot.apply_action = _lean_apply_action.__get__(robot)


def lean_differences(
    spec: PolicySpec, episodes: list[tuple[np.ndarray, int]], max_steps: int
) -> int:
    """Steps at which the lean Ant and the shipped one differ in any bit of the observation,
    the reward terms or ``done``, over ``episodes`` (params, seed) played side by side: each
    engine runs its own copy of the network, so a difference anywhere shows up downstream."""
    lean, shipped = BulletEpisode(spec, max_steps), BulletEpisode(spec, max_steps, lean=False)
    differing = 0
    for params, seed in episodes:
        seen = [lean._reset(params, seed), shipped._reset(params, seed)]
        for _ in range(max_steps):
            differing += int(not np.array_equal(seen[0], seen[1]))
            outcome = []
            for k, episode in enumerate((lean, shipped)):
                seen[k], _, done, _ = episode.env.step(episode.policy.act(seen[k]))
                outcome.append((list(episode.env.rewards), bool(done)))
            differing += int(outcome[0] != outcome[1])
            if outcome[0][1] or outcome[1][1]:
                break
            lean.policy.learn()
            shipped.policy.learn()
    lean.env.close()
    shipped.env.close()
    return differing


@dataclass(frozen=True)
class _Layout:
    """Where the Ant's parts and joints live in pybullet, read once per loaded robot."""

    parts: list  # (body id, link index or -1), in ``robot.parts`` order
    links: dict  # body id -> its link indices among the parts, in that order
    joint_body: int
    joint_indices: list
    limits: list  # (lower, upper) per ordered joint
    base: int  # the torso's body id


@functools.cache
def _keeping_client():
    """pybullet_utils' BulletClient keeping what it looks up (``disconnect`` excepted: looking
    it up marks the client closed)."""
    from pybullet_utils import bullet_client

    class KeepingClient(bullet_client.BulletClient):
        def __getattr__(self, name):
            attribute = bullet_client.BulletClient.__getattr__(self, name)
            if name != "disconnect":
                self.__dict__[name] = attribute
            return attribute

    return KeepingClient


def _pose(position, orientation) -> np.ndarray:
    """``BodyPart.get_pose``'s array."""
    (x, y, z), (a, b, c, d) = position, orientation
    return np.array([x, y, z, a, b, c, d])


def _lean_calc_state(self):
    """``WalkerBase.calc_state`` (pybullet_envs/robot_locomotors.py) reading pybullet in
    batches; from ``self.body_rpy`` on, its own lines."""
    import pybullet

    layout, p = self._lean_layout, self._p
    j = np.array(
        [
            (2 * (pos - 0.5 * (low + high)) / (high - low), 0.1 * vel)
            for (pos, vel, _, _), (low, high) in zip(
                p.getJointStates(layout.joint_body, layout.joint_indices), layout.limits
            )
        ],
        dtype=np.float32,
    ).flatten()
    self.joint_speeds = j[1::2]
    self.joints_at_limit = np.count_nonzero(np.abs(j[0::2]) > 0.99)

    states = {b: iter(p.getLinkStates(b, links)) for b, links in layout.links.items() if links}
    parts_xyz = np.array(
        [
            p.getBasePositionAndOrientation(body)[0] if link < 0 else next(states[body])[0]
            for body, link in layout.parts
        ]
    ).flatten()
    body_pose = _pose(*p.getBasePositionAndOrientation(layout.base))
    self.body_xyz = (parts_xyz[0::3].mean(), parts_xyz[1::3].mean(), body_pose[:3][2])
    self.body_real_xyz = body_pose[:3]
    self.body_rpy = pybullet.getEulerFromQuaternion(body_pose[3:])
    z = self.body_xyz[2]
    if self.initial_z is None:
        self.initial_z = z
    r, p_, yaw = self.body_rpy
    self.walk_target_theta = np.arctan2(
        self.walk_target_y - self.body_xyz[1], self.walk_target_x - self.body_xyz[0]
    )
    self.walk_target_dist = np.linalg.norm(
        [self.walk_target_y - self.body_xyz[1], self.walk_target_x - self.body_xyz[0]]
    )
    angle_to_target = self.walk_target_theta - yaw
    rot_speed = np.array(
        [[np.cos(-yaw), -np.sin(-yaw), 0], [np.sin(-yaw), np.cos(-yaw), 0], [0, 0, 1]]
    )
    (vx, vy, vz), _ = p.getBaseVelocity(layout.base)
    vx, vy, vz = np.dot(rot_speed, np.array([vx, vy, vz]))
    more = np.array(
        [
            z - self.initial_z,
            np.sin(angle_to_target),
            np.cos(angle_to_target),
            0.3 * vx,
            0.3 * vy,
            0.3 * vz,
            r,
            p_,
        ],
        dtype=np.float32,
    )
    return np.clip(np.concatenate([more] + [j] + [self.feet_contact]), -5, +5)


def _lean_apply_action(self, a):
    """``WalkerBase.apply_action``: the same torques, set in one call."""
    import pybullet

    assert np.isfinite(a).all()
    layout = self._lean_layout
    clipped = np.clip(a, -1, +1)  # elementwise: ``np.clip(a[n], -1, +1)`` for each n
    forces = [
        self.power * j.power_coef * float(clipped[n]) for n, j in enumerate(self.ordered_joints)
    ]
    self._p.setJointMotorControlArray(
        layout.joint_body, layout.joint_indices, pybullet.TORQUE_CONTROL, forces=forces
    )


class PortEpisode:
    """``rollout.Episode`` itself, observed."""

    def __init__(self, spec: PolicySpec, max_steps: int, port_version: int) -> None:
        self.episode = Episode(spec, standard(), "walk", max_steps, port_version=port_version)

    def run(self, params: np.ndarray, seed: int) -> Stats:
        speeds, saturation = np.zeros(8), [0.0]
        episode = self.episode

        def observe(loop, _totals) -> None:
            speeds[:] += np.abs(loop.physics.joint_velocities())
            saturation[0] += float(np.abs(loop.physics.data.ctrl).mean())

        outcome = episode.run(params, seed, training=True, on_step=observe)
        fell = outcome.steps < episode.max_steps
        return Stats(
            outcome.fitness,
            outcome.steps,
            fell,
            np.array(outcome.terms),
            speeds / outcome.steps,
            saturation[0] / outcome.steps,
        )


# -- workers (forked: each builds its episodes once) -------------------------------------------

_SETUP: dict = {}
_EPISODES: dict = {}


def _episode(engine: str, model: str):
    key = (engine, model)
    if key not in _EPISODES:
        spec, steps = _SETUP["specs"][model], _SETUP["steps"]
        _EPISODES[key] = (
            BulletEpisode(spec, steps)
            if engine == "pybullet"
            else PortEpisode(spec, steps, _SETUP["port_version"])
        )
    return _EPISODES[key]


def _candidate(job) -> Stats:
    engine, model, mean, sigma, seed, generation, index, popsize = job
    params = candidate(mean, sigma, seed, generation, index, popsize)
    episode_seed = seeding.derive_seed(seed, Purpose.EPISODE, generation, index)
    return _episode(engine, model).run(params, episode_seed)


def _replay(job) -> Stats:
    engine, model, params, seed = job
    return _episode(engine, model).run(params, seed)


# -- the three parts --------------------------------------------------------------------------


def evolve(pool, engine: str, model: str, config: RunConfig, seed: int):
    """OpenES on one engine. Returns the population-mean curve, falls per generation and the
    ES mean every EVERY generations (and the last)."""
    es = es_of(config, seed)
    state = es.init(_SETUP["specs"][model].num_params, init_std=config.init_std)
    curve, falls, means = [], [], {}
    for generation in range(config.generations):
        if generation % EVERY == 0:
            means[generation] = state.mean.copy()
        jobs = [
            (engine, model, state.mean, state.sigma, es.seed, generation, i, es.popsize)
            for i in range(es.popsize)
        ]
        stats = pool.map(_candidate, jobs, chunksize=4)
        fitness = np.array([s.fitness for s in stats])
        curve.append(float(fitness.mean()))
        falls.append(sum(s.fell for s in stats))
        state = es.tell(state, fitness).state
    means[config.generations] = state.mean.copy()
    return np.array(curve), np.array(falls), means


def evolve_cached(pool, engine: str, model: str, config: RunConfig, seed: int, cache):
    """``evolve``, kept in ``cache`` for pybullet (whose runs no port version changes)."""
    if engine != "pybullet" or cache is None:
        return evolve(pool, engine, model, config, seed)
    path = Path(cache) / (
        f"pybullet-{model}-seed{seed}-pop{config.es.popsize}-"
        f"gen{config.generations}-steps{config.episode_steps}.npz"
    )
    if path.exists():
        data = np.load(path)
        means = {int(k[5:]): data[k] for k in data.files if k.startswith("mean_")}
        return data["curve"], data["falls"], means
    curve, falls, means = evolve(pool, engine, model, config, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, curve=curve, falls=falls, **{f"mean_{g}": m for g, m in means.items()})
    return curve, falls, means


def replay(pool, model: str, means: dict, seeds: int) -> dict[str, list[Stats]]:
    """Every mean on both engines, from the same episode seeds."""
    jobs = [(model, params, 10_000 + s) for params in means for s in range(seeds)]
    return {
        engine: pool.map(_replay, [(engine, m, p, s) for m, p, s in jobs], chunksize=2)
        for engine in ENGINES
    }


def worst(ratios) -> float:
    """The ratio furthest from 1 either way (1.3 and 1/1.3 are as far)."""
    ratios = np.asarray(ratios, dtype=float)
    return float(ratios[np.nanargmax(np.abs(np.log(ratios)))])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument(
        "--hebbian-generations",
        type=int,
        default=None,
        help="generations of the Hebbian side-by-side [default: --generations]",
    )
    parser.add_argument("--popsize", type=int, default=32)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--port-version", type=int, default=PORT_VERSION)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--replay-seeds", type=int, default=3)
    parser.add_argument("--cross-episodes", type=int, default=10)
    parser.add_argument("--cache", metavar="DIR", help="keep pybullet's evolutions here")
    args = parser.parse_args()
    generations = {
        "static": args.generations,
        "hebbian": args.hebbian_generations or args.generations,
    }
    configs = {
        model: RunConfig.of(
            model,
            generations=generations[model],
            popsize=args.popsize,
            episode_steps=args.steps,
            port_version=args.port_version,
        )
        for model in MODELS
    }
    _SETUP.update(
        specs={m: c.policy_spec(args.seed) for m, c in configs.items()},
        steps=args.steps,
        port_version=args.port_version,
    )
    started = time.perf_counter()
    print(
        f"port version {args.port_version} vs pybullet; seed {args.seed}, population "
        f"{args.popsize}, {generations} generations, {args.steps}-step episodes"
    )
    results: dict = {}
    with mp.get_context("fork").Pool(args.workers) as pool:
        for model in MODELS:
            for engine in ENGINES:
                results[model, engine] = evolve_cached(
                    pool, engine, model, configs[model], args.seed, args.cache
                )
                print(
                    f"  evolved {model} on {engine} ({time.perf_counter() - started:.0f} s)",
                    flush=True,
                )
        replays = {
            model: replay(
                pool,
                model,
                [m for e in ENGINES for m in results[model, e][2].values()],
                args.replay_seeds,
            )
            for model in MODELS
        }
        cross = {
            (model, trained): replay(
                pool, model, [results[model, trained][2][generations[model]]], args.cross_episodes
            )
            for model in MODELS
            for trained in ENGINES
        }

    print(f"\n(c) population-mean fitness every {EVERY} generations (falls in brackets)")
    gaps = []
    for model in MODELS:
        (port_curve, port_falls, _), (bullet_curve, bullet_falls, _) = (
            results[model, e] for e in ENGINES
        )
        every = range(0, generations[model], EVERY)
        print(f"  {model}:  gen " + " ".join(f"{g:>7d}" for g in every))
        for name, curve, falls in (
            ("port", port_curve, port_falls),
            ("pybullet", bullet_curve, bullet_falls),
        ):
            points = " ".join(f"{curve[g]:7.1f}" for g in every)
            print(f"    {name:9s}{points}   [{falls.sum()} falls]")
        points = np.arange(EVERY, generations[model], EVERY)
        gap = np.abs(port_curve[points] - bullet_curve[points]) / np.abs(bullet_curve[points])
        gaps.append(float(gap.max()) if gap.size else float("nan"))
        print(f"    relative gap at generations {EVERY}, {2 * EVERY}, …: max {gaps[-1]:.3f}")
    hebbian_falls = [results["hebbian", e][1][1:].sum() for e in ENGINES]

    print("\n(a) evolved means replayed on both engines: mean |q̇| per joint, terms, falls")
    print(
        f"  {'':18s}"
        + " ".join(f"{j:>8s}" for j in JOINTS)
        + "   |a|  falls  "
        + " ".join(f"{t[:8]:>8s}" for t in REWARD_TERMS)
    )
    speed_ratios, electricity_ratios = [], []
    for model in MODELS:
        per_engine = {}
        for engine in ENGINES:
            stats = replays[model][engine]
            speed = np.mean([s.speed for s in stats], axis=0)
            terms = np.mean([s.terms for s in stats], axis=0)
            per_engine[engine] = speed, terms
            saturation, falls = np.mean([s.saturation for s in stats]), sum(s.fell for s in stats)
            print(
                f"  {model + ' ' + engine:18s}"
                + " ".join(f"{v:8.3f}" for v in speed)
                + f" {saturation:5.2f} {falls:5d}  "
                + " ".join(f"{v:8.1f}" for v in terms)
            )
        ratio = per_engine["port"][0] / per_engine["pybullet"][0]
        term_ratio = per_engine["port"][1] / per_engine["pybullet"][1]
        print(
            f"  {model + ' ratio':18s}"
            + " ".join(f"{v:8.2f}" for v in ratio)
            + "             "
            + " ".join(f"{v:8.2f}" for v in term_ratio)
        )
        speed_ratios.extend(ratio)
        electricity_ratios.append(float(term_ratio[ELECTRICITY]))

    print(
        f"\n(b) final means (generation {generations}) on both engines, "
        f"{args.cross_episodes} episodes: mean return (progress)"
    )
    print(f"  {'trained on':18s}" + "".join(f"{'on ' + e:>20s}" for e in ENGINES))
    for (model, trained), by_engine in cross.items():
        cells = "".join(
            f"{np.mean([s.fitness for s in by_engine[e]]):12.1f} "
            f"({np.mean([s.terms[1] for s in by_engine[e]]):5.1f})"
            for e in ENGINES
        )
        print(f"  {model + ' ' + trained:18s}{cells}")

    print(f"\n{time.perf_counter() - started:.0f} s")
    print(
        f"RESULT joint_speed_ratio={worst(speed_ratios):.3f} "
        f"electricity_ratio={worst(electricity_ratios):.3f} "
        f"fall_ratio_hebbian={hebbian_falls[0] / max(hebbian_falls[1], 1):.3f} "
        f"curve_gap={max(gaps):.3f}"
    )


if __name__ == "__main__":
    main()
