"""The walk task: observation layout, reward terms, termination, seeding, specs, fast loop."""

import math

import numpy as np
import pytest

from antmorph import env
from antmorph.env import AntPhysics, FastLoop, Walk
from antmorph.env.morphology import novel
from antmorph.env.tasks import ALIVE_HEIGHT, INITIAL_TORSO_HEIGHT


def constructed_state(
    torso=(0.0, 0.0, 0.75), yaw=0.0, joints=None, qvel=None, action=None
) -> tuple[AntPhysics, Walk]:
    """A physics placed by hand (no dynamics) and a task that has measured it."""
    physics = AntPhysics.from_morphology()
    task = Walk(random=0)
    task.initialize_episode(physics)
    qpos = physics.data.qpos
    qpos[0:3] = torso
    qpos[3:7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    mid = physics.nominal_range.mean(axis=1)
    physics.set_joint_angles(mid if joints is None else joints)
    physics.data.qvel[:] = 0.0 if qvel is None else qvel
    physics.after_reset()
    task.before_step(np.zeros(8) if action is None else action, physics)
    task.after_step(physics)
    return physics, task


def test_observation_layout_and_scaling():
    qvel = np.zeros(14)
    qvel[0:3] = (1.0, 2.0, -0.5)
    qvel[6:14] = np.arange(1, 9)
    physics, task = constructed_state(torso=(0.0, 0.0, 0.6), yaw=math.pi / 2, qvel=qvel)
    obs = task.observation
    assert obs[0] == pytest.approx(0.6 - INITIAL_TORSO_HEIGHT)
    # The target lies along +x; facing +y (yaw 90°) it is 90° to the right.
    assert obs[1] == pytest.approx(-1.0, abs=1e-6) and obs[2] == pytest.approx(0.0, abs=1e-6)
    # Velocity rotated by -yaw: world (1, 2) becomes (2, -1) in the torso's heading frame.
    np.testing.assert_allclose(obs[3:6], 0.3 * np.array([2.0, -1.0, -0.5]), atol=1e-9)
    assert obs[6] == pytest.approx(0.0) and obs[7] == pytest.approx(0.0)
    np.testing.assert_allclose(obs[8:24:2], 0.0, atol=1e-12)  # every joint at mid-range
    np.testing.assert_allclose(obs[9:24:2], 0.1 * np.arange(1, 9))
    np.testing.assert_array_equal(obs[24:28], 0.0)  # contacts lag one step, none before


def test_joint_positions_are_relative_to_their_limits_and_everything_is_clipped():
    physics = AntPhysics.from_morphology()
    upper = physics.nominal_range[:, 1]
    qvel = np.zeros(14)
    qvel[6] = 1000.0
    _, task = constructed_state(joints=upper, qvel=qvel)
    np.testing.assert_allclose(task.observation[8:24:2], 1.0)
    assert task.observation[9] == 5.0  # 0.1 x 1000 clipped to 5


def test_roll_and_pitch_follow_pybullet_euler_convention():
    physics, task = constructed_state()
    angle = 0.3
    physics.data.qpos[3:7] = (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)  # pitch
    physics.after_reset()
    task.after_step(physics)
    assert task.observation[7] == pytest.approx(angle)
    assert task.observation[6] == pytest.approx(0.0, abs=1e-12)


def test_alive_and_termination_follow_torso_height():
    _, standing = constructed_state(torso=(0, 0, ALIVE_HEIGHT + 0.01))
    assert standing.reward_terms.alive == 1.0
    assert standing.get_termination(None) is None
    _, fallen = constructed_state(torso=(0, 0, ALIVE_HEIGHT - 0.01))
    assert fallen.reward_terms.alive == -1.0
    assert fallen.get_termination(None) == 0.0


def test_non_finite_state_ends_the_episode():
    physics, task = constructed_state()
    physics.data.qvel[6] = np.nan
    task.after_step(physics)
    assert task.get_termination(physics) == 0.0


def test_progress_is_the_potential_difference_of_the_centroid():
    physics, task = constructed_state(torso=(0.0, 0.0, 0.75))
    before = physics.centroid()[0]
    physics.data.qpos[0] = 0.1  # the whole body moves 0.1 m towards the target
    physics.after_reset()
    task.after_step(physics)
    moved = physics.centroid()[0] - before
    assert moved == pytest.approx(0.1 * 21 / 22)  # the floor point does not move
    assert task.reward_terms.progress == pytest.approx(moved / 0.0165, rel=1e-6)


def test_electricity_and_joints_at_limit_costs():
    qvel = np.zeros(14)
    qvel[6:14] = 2.0
    action = np.full(8, 0.5)
    action[0] = 3.0  # the cost uses the unclipped action
    physics = AntPhysics.from_morphology()
    joints = physics.nominal_range.mean(axis=1)
    joints[:3] = physics.nominal_range[:3, 1]  # three joints at their upper limit
    _, task = constructed_state(joints=joints, qvel=qvel, action=action)
    speeds = 0.1 * 2.0
    expected = -2.0 * np.mean(np.abs(action * speeds)) - 0.1 * np.mean(action**2)
    assert task.reward_terms.electricity == pytest.approx(expected)
    assert task.reward_terms.joints_at_limit == pytest.approx(-0.3)
    assert task.reward_terms.feet_collision == 0.0
    assert task.get_reward(None) == pytest.approx(sum(task.reward_terms))


def test_foot_contact_appears_in_the_next_observation():
    physics = AntPhysics.from_morphology()
    loop = FastLoop(physics, Walk(random=0))
    loop.reset()
    contacts = []
    for _ in range(60):
        obs, _, _ = loop.step(np.zeros(8))
        contacts.append(obs[24:28].copy())
    assert not contacts[0].any()
    assert np.array(contacts[-1]).sum() >= 1  # the fallen ant touches the floor


def test_same_seed_same_trajectory_other_seed_other_start():
    def trajectory(seed):
        environment = env.load(seed=seed)
        rng = np.random.default_rng(7)
        steps = [environment.reset()]
        steps += [environment.step(rng.uniform(-1, 1, 8)) for _ in range(30)]
        return np.array([s.observation["state"] for s in steps]), [s.reward for s in steps[1:]]

    obs_a, rewards_a = trajectory(3)
    obs_b, rewards_b = trajectory(3)
    np.testing.assert_array_equal(obs_a, obs_b)
    assert rewards_a == rewards_b
    obs_c, _ = trajectory(4)
    assert not np.array_equal(obs_a[0], obs_c[0])


def test_specs_match_what_steps_return():
    environment = env.load(novel()[3], seed=0)
    action_spec = environment.action_spec()
    observation_spec = environment.observation_spec()
    assert action_spec.shape == (8,) and action_spec.minimum == -1 and action_spec.maximum == 1
    timestep = environment.reset()
    for _ in range(5):
        for name, spec in observation_spec.items():
            spec.validate(timestep.observation[name])
        timestep = environment.step(action_spec.generate_value())
    assert isinstance(timestep.reward, float)


def test_time_limit_is_counted_in_control_steps():
    environment = env.load(seed=0, max_steps=25)
    environment.reset()
    rng = np.random.default_rng(0)
    ankles_into_range = np.array([0, 1, 0, -1, 0, -1, 0, 1])  # keeps the ant on its feet
    steps = 0
    while True:
        timestep = environment.step(rng.uniform(-0.2, 0.2, 8) + ankles_into_range)
        steps += 1
        if timestep.last():
            break
    assert steps == 25 and timestep.discount == 1.0  # a time-out, not a fall


def test_fast_loop_matches_dm_control_environment_step_for_step():
    rng = np.random.default_rng(11)
    actions = rng.uniform(-1.2, 1.2, (300, 8))
    environment = env.load(seed=5)
    timestep = environment.reset()
    loop = FastLoop(AntPhysics.from_morphology(), Walk(random=5))
    obs = loop.reset()
    np.testing.assert_array_equal(obs, timestep.observation["state"])
    for action in actions:
        timestep = environment.step(action)
        obs, terms, done = loop.step(action)
        np.testing.assert_array_equal(obs, timestep.observation["state"])
        np.testing.assert_array_equal(terms, environment.task.terms)
        assert float(terms.sum()) == timestep.reward
        assert done == timestep.last()
        if done:
            break
    assert loop.steps > 20


def test_unknown_task_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown task"):
        env.load(task="run")
