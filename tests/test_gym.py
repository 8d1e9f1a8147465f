"""The Gymnasium environment: registration in either import order, Gymnasium's own checker,
seeding, and the replay of antmorph's own episodes through ``gymnasium.make``, bit for bit."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import antmorph
from antmorph import registration
from antmorph.env import REWARD_TERMS, episode_streams
from antmorph.env.morphology import by_name, novel
from antmorph.evolution.episode import FITNESS_TERMS, Episode
from antmorph.policies import PolicySpec, build_policy

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = antmorph.ENV_ID
STEPS = 200
"""The replayed episodes' length: antmorph's ``max_steps`` and Gymnasium's max_episode_steps."""

INFINITE_BOUNDS = "observation space m"
"""check_env warns of pybullet's own (-inf, inf) observation bounds; nothing else may warn."""


def python(code: str, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *flags, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )


def assert_ran(result: subprocess.CompletedProcess) -> None:
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok", result.stdout + result.stderr


MAKE_AND_STEP = f"""
env = gymnasium.make({ENV_ID!r}, morphology="FL-0.35", max_episode_steps=3)
env.reset(seed=0)
env.step(env.action_space.sample())
assert not any(type(f).__name__ == "_RegisterAfterImport" for f in sys.meta_path)
print("ok")
"""
"""The second half of each import-order check: make works, the one-shot finder is gone."""


def test_import_antmorph_stays_light_and_gymnasium_imported_after_it_has_the_env():
    assert_ran(
        python(
            textwrap.dedent(
                """
                import sys
                import antmorph
                heavy = [m for m in ("gymnasium", "numpy", "mujoco") if m in sys.modules]
                assert not heavy, heavy
                import gymnasium
                assert antmorph.ENV_ID in gymnasium.registry
                """
            )
            + MAKE_AND_STEP
        )
    )


def test_gymnasium_imported_first_has_the_env_after_import_antmorph():
    assert_ran(
        python(
            textwrap.dedent(
                """
                import sys
                import gymnasium
                import antmorph
                assert antmorph.ENV_ID in gymnasium.registry
                """
            )
            + MAKE_AND_STEP
        )
    )


def test_without_gymnasium_installed_import_antmorph_works_and_gymnasium_is_still_missing():
    """No site-packages at all (-I -S): only antmorph's floor-0 modules can load."""
    result = python(
        f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        import antmorph
        try:
            import gymnasium
        except ModuleNotFoundError as error:
            assert error.name == "gymnasium", error
            print("ok")
        """,
        "-I",
        "-S",
    )
    assert_ran(result)


def test_the_id_is_registered_once_with_gyms_time_limit():
    spec = gymnasium.spec(ENV_ID)
    assert spec.entry_point == "antmorph.env.gym:AntBulletEnv"
    assert spec.max_episode_steps == 1000
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an id is registered again
        registration.register()
        registration.register_on_gymnasium_import()
    assert gymnasium.spec(ENV_ID) is spec


def test_make_passes_its_keyword_arguments_on():
    env = gymnasium.make(ENV_ID, morphology="FL-0.35", port_version=1, task="distance")
    inner = env.unwrapped
    assert inner.morphology == by_name("FL-0.35")
    assert inner.loop.physics.morphology == by_name("FL-0.35")
    assert inner.loop.physics.port_version == 1
    assert type(inner.loop.task).__name__ == "Distance"
    assert env.spec.max_episode_steps == 1000
    body = novel()[7]
    assert gymnasium.make(ENV_ID, morphology=body).unwrapped.morphology == body
    lengths = gymnasium.make(ENV_ID, morphology="0.4/0.4/0.38/0.4").unwrapped.morphology
    assert lengths.ankles == (0.4, 0.4, 0.38, 0.4)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"morphology": "FL-0.99x"}, "unknown morphology 'FL-0.99x'"),
        ({"port_version": 99}, "unknown port version 99"),
        ({"task": "run"}, "unknown task 'run'"),
        ({"render_mode": "depth_array"}, "unknown render_mode 'depth_array'"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")  # gymnasium.make's
def test_bad_arguments_are_clear_value_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gymnasium.make(ENV_ID, **kwargs)


def test_the_port_version_changes_the_dynamics():
    actions = np.random.default_rng(1).uniform(-1, 1, (20, 8))
    runs = []
    for port_version in (1, 2):
        env = gymnasium.make(ENV_ID, port_version=port_version)
        env.reset(seed=4)
        runs.append([env.step(a)[0] for a in actions])
    assert not np.array_equal(runs[0], runs[1])


@pytest.mark.parametrize(("morphology", "port_version"), [("standard", 2), ("FL-0.35", 1)])
def test_gymnasiums_checker_passes(morphology, port_version):
    env = gymnasium.make(ENV_ID, morphology=morphology, port_version=port_version)
    assert env.unwrapped.loop.physics.port_version == port_version
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)  # rendering: test_rgb_array_renders
    others = [str(w.message) for w in caught if INFINITE_BOUNDS not in str(w.message)]
    assert len(caught) - len(others) == 2 and not others, others


def play(env, seed: int | None, actions: np.ndarray):
    """Observations, rewards and the reset's info of one episode of fixed actions."""
    observation, info = env.reset(seed=seed)
    observations, rewards = [observation], []
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        observations.append(observation)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), info


def test_a_seeded_reset_is_reproducible_and_seeds_differ():
    actions = np.random.default_rng(2).uniform(-1, 1, (15, 8))
    env = gymnasium.make(ENV_ID, max_episode_steps=15)
    first, rewards, info = play(env, 5, actions)
    assert info["episode_seed"] == 5 and len(rewards) == 15
    again, rewards_again, _ = play(env, 5, actions)
    np.testing.assert_array_equal(again, first)
    np.testing.assert_array_equal(rewards_again, rewards)
    other, _, _ = play(env, 6, actions)
    assert not np.array_equal(other[0], first[0])  # the initial joint angles differ
    fresh, _, _ = play(gymnasium.make(ENV_ID, max_episode_steps=15), 5, actions)
    np.testing.assert_array_equal(fresh, first)


def test_unseeded_resets_differ_and_follow_from_the_last_seeded_one():
    env = gymnasium.make(ENV_ID)

    def sequence():
        observation, _ = env.reset(seed=11)
        starts, seeds = [observation], []
        for _ in range(3):
            observation, info = env.reset()
            starts.append(observation)
            seeds.append(info["episode_seed"])
        return np.array(starts), seeds

    starts, seeds = sequence()
    assert len({s.tobytes() for s in starts}) == 4
    again, seeds_again = sequence()
    np.testing.assert_array_equal(again, starts)
    assert seeds_again == seeds
    # An unseeded reset is antmorph's episode of the seed it reports.
    np.testing.assert_array_equal(env.reset(seed=seeds[1])[0], starts[2])


def test_actions_are_clipped_for_the_motors_only_as_in_pybullet():
    env = gymnasium.make(ENV_ID)
    steps = []
    for action in (np.ones(8), np.full(8, 3.0)):
        env.reset(seed=0)
        steps.append(env.step(action))
    np.testing.assert_array_equal(steps[0][0], steps[1][0])  # the motors got the same torques
    assert steps[0][4]["electricity"] != steps[1][4]["electricity"]  # the costs see the action
    ragged = [[0.0, 1.0], [0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # eight items, no shape
    for wrong in (0.5, np.ones(1), np.ones(3), ragged):  # no broadcasting of one to 8 motors
        with pytest.raises(ValueError, match="an action of shape"):
            env.step(wrong)


def test_step_before_reset_is_refused():
    env = gymnasium.make(ENV_ID).unwrapped
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(8))


def test_step_info_holds_the_reward_terms_and_the_reward_is_the_tasks():
    for task, picked in FITNESS_TERMS.items():
        env = gymnasium.make(ENV_ID, task=task)
        env.reset(seed=3)
        observation, reward, _, _, info = env.step(np.full(8, 0.5))
        terms = info["terms"]
        assert terms.dtype == np.float64 and terms.shape == (len(REWARD_TERMS),)
        assert [info[name] for name in REWARD_TERMS] == terms.tolist()
        assert reward == float(terms[picked].sum())
        assert observation.dtype == np.float64 and observation in env.observation_space


def replay(env, spec: PolicySpec, params: np.ndarray, seed: int) -> tuple[np.ndarray, int]:
    """antmorph's episode ``seed`` played through Gymnasium, in Episode.run's order: act, step,
    add the terms, stop at the end, else learn."""
    policy = build_policy(spec)
    policy.set_params(params)
    policy.reset(episode_streams(seed)[1], training=False)
    observation, _ = env.reset(seed=seed)
    totals, steps = np.zeros(len(REWARD_TERMS)), 0
    while True:
        observation, _, terminated, truncated, info = env.step(policy.act(observation))
        totals += info["terms"]
        steps += 1
        if terminated or truncated:
            return totals, steps
        policy.learn()


STATIC = PolicySpec.static(hidden=(32, 16))
HEBBIAN = PolicySpec.hebbian_per_connection(hidden=(32, 16))


@pytest.mark.parametrize(
    ("spec", "body", "task", "scale", "seed", "falls"),
    [
        (STATIC, "standard", "walk", 0.3, 3, False),  # stands to the time limit (truncated)
        (STATIC, "FL-0.35", "distance", 1.0, 1, True),  # falls after 72 steps (terminated)
        # a network that learns (the step that ends the episode gets no update), a body by
        # its lengths, to the time limit
        (HEBBIAN, "0.4/0.37/0.37/0.4", "walk", 0.3, 2, False),
    ],
    ids=["static-standard-walk", "static-novel-distance", "hebbian-lengths-walk"],
)
def test_an_episode_through_gymnasium_is_antmorphs_own_episode(
    spec, body, task, scale, seed, falls
):
    episode = Episode(spec, by_name(body), task, max_steps=STEPS)
    params = np.random.default_rng(seed).normal(0.0, scale, spec.num_params)
    outcome = episode.run(params, seed, training=False)
    assert (outcome.steps < STEPS) == falls  # both ways an episode ends are covered
    env = gymnasium.make(ENV_ID, morphology=body, task=task, max_episode_steps=STEPS)
    totals, steps = replay(env, spec, params, seed)
    assert steps == outcome.steps
    assert float(totals[FITNESS_TERMS[task]].sum()) == outcome.fitness
    assert tuple(float(t) for t in totals) == outcome.terms


@pytest.mark.render
def test_rgb_array_renders_and_passes_the_checker_with_rendering():
    """In a child process: mujoco.Renderer takes its GL back end from MUJOCO_GL at import."""
    from antmorph.render.backend import backend

    name = backend()
    env = {**os.environ, "MUJOCO_GL": name, "PYOPENGL_PLATFORM": name}
    code = f"""
        import warnings
        import antmorph, gymnasium, numpy as np
        from gymnasium.utils.env_checker import check_env
        env = gymnasium.make({ENV_ID!r}, render_mode="rgb_array", max_episode_steps=10)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        others = [str(w.message) for w in caught if {INFINITE_BOUNDS!r} not in str(w.message)]
        assert not others, others
        env.reset(seed=0)
        first = env.render()
        for _ in range(5):
            env.step(np.ones(8))
        frame = env.render()
        assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8, frame.shape
        assert frame.std() > 5 and not np.array_equal(frame, first)  # a scene, and it moved
        env.close()
        env.close()
        print("ok")
    """
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=180,
        env=env,
        cwd=ROOT,
    )
    assert_ran(result)
