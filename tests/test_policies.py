"""Networks: the fused kernels against plain loops, rule sharing, seeding, noise, sizes."""

from __future__ import annotations

import multiprocessing
import pickle

import numpy as np
import pytest

from antmorph.ant import ACT_DIM, OBS_DIM
from antmorph.policies import Layout, PolicySpec, build_policy
from antmorph.policies.spec import SMALL_HIDDEN

TINY = (5, 4)
"""Hidden sizes small enough for plain Python loops over every connection."""

# The kernels run the same IEEE operations in the same order as the loops below (fastmath off);
# only tanh differs (numba's libm vs numpy's SIMD tanh, 1 ulp), hence a relative 1e-12.
RTOL = 1e-12


def naive_forward(layout: Layout, weights: np.ndarray, obs: np.ndarray) -> list[np.ndarray]:
    acts = [np.asarray(obs, dtype=np.float64)]
    for layer, (n_in, n_out) in enumerate(layout.shapes):
        post = np.zeros(n_out)
        for j in range(n_out):
            for i in range(n_in):
                post[j] += acts[-1][i] * weights[layout.connection(layer, i, j)]
        acts.append(np.tanh(post))
    return acts


def naive_update(spec: PolicySpec, table: np.ndarray, weights: np.ndarray, acts) -> np.ndarray:
    """One Hebbian step, connection by connection, straight from the paper's formula."""
    updated = weights.copy()
    layout = spec.layout
    for layer, (n_in, n_out) in enumerate(layout.shapes):
        for i in range(n_in):
            for j in range(n_out):
                k = layout.connection(layer, i, j)
                x, y = acts[layer][i], acts[layer + 1][j]
                if spec.kind == "abc":
                    A, B, C = table[spec.assignment[k]]
                    updated[k] += A * x * y + B * x + C * y
                else:
                    A, B, C, D, eta = table[spec.assignment[k]]
                    updated[k] += eta * (A * x * y + B * x + C * y + D)
    return updated


def run(spec: PolicySpec, genome: np.ndarray, seed: int, steps: int = 50, training=True):
    """Actions and final weights of ``steps`` act/learn steps on random observations."""
    policy = build_policy(spec)
    policy.set_params(genome)
    rng = np.random.default_rng(seed)
    policy.reset(rng, training=training)
    observations = np.random.default_rng(1000 + seed).normal(0, 1, (steps, spec.obs_dim))
    actions = []
    for obs in observations:
        actions.append(policy.act(obs).copy())
        policy.learn()
    return np.array(actions), policy.weights.copy()


@pytest.mark.parametrize(
    "spec",
    [
        PolicySpec.hebbian_per_connection(hidden=TINY),
        PolicySpec.hebbian_random_rules(7, seed=3, hidden=TINY),
        PolicySpec.abc(hidden=TINY),
    ],
    ids=["per-connection", "shared", "abc"],
)
def test_kernels_equal_plain_loops(spec: PolicySpec) -> None:
    rng = np.random.default_rng(0)
    table = rng.normal(0, 0.5, (spec.n_rules, spec.rule_width))
    policy = build_policy(spec)
    policy.set_params(table.ravel())
    policy.reset(rng, training=False)
    for _ in range(5):
        weights = policy.weights.copy()
        obs = rng.normal(0, 2, spec.obs_dim)
        action = policy.act(obs)
        expected = naive_forward(spec.layout, weights, obs)
        np.testing.assert_allclose(
            np.concatenate(policy.activations), np.concatenate(expected), rtol=RTOL, atol=1e-15
        )
        np.testing.assert_array_equal(action, policy.activations[-1])
        policy.learn()
        np.testing.assert_allclose(
            policy.weights, naive_update(spec, table, weights, expected), rtol=RTOL, atol=1e-15
        )


def test_full_size_update_equals_plain_loop() -> None:
    spec = PolicySpec.hebbian_random_rules(500, seed=1)
    rng = np.random.default_rng(2)
    table = rng.normal(0, 0.1, (500, 5))
    policy = build_policy(spec)
    policy.set_params(table)
    policy.reset(rng, training=True)
    weights = policy.weights.copy()
    policy.act(rng.normal(0, 1, 28))
    policy.learn()
    expected = naive_update(spec, table, weights, policy.activations)
    np.testing.assert_allclose(policy.weights, expected, rtol=RTOL, atol=1e-15)


def test_shared_table_runs_like_the_same_rules_per_connection() -> None:
    shared = PolicySpec.hebbian_random_rules(12, seed=5)
    table = np.random.default_rng(6).normal(0, 0.1, (12, 5))
    per_connection = PolicySpec.hebbian_per_connection()
    expanded = table[shared.assignment]
    actions_a, weights_a = run(shared, table.ravel(), seed=7)
    actions_b, weights_b = run(per_connection, expanded.ravel(), seed=7)
    np.testing.assert_array_equal(actions_a, actions_b)
    np.testing.assert_array_equal(weights_a, weights_b)


def test_same_seed_same_weights_and_actions() -> None:
    spec = PolicySpec.hebbian_per_connection()
    genome = np.random.default_rng(0).normal(0, 0.1, spec.num_params)
    actions_a, weights_a = run(spec, genome, seed=11)
    actions_b, weights_b = run(spec, genome, seed=11)
    actions_c, _ = run(spec, genome, seed=12)
    np.testing.assert_array_equal(actions_a, actions_b)
    np.testing.assert_array_equal(weights_a, weights_b)
    assert not np.array_equal(actions_a, actions_c)


def first_actions(policy, seed: int, steps: int = 3) -> np.ndarray:
    policy.reset(np.random.default_rng(seed), training=True)
    actions = []
    for _ in range(steps):
        actions.append(policy.act(np.full(28, 0.5)).copy())
        policy.learn()
    return np.array(actions)


def test_reused_policy_starts_each_episode_afresh() -> None:
    spec = PolicySpec.hebbian_random_rules(500, seed=0)
    genome = np.random.default_rng(1).normal(0, 0.1, spec.num_params)
    reused = build_policy(spec)
    reused.set_params(genome)
    first_actions(reused, seed=9)
    fresh = build_policy(spec)
    fresh.set_params(genome)
    np.testing.assert_array_equal(first_actions(reused, seed=3), first_actions(fresh, seed=3))


def test_initial_weights_uniform_within_bound() -> None:
    policy = build_policy(PolicySpec.hebbian_per_connection())
    policy.set_params(np.zeros(61_440))
    policy.reset(np.random.default_rng(0), training=False)
    weights = policy.weights
    assert weights.min() >= -0.1 and weights.max() < 0.1
    assert abs(weights.mean()) < 0.005 and weights.std() == pytest.approx(0.2 / 12**0.5, rel=0.02)


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        (PolicySpec.static(), 12_288),
        (PolicySpec.static(hidden=SMALL_HIDDEN), 1_536),
        (PolicySpec.static(input_noise=0.05), 12_288),
        (PolicySpec.hebbian_random_rules(500, seed=0), 2_500),
        (PolicySpec.abc(), 36_864),
        (PolicySpec.hebbian_per_connection(), 61_440),
    ]
    + [
        (PolicySpec.hebbian_per_connection().with_rules(n, np.arange(12_288) % n), 5 * n)
        for n in (6_144, 3_072, 1_536, 768, 384)
    ],
)
def test_parameter_counts_match_table_1(spec: PolicySpec, expected: int) -> None:
    assert spec.num_params == expected
    assert spec.n_connections == (12_288 if spec.hidden == (128, 64) else 1_536)


def test_static_genome_is_the_weights_in_connection_order() -> None:
    spec = PolicySpec.static(hidden=TINY)
    genome = np.random.default_rng(0).normal(0, 1, spec.num_params)
    policy = build_policy(spec)
    policy.set_params(genome)
    policy.reset(np.random.default_rng(1), training=True)
    obs = np.linspace(-1, 1, 28)
    np.testing.assert_allclose(
        policy.act(obs), naive_forward(spec.layout, genome, obs)[-1], rtol=RTOL
    )
    policy.learn()
    np.testing.assert_array_equal(policy.weights, genome)


def test_input_noise_only_in_training_episodes() -> None:
    sigma = 0.1
    noisy = PolicySpec.static(hidden=TINY, input_noise=sigma)
    genome = np.random.default_rng(0).normal(0, 1, noisy.num_params)
    obs = np.random.default_rng(1).normal(0, 1, 28)
    policy = build_policy(noisy)
    policy.set_params(genome)

    policy.reset(np.random.default_rng(2), training=False)
    clean_action = naive_forward(noisy.layout, genome, obs)[-1]
    np.testing.assert_allclose(policy.act(obs), clean_action, rtol=RTOL)
    np.testing.assert_array_equal(policy.activations[0], obs)

    policy.reset(np.random.default_rng(2), training=True)
    policy.act(obs)
    expected_noise = sigma * np.random.default_rng(2).standard_normal(28)
    np.testing.assert_allclose(policy.activations[0], obs + expected_noise, rtol=1e-15)
    assert not np.allclose(policy.activations[-1], clean_action)

    clean = build_policy(PolicySpec.static(hidden=TINY))
    clean.set_params(genome)
    clean.reset(np.random.default_rng(2), training=True)
    np.testing.assert_allclose(clean.act(obs), clean_action, rtol=RTOL)


def test_layout_is_pre_major() -> None:
    layout = PolicySpec.static().layout
    assert layout.weight_offsets == (0, 3_584, 11_776, 12_288)
    assert layout.connection(0, 0, 1) == 1
    assert layout.connection(0, 1, 0) == 128
    assert layout.connection(1, 2, 3) == 3_584 + 2 * 64 + 3
    pre, post = layout.endpoints(np.array([1, 128, 3_584 + 2 * 64 + 3]))
    np.testing.assert_array_equal(pre, [0, 1, 28 + 2])
    np.testing.assert_array_equal(post, [28 + 1, 28 + 0, 28 + 128 + 3])


def test_spec_is_a_picklable_value() -> None:
    spec = PolicySpec.hebbian_random_rules(500, seed=4)
    copy = pickle.loads(pickle.dumps(spec))
    assert copy == spec and hash(copy) == hash(spec)
    assert spec != PolicySpec.hebbian_random_rules(500, seed=5)
    assert not spec.assignment.flags.writeable


@pytest.mark.parametrize(
    "make",
    [
        lambda: PolicySpec("plastic"),
        lambda: PolicySpec("static", n_rules=3),
        lambda: PolicySpec("hebbian"),
        lambda: PolicySpec("hebbian", n_rules=2, assignment=np.zeros(10, dtype=int)),
        lambda: PolicySpec("hebbian", n_rules=2, assignment=np.full(12_288, 2)),
        lambda: PolicySpec("hebbian", n_rules=2, assignment=np.zeros(12_288)),
        lambda: PolicySpec.static(input_noise=-0.1),
        lambda: PolicySpec.static(hidden=(128, 0)),
        lambda: PolicySpec.static().with_rules(2, np.zeros(12_288, dtype=int)),
    ],
)
def test_invalid_specs_raise(make) -> None:
    with pytest.raises(ValueError):
        make()


def test_misuse_raises_clearly() -> None:
    policy = build_policy(PolicySpec.hebbian_random_rules(10, seed=0))
    with pytest.raises(RuntimeError, match="set_params"):
        policy.reset(np.random.default_rng(0), training=True)
    with pytest.raises(ValueError, match="10 rules x 5"):
        policy.set_params(np.zeros(49))
    with pytest.raises(ValueError, match="input length"):
        policy.act(np.zeros(27))


def _actions_in_fresh_process(spec: PolicySpec) -> np.ndarray:
    return run(spec, np.full(spec.num_params, 0.05), seed=1, steps=5)[0]


def test_policies_run_in_fresh_worker_processes() -> None:
    spec = PolicySpec.hebbian_random_rules(50, seed=0)
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        remote = pool.apply(_actions_in_fresh_process, (spec,))
    np.testing.assert_array_equal(remote, _actions_in_fresh_process(spec))


def test_the_ants_sizes_are_those_of_the_mujoco_model_and_the_observation_kernel():
    """One definition (antmorph.ant), tied to what the body has: an actuator per joint; the
    body's 8 values, a relative position and a speed per joint and a contact per foot observed
    (env/_kernels.py writes them in that order)."""
    from antmorph.env import AntPhysics, make_task, tasks
    from antmorph.env.physics import FEET, JOINTS

    physics = AntPhysics.from_morphology(None)
    task = make_task("walk", 0)
    task.initialize_episode(physics)
    assert physics.model.nu == len(JOINTS) == ACT_DIM
    assert 8 + 2 * len(JOINTS) + len(FEET) == OBS_DIM
    assert task.observation.shape == (OBS_DIM,) and task.action_spec(physics).shape == (ACT_DIM,)
    assert (tasks.OBSERVATION_SIZE, tasks.ACTION_SIZE) == (OBS_DIM, ACT_DIM)
    assert (PolicySpec.static().obs_dim, PolicySpec.static().act_dim) == (OBS_DIM, ACT_DIM)
