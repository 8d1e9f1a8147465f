"""K-Means merges: halving, centres, composition of assignments, invalid targets."""

from __future__ import annotations

import numpy as np
import pytest

from antmorph.policies import PolicySpec, merge


@pytest.fixture(scope="module")
def start() -> tuple[np.ndarray, np.ndarray]:
    """1,024 rules of N(0, 0.1), followed by 12,288 connections at random."""
    spec = PolicySpec.hebbian_random_rules(1024, seed=0)
    return np.random.default_rng(1).normal(0, 0.1, (1024, 5)), spec.assignment


def test_merge_halves_and_gives_every_connection_its_centre(start) -> None:
    rules, assignment = start
    result = merge(rules, assignment, 512, seed=3)
    assert result.rules.shape == (512, 5) and result.n_rules == 512
    assert result.assignment.shape == assignment.shape
    np.testing.assert_array_equal(result.assignment, result.labels[assignment])
    for cluster in range(0, 512, 37):
        members = rules[result.labels == cluster]
        np.testing.assert_allclose(result.rules[cluster], members.mean(axis=0), atol=1e-12)
    assert result.rules_per_cluster.sum() == 1024 and result.rules_per_cluster.min() >= 1
    assert result.connections_per_rule.sum() == assignment.size
    assert result.inertia > 0 and result.n_iter >= 1


def test_two_merges_compose(start) -> None:
    rules, assignment = start
    first = merge(rules, assignment, 512, seed=3)
    second = merge(first.rules, first.assignment, 256, seed=4)
    np.testing.assert_array_equal(second.assignment, second.labels[first.labels[assignment]])
    # Connections that shared a rule still share one; each follows its final cluster's centre.
    for old_rule in range(0, 1024, 101):
        assert np.unique(second.assignment[assignment == old_rule]).size <= 1
    spec = PolicySpec.hebbian_per_connection().with_rules(256, second.assignment)
    assert spec.num_params == 1280


def test_same_seed_same_merge(start) -> None:
    rules, assignment = start
    a, b = merge(rules, assignment, 100, seed=7), merge(rules, assignment, 100, seed=7)
    np.testing.assert_array_equal(a.rules, b.rules)
    np.testing.assert_array_equal(a.assignment, b.assignment)


def test_merge_works_on_abc_tables() -> None:
    rules = np.random.default_rng(0).normal(0, 0.1, (64, 3))
    result = merge(rules, np.arange(64), 1, seed=0)
    np.testing.assert_allclose(result.rules[0], rules.mean(axis=0), atol=1e-12)
    assert set(result.assignment) == {0}


@pytest.mark.parametrize("target", [0, -1, 1024, 2000, 2.5, True, None])
def test_invalid_targets_raise(start, target) -> None:
    rules, assignment = start
    with pytest.raises(ValueError):
        merge(rules, assignment, target, seed=0)


def test_invalid_inputs_raise(start) -> None:
    rules, assignment = start
    with pytest.raises(ValueError, match="2-D"):
        merge(rules.ravel(), assignment, 10, seed=0)
    with pytest.raises(ValueError, match="NaN"):
        merge(np.where(rules > 0.25, np.nan, rules), assignment, 10, seed=0)
    with pytest.raises(ValueError, match="outside"):
        merge(rules[:10], assignment, 5, seed=0)
