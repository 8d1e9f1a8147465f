"""The port's dynamics against pybullet where evolved controllers go: saturated actions.

``tests/data/pybullet_saturated.json`` holds pybullet's own numbers (recorded by
``benchmarks/parity_dynamics.py --write-reference`` with pybullet 3.2.7 and gym 0.23.1): each
link's mass and inertia, and each joint's response to a constant ±1 action from a mid-range pose
with the body in the air (no gravity, no contact). Port version 2 must reproduce them; version 1,
kept so that old runs replay as they were trained, must stay as it was.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from antmorph.env import JOINTS, AntPhysics, morphology
from antmorph.env.morphology import PORT_VERSION, PORT_VERSIONS

REFERENCE = json.loads((Path(__file__).parent / "data" / "pybullet_saturated.json").read_text())
FREE_STEPS = 4
"""Steps before the fastest joint (a hip, 40° from its limit) reaches its limit."""


def in_air_response(port_version: int, joint: int, action: float) -> tuple[np.ndarray, np.ndarray]:
    """Angle and speed of ``joint`` at each step of a constant ``action``, as the reference."""
    physics = AntPhysics.from_morphology(port_version=port_version)
    m, d = physics.model.ptr, physics.data.ptr
    m.opt.gravity[:] = (0.0, 0.0, REFERENCE["gravity"])
    with physics.reset_context():
        d.qpos[:] = 0.0
        d.qpos[0:3] = (0.0, 0.0, REFERENCE["torso_height"])
        d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        physics.set_joint_angles(np.array(REFERENCE["pose"]))
    physics.reset_ratchet()
    angles, speeds = [], []
    for _ in range(len(REFERENCE["responses"][0]["speed"])):
        d.ctrl[:] = 0.0
        d.ctrl[joint] = action
        physics.step()
        angles.append(physics.joint_angles()[joint])
        speeds.append(physics.joint_velocities()[joint])
    return np.array(angles), np.array(speeds)


STEPS = json.loads((Path(__file__).parent / "data" / "antbullet_reference_steps.json").read_text())
TRAJECTORIES = {t["name"]: t for t in STEPS["trajectories"]}


def replay(port_version: int, trajectory: dict) -> dict:
    """pybullet's 200 reference actions from its initial angles, on the port, past done."""
    from antmorph.env import FastLoop, Walk

    task = Walk(random=0)
    task.start_from(trajectory["joint_q"])
    loop = FastLoop(AntPhysics.from_morphology(port_version=port_version), task, max_steps=10**9)
    reset = loop.reset().copy()
    terms, first_done, step1 = [], None, None
    for t, action in enumerate(trajectory["actions"]):
        observation, step_terms, done = loop.step(np.array(action))
        step1 = observation.copy() if t == 0 else step1
        first_done = t if done and first_done is None else first_done
        terms.append(np.array(step_terms))
    return {
        "reset": reset,
        "step1": step1,
        "first_done": first_done,
        "terms": np.sum(terms, axis=0),
    }


@pytest.mark.parametrize("port_version", sorted(PORT_VERSIONS))
def test_the_parity_figures_of_docs_port_md_hold_on_every_version(port_version):
    """Reset to 1e-6, the first step to rounding, the zero-action collapse at pybullet's step."""
    for trajectory in TRAJECTORIES.values():
        result = replay(port_version, trajectory)
        assert np.abs(result["reset"] - trajectory["reset_obs"]).max() < 1e-6
        assert np.abs(result["step1"] - trajectory["step1_obs"]).max() < 0.05
    zero = replay(port_version, TRAJECTORIES["zero"])
    assert zero["first_done"] == TRAJECTORIES["zero"]["first_done"] == 19


def test_version_2_brings_every_term_of_the_trot_closer_to_pybullet():
    """Progress, electricity and joints-at-limit of the 200-step reference trot: version 2 off
    by 1.8 / 19.2 / 5.2 (version 1: 7.7 / 26.5 / 20.1, progress of the wrong sign)."""
    reference = np.sum(TRAJECTORIES["trot"]["reward_terms"], axis=0)
    errors = {v: np.abs(replay(v, TRAJECTORIES["trot"])["terms"] - reference)[1:4] for v in (1, 2)}
    assert np.all(errors[2] < errors[1])
    assert np.all(errors[2] < (3.0, 25.0, 8.0))


def test_new_runs_use_the_latest_port_version_and_unknown_versions_are_refused():
    assert PORT_VERSION == max(PORT_VERSIONS) == 2
    with pytest.raises(ValueError, match="unknown port version 3"):
        morphology.build(port_version=3)


def test_link_masses_and_inertias_are_pybullets_on_version_2():
    model = morphology.build(port_version=2)
    for link in REFERENCE["links"]:
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link["link"])
        if body < 0:
            continue  # pybullet's massless links of the fixed joints
        np.testing.assert_allclose(model.body_mass[body], link["mass"], rtol=1e-6)
        np.testing.assert_allclose(model.body_inertia[body], link["inertia"], rtol=1e-4)
        np.testing.assert_array_equal(model.body_iquat[body], (1, 0, 0, 0))  # link frame


def test_version_1_keeps_the_capsules_exact_inertias():
    thigh = mujoco.mj_name2id(morphology.build(port_version=1), mujoco.mjtObj.mjOBJ_BODY, "aux_1")
    np.testing.assert_allclose(
        morphology.build(port_version=1).body_inertia[thigh], (0.1136, 0.1136, 0.0237), atol=1e-4
    )


def test_short_ankles_change_the_box_inertia_of_their_link_only():
    body = morphology.Morphology.from_lengths((0.35, 0.4, 0.4, 0.4))
    short, standard = morphology.build(body), morphology.build()
    feet = [
        mujoco.mj_name2id(standard, mujoco.mjtObj.mjOBJ_BODY, f"{side}_foot")
        for side in ("front_left", "front_right")
    ]
    assert np.all(short.body_inertia[feet[0]] < standard.body_inertia[feet[0]])
    np.testing.assert_array_equal(short.body_inertia[feet[1]], standard.body_inertia[feet[1]])


@pytest.mark.parametrize(
    "response", REFERENCE["responses"], ids=lambda r: f"{r['joint']}{r['action']:+.0f}"
)
def test_saturated_joint_response_in_the_air_is_pybullets(response):
    """Until the limit: the hips within 2 % of pybullet's angle and speed at every step (port
    version 1's were 1.4x too fast); the ankles 0–15 % slower, the known residual of the
    axis-quirk armature (docs/port.md, "Link inertias")."""
    joint = JOINTS.index(response["joint"])
    angles, speeds = in_air_response(2, joint, response["action"])
    speed = np.array(response["speed"][:FREE_STEPS])
    moved = np.array(response["angle"][:FREE_STEPS]) - REFERENCE["pose"][joint]
    port_moved = angles[:FREE_STEPS] - REFERENCE["pose"][joint]
    if response["joint"].startswith("hip"):
        np.testing.assert_allclose(speeds[:FREE_STEPS], speed, rtol=0.02)
        np.testing.assert_allclose(port_moved, moved, rtol=0.02)
        _, old = in_air_response(1, joint, response["action"])
        assert np.all(np.abs(old[1:FREE_STEPS]) > 1.3 * np.abs(speed[1:]))
    else:
        ratios = np.concatenate([speeds[:FREE_STEPS] / speed, port_moved / moved])
        assert np.all((ratios > 0.85) & (ratios < 1.0)), ratios


# -- the port version of a run ------------------------------------------------------------------


def test_a_config_stored_before_port_versions_replays_on_version_1():
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.presets import get_preset

    stored = get_preset("demo").to_dict()
    assert stored["port_version"] == PORT_VERSION  # new runs store the version they use
    del stored["port_version"]  # as antmorph 0.1 and 0.2 stored it
    assert RunConfig.from_dict(stored).port_version == 1


def test_runs_on_two_port_versions_are_two_models_and_show_says_which(tmp_path):
    from conftest import antmorph_here

    from antmorph.report.identity import IdentityResolver
    from antmorph.store import RunStore

    def antmorph(*args):
        return antmorph_here(*args, db=db)

    db = tmp_path / "runs.db"
    tiny = [
        "--generations",
        "1",
        "--popsize",
        "2",
        "--episode-steps",
        "20",
        "--executor",
        "serial",
        "--quiet",
    ]
    for name, version in (("new", 2), ("old", 1)):
        made = antmorph(
            "run", "--preset", "demo", "--name", name, "--set", f"port_version={version}", *tiny
        )
        assert made.returncode == 0, made.stderr
    shown = antmorph("show", "old").stdout
    assert f"port version 1: {PORT_VERSIONS[1]}" in " ".join(shown.split())
    assert "port version 2" in antmorph("show", "new").stdout
    with RunStore(db) as store:
        resolve = IdentityResolver(store)
        new, old = (resolve(store.get_run(name)) for name in ("new", "old"))
    assert new.key != old.key  # never pooled in one Table 1 row
    refused = antmorph("run", "--preset", "demo", "--set", "port_version=7", *tiny)
    assert refused.returncode == 1
    [line] = refused.stderr.strip().splitlines()
    assert line.startswith("error: ") and "unknown port version 7" in line
