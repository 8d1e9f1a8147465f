"""Rule analysis: usage counts, top rules, and the Δw recorder."""

from __future__ import annotations

import numpy as np
import pytest

from antmorph.policies import DeltaRecorder, PolicySpec, build_policy, rule_usage, top_rules


def test_usage_and_top_rules() -> None:
    assignment = np.array([2, 2, 2, 0, 1, 1, 3, 3])
    np.testing.assert_array_equal(rule_usage(assignment, 5), [1, 2, 3, 2, 0])
    np.testing.assert_array_equal(top_rules(assignment, k=3), [2, 1, 3])


def test_recorded_deltas_are_the_applied_updates() -> None:
    spec = PolicySpec.hebbian_random_rules(40, seed=0)
    policy = build_policy(spec)
    policy.set_params(np.random.default_rng(1).normal(0, 0.1, spec.num_params))
    recorder = DeltaRecorder(spec, per_rule=16, max_steps=4, every=2, seed=0)
    policy.recorder = recorder
    policy.reset(np.random.default_rng(2), training=True)
    applied = []
    for _ in range(10):
        policy.act(np.random.default_rng(3).normal(0, 1, 28))
        before = policy.weights.copy()
        policy.learn()
        applied.append(policy.weights - before)
    assert recorder.steps_seen == 10 and recorder.rows == 4  # steps 0, 2, 4, 6; then full
    np.testing.assert_array_equal(recorder.rules, top_rules(spec.assignment))
    rule = int(recorder.rules[0])
    sampled = recorder.connections[: recorder.deltas(rule).shape[1]]
    assert np.all(spec.assignment[sampled] == rule) and sampled.size == 16
    expected = np.array([applied[step][sampled] for step in (0, 2, 4, 6)])
    np.testing.assert_allclose(recorder.deltas(rule), expected, rtol=1e-9, atol=1e-17)
    assert set(recorder.as_dict()) == set(map(int, recorder.rules))
    recorder.reset()
    assert recorder.rows == 0 and recorder.deltas(rule).shape == (0, 16)


def test_recorder_needs_rules() -> None:
    with pytest.raises(ValueError):
        DeltaRecorder(PolicySpec.static())
