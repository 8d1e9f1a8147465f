"""Joint responses to saturated actions on the port and on pybullet's AntBulletEnv-v0, side by side.

Controlled experiments for docs/port.md ("Saturated actions"): each joint alone driven by a
constant +1 or −1 action from a mid-range pose, the body in the air (no gravity, no contact, a
free base) or standing on the floor; the angle and speed of the driven joint over the first
steps, on both engines, and the same with the port's candidate changes one at a time:

- ``box``: link inertias as Bullet computes them for an MJCF body without <inertial> (the
  diagonal inertia of the link's AABB box, ``btCompoundShape::calculateLocalInertia``): port
  version 2 since antmorph 0.3, where ``port`` is version 1;
- ``drag``: Bullet's link drag (``btMultiBody`` linear and angular damping 0.04 with its
  quadratic term) as external forces every substep;
- ``box+drag``.

Needs pybullet and gym 0.23.1 (``pip install 'antmorph[parity]'``), never the tool itself.

    python benchmarks/parity_dynamics.py [--steps 10]
    python benchmarks/parity_dynamics.py --write-reference tests/data/pybullet_saturated.json

``--write-reference`` records pybullet's in-air responses (every joint, ±1, angle and speed at
each of the first REFERENCE_STEPS steps) for ``tests/test_env.py``, which pins the port to them.
"""

from __future__ import annotations

import argparse
import math

import mujoco
import numpy as np

from antmorph.env import JOINTS, N_SUBSTEPS, AntPhysics

ANKLE_MID = math.radians(65.0)
POSE = np.array([0.0, ANKLE_MID, 0.0, -ANKLE_MID, 0.0, -ANKLE_MID, 0.0, ANKLE_MID])
"""Hips straight, every ankle in the middle of its range (30°–100°, signs as the ranges)."""
LINK_DRAG = 0.04  # btMultiBody m_linearDamping = m_angularDamping


# -- pybullet ---------------------------------------------------------------------------------


class Bullet:
    def __init__(self) -> None:
        import gym
        import pybullet_envs  # noqa: F401  (registers AntBulletEnv-v0)

        self.env = gym.make("AntBulletEnv-v0")
        self.env.reset()
        self.u = self.env.unwrapped
        self.p = self.u._p
        self.robot = self.u.robot
        self.body = self.robot.objects[0]

    def place(self, air: bool, z: float) -> None:
        self.p.setGravity(0, 0, 0 if air else -9.8)
        self.p.resetBasePositionAndOrientation(self.body, [0, 0, z], [0, 0, 0, 1])
        self.p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        for joint, q in zip(self.robot.ordered_joints, POSE):
            joint.reset_current_position(float(q), 0.0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.robot.apply_action(action)
        self.u.scene.global_step()
        state = np.array([j.current_position() for j in self.robot.ordered_joints])
        return state[:, 0], state[:, 1]

    def inertias(self) -> list[tuple[str, float, np.ndarray]]:
        out = []
        for link in range(self.p.getNumJoints(self.body)):
            info = self.p.getDynamicsInfo(self.body, link)
            name = self.p.getJointInfo(self.body, link)[12].decode()
            out.append((name, info[0], np.array(info[2])))
        return out


# -- the port ---------------------------------------------------------------------------------


class Port:
    """``port`` = port version 1 (the capsules' exact inertias), ``box`` = version 2 (Bullet's
    box inertias, ``morphology._set_bullet_inertias``), either with ``+drag``."""

    def __init__(self, variant: str = "port") -> None:
        self.physics = AntPhysics.from_morphology(port_version=2 if "box" in variant else 1)
        self.m, self.d = self.physics.model.ptr, self.physics.data.ptr
        self.drag = "drag" in variant

    def place(self, air: bool, z: float) -> None:
        m, d = self.m, self.d
        m.opt.gravity[:] = (0, 0, 0 if air else -9.8)
        with self.physics.reset_context():
            d.qpos[:] = 0
            d.qpos[0:3] = (0, 0, z)
            d.qpos[3:7] = (1, 0, 0, 0)
            d.qvel[:] = 0
            self.physics.set_joint_angles(POSE)
        self.physics.reset_ratchet()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.d.ctrl[:] = np.clip(action, -1, 1)
        if self.drag:
            for _ in range(N_SUBSTEPS):
                apply_link_drag(self.m, self.d)
                self.physics.step(1)
        else:
            self.physics.step()
        return self.physics.joint_angles().copy(), self.physics.joint_velocities().copy()


def apply_link_drag(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """Bullet's per-link drag as external forces at each body's COM (world frame)."""
    velocity = np.zeros(6)
    for body in range(1, m.nbody):
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, body, velocity, 0)
        angular, linear = velocity[:3], velocity[3:]
        rot = d.ximat[body].reshape(3, 3)
        inertia = rot @ np.diag(m.body_inertia[body]) @ rot.T
        d.xfrc_applied[body, 3:] = -inertia @ angular * LINK_DRAG * (1 + np.linalg.norm(angular))
        d.xfrc_applied[body, :3] = (
            -m.body_mass[body] * linear * LINK_DRAG * (1 + np.linalg.norm(linear))
        )


# -- the experiments --------------------------------------------------------------------------


STANDING_Z = 0.598
"""Torso height at which the mid-range pose's feet rest on the floor (lowest point 0.005 m up,
computed on the port); the body then settles for SETTLE steps of zero action on both engines."""
SETTLE = 20


def response(engine, joint: int, sign: float, air: bool, steps: int) -> tuple[float, float]:
    """(angle moved, mean |speed|) of ``joint`` over ``steps`` steps of a constant action."""
    engine.place(air, 3.0 if air else STANDING_Z)
    if not air:
        for _ in range(SETTLE):
            engine.step(np.zeros(8))
    action = np.zeros(8)
    action[joint] = sign
    start, _ = engine.step(np.zeros(8))
    start = start[joint]
    speeds = []
    for _ in range(steps):
        q, qd = engine.step(action)
        speeds.append(abs(qd[joint]))
    return float(q[joint] - start), float(np.mean(speeds))


def limit_hit(engine, joint: int, steps: int = 20) -> tuple[float, float, int]:
    """In the air: +1 for ``steps`` steps into the upper limit, then −1. Returns the largest
    overshoot past the nominal limit (rad), the joint's speed 5 steps after reversing, and how
    many steps after reversing it is back inside its range."""
    engine.place(True, 3.0)
    upper = NOMINAL_UPPER[joint]
    action = np.zeros(8)
    action[joint] = 1.0
    overshoot = 0.0
    for _ in range(steps):
        q, _ = engine.step(action)
        overshoot = max(overshoot, q[joint] - upper)
    action[joint] = -1.0
    back, speed_5 = None, 0.0
    for t in range(1, steps + 1):
        q, qd = engine.step(action)
        if t == 5:
            speed_5 = abs(qd[joint])
        if back is None and q[joint] <= upper:
            back = t
    return overshoot, speed_5, -1 if back is None else back


NOMINAL_UPPER = np.radians([40, 100, 40, -30, 40, -30, 40, 100])
"""Upper ends of the ranges in action order (ankle_2 and ankle_3 range from −100° to −30°)."""


PERIOD = 25  # control steps per gait cycle (0.41 s)
PHASES = np.array([0.0, 0.5, 1.0, 1.5, 1.0, 1.5, 0.0, 0.5]) * np.pi
"""A trot: diagonal legs (FL+BR, FR+BL) in phase, ankles a quarter cycle behind their hips."""


def gait_action(t: int) -> np.ndarray:
    """Bang-bang: every joint saturated at ±1, as evolved controllers mostly are."""
    return np.sign(np.sin(2 * np.pi * t / PERIOD + PHASES))


def gait(engine: str, steps: int, variant: str = "port", seed: int = 0) -> dict[str, np.ndarray]:
    """``steps`` steps of the bang-bang trot from the env's reset of ``seed``, on the floor."""
    from antmorph.env import FastLoop, Walk

    bullet = Bullet()
    bullet.env.seed(seed)
    bullet.env.reset()
    q0 = np.array([j.current_position()[0] for j in bullet.robot.ordered_joints])
    speeds, terms, beyond, falls = [], [], [], 0
    if engine == "pybullet":
        for t in range(steps):
            _, _, done, _ = bullet.env.step(gait_action(t))
            _, qd = zip(*[j.current_position() for j in bullet.robot.ordered_joints])
            speeds.append(np.abs(qd))
            terms.append(np.array(bullet.u.rewards[:4]))
            beyond.append(
                np.abs(
                    np.array(
                        [j.current_relative_position()[0] for j in bullet.robot.ordered_joints]
                    )
                )
                > 1
            )
            falls += bool(done and t < steps - 1)
    else:
        port = Port(variant)
        task = Walk(random=0)
        task.start_from(q0)
        loop = FastLoop(port.physics, task, max_steps=10**9)
        loop.reset()
        for t in range(steps):
            if port.drag:
                task.before_step(gait_action(t), port.physics)
                for _ in range(N_SUBSTEPS):
                    apply_link_drag(port.m, port.d)
                    port.physics.step(1)
                task.after_step(port.physics)
                step_terms, alive = task.terms, task.alive
            else:
                _, step_terms, _ = loop.step(gait_action(t))
                alive = task.alive
            speeds.append(np.abs(port.physics.joint_velocities()))
            terms.append(np.array(step_terms[:4]))
            beyond.append(np.abs(port.physics.joint_positions_relative()) > 1)
            falls += alive < 0
    return {
        "speed": np.mean(speeds, axis=0),
        "terms": np.sum(terms, axis=0),
        "beyond": np.mean(beyond, axis=0),
        "falls": falls,
    }


REFERENCE_STEPS = 10


def write_reference(path: str) -> None:
    """pybullet's in-air response of every joint to a constant ±1, step by step, and its
    link masses and inertias (getDynamicsInfo)."""
    import json

    import pybullet

    bullet = Bullet()
    responses = []
    for joint, name in enumerate(JOINTS):
        for sign in (1.0, -1.0):
            bullet.place(True, 3.0)
            action = np.zeros(8)
            action[joint] = sign
            angles, speeds = [], []
            for _ in range(REFERENCE_STEPS):
                q, qd = bullet.step(action)
                angles.append(float(q[joint]))
                speeds.append(float(qd[joint]))
            responses.append({"joint": name, "action": sign, "angle": angles, "speed": speeds})
    record = {
        "source": f"pybullet {pybullet.getAPIVersion()} AntBulletEnv-v0 (gym 0.23.1), "
        "benchmarks/parity_dynamics.py --write-reference",
        "pose": POSE.tolist(),
        "torso_height": 3.0,
        "gravity": 0.0,
        "responses": responses,
        "links": [
            {"link": name, "mass": mass, "inertia": inertia.tolist()}
            for name, mass, inertia in bullet.inertias()
        ],
    }
    with open(path, "w") as f:
        json.dump(record, f, indent=1)
        f.write("\n")
    print(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--gait-steps", type=int, default=300)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--write-reference", metavar="PATH")
    args = parser.parse_args()
    if args.write_reference:
        write_reference(args.write_reference)
        return
    bullet = Bullet()
    ports = {v: Port(v) for v in ("port", "box", "drag", "box+drag")}
    print("link inertias (pybullet getDynamicsInfo local inertia diagonal vs port diagonal):")
    port_m, box_m = ports["port"].m, ports["box"].m
    for name, mass, inertia in bullet.inertias():
        print(f"  {name:12s} m {mass:7.3f}  bullet {np.round(inertia, 4)}")
    for body in range(1, port_m.nbody):
        name = mujoco.mj_id2name(port_m, mujoco.mjtObj.mjOBJ_BODY, body)
        print(
            f"  {name:18s} port {np.round(port_m.body_inertia[body], 4)}  "
            f"box {np.round(box_m.body_inertia[body], 4)}"
        )
    ratios: dict[str, list[float]] = {v: [] for v in ports}
    for air in (True, False):
        print(
            f"\n{'in the air' if air else 'on the floor'}: mean |q̇| over {args.steps} steps "
            "(rad/s), driven joint alone"
        )
        print(f"  {'joint':8s} {'a':>3s} {'pybullet':>9s} " + " ".join(f"{v:>9s}" for v in ports))
        for joint, name in enumerate(JOINTS):
            for sign in (1.0, -1.0):
                _, ref = response(bullet, joint, sign, air, args.steps)
                cells = []
                for variant, port in ports.items():
                    _, speed = response(port, joint, sign, air, args.steps)
                    cells.append(f"{speed:9.3f}")
                    ratios[variant].append(speed / ref if ref > 1e-9 else math.nan)
                print(f"  {name:8s} {sign:+3.0f} {ref:9.3f} " + " ".join(cells))
    print("\nlimits, in the air: +1 into the upper limit for 20 steps, then −1")
    print(
        f"  {'joint':8s} {'engine':9s} {'overshoot':>9s} {'|q̇| 5 steps after':>18s} "
        f"{'back in range after':>20s}"
    )
    for joint in (0, 1):
        for name, engine in (("pybullet", bullet), *ports.items()):
            over, speed, back = limit_hit(engine, joint)
            print(f"  {JOINTS[joint]:8s} {name:9s} {over:9.4f} {speed:18.3f} {back:20d}")
    summary = " ".join(
        f"speed_ratio_{v.replace('+', '_')}={np.nanmedian(r):.3f}" for v, r in ratios.items()
    )
    print(f"\nbang-bang trot ({args.gait_steps} steps, period {PERIOD}), seeds {args.seeds}:")
    reference = [gait("pybullet", args.gait_steps, seed=s) for s in range(args.seeds)]
    ref_speed = np.mean([r["speed"] for r in reference], axis=0)
    ref_terms = np.mean([r["terms"] for r in reference], axis=0)
    print(
        f"  {'pybullet':9s} |q̇| {np.round(ref_speed, 2)}  Σ alive/progress/electricity/limits "
        f"{np.round(ref_terms, 1)}  beyond range {np.mean([r['beyond'] for r in reference]):.2f}"
        f"  steps fallen {sum(r['falls'] for r in reference)}"
    )
    for variant in ports:
        runs = [gait("port", args.gait_steps, variant, seed=s) for s in range(args.seeds)]
        speed = np.mean([r["speed"] for r in runs], axis=0)
        terms = np.mean([r["terms"] for r in runs], axis=0)
        ratio = speed / ref_speed
        print(
            f"  {variant:9s} |q̇| {np.round(speed, 2)}  Σ {np.round(terms, 1)}  beyond range "
            f"{np.mean([r['beyond'] for r in runs]):.2f}  steps fallen "
            f"{sum(r['falls'] for r in runs)}  speed ratio {np.round(ratio, 2)} "
            f"electricity ratio {terms[2] / ref_terms[2]:.2f}"
        )
        key = variant.replace("+", "_")
        summary += f" gait_speed_ratio_{key}={np.max(ratio):.3f}"
        summary += f" gait_electricity_ratio_{key}={terms[2] / ref_terms[2]:.3f}"
    print(f"\nRESULT {summary}")


if __name__ == "__main__":
    main()
