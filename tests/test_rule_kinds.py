"""The contract every registered rule kind keeps (``antmorph.policies.kinds``), one test per
clause, parametrized over the registry: a kind registered later is held to it with no new test.

Its network has the parameter count its record gives, ``reset`` zeroes every state it carries,
``learn(reward)`` takes the step's reward (and changes nothing by it where the kind ignores it),
``act`` is deterministic, its run's config builds it from the record, and a short run
interrupted and resumed is bit for bit the run that never stopped.
"""

from __future__ import annotations

import numpy as np
import pytest

from antmorph.ant import ACT_DIM, OBS_DIM
from antmorph.evolution import loop as training_loop
from antmorph.evolution.config import RunConfig, applies_to
from antmorph.evolution.loop import RunInterruptedError
from antmorph.exec import SerialExecutor
from antmorph.policies import PolicySpec, build_policy
from antmorph.policies.kinds import RULE_KINDS, RuleKind, kind_names, register, rule_kind
from antmorph.store import RunStore

KINDS = kind_names()
HIDDEN = (5, 3)
OBSERVATIONS = np.clip(np.random.default_rng(0).normal(0, 1, (12, OBS_DIM)), -5, 5)
REWARDS = np.random.default_rng(1).normal(1.0, 0.5, len(OBSERVATIONS))


def spec_of(kind: str) -> PolicySpec:
    """A small network of ``kind``: 7 rules at random where the kind shares rules, one per
    connection where it must, the weights where it has no rules."""
    random = rule_kind(kind).random_rules
    return PolicySpec.of_kind(kind, HIDDEN, 7 if random else None, 3 if random else None)


def genome(spec: PolicySpec, seed: int = 2) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, 0.5, spec.num_params)


def episode(policy, seed: int, rewards=REWARDS) -> tuple[np.ndarray, np.ndarray]:
    """Actions and final weights of one episode over the fixed observations."""
    policy.reset(np.random.default_rng(seed), training=False)
    actions = []
    for obs, reward in zip(OBSERVATIONS, rewards):
        actions.append(policy.act(obs).copy())
        policy.learn(float(reward))
    return np.array(actions), policy.weights.copy()


def test_the_registry_holds_the_papers_kinds_and_the_two_new_ones_in_order():
    assert KINDS == ("static", "hebbian", "abc", "modulated", "recurrent")
    assert kind_names(lambda k: k.takes_reward) == ("modulated",)
    assert {k: rule_kind(k).rule_width for k in KINDS} == {
        "static": None,
        "hebbian": 5,
        "abc": 3,
        "modulated": 5,
        "recurrent": 5,
    }
    assert applies_to() == {  # as config.APPLIES_TO listed them by hand
        "n_rules": ("hebbian", "modulated", "recurrent"),
        "input_noise": ("static",),
        "fresh_es_at_merge": ("hebbian", "abc", "modulated", "recurrent"),
    }


def test_a_name_is_one_kind_and_an_unknown_one_is_refused_naming_the_known():
    with pytest.raises(ValueError, match="registered already"):
        register(RuleKind("hebbian", build_policy, ("A",)))
    assert register(RULE_KINDS["hebbian"]) is RULE_KINDS["hebbian"]  # the same record: fine
    with pytest.raises(ValueError, match=r"unknown policy kind 'hebb'; expected one of \("):
        PolicySpec("hebb")
    with pytest.raises(ValueError, match="no rules to assign at random"):
        RuleKind("nothing", build_policy, random_rules=True)


@pytest.mark.parametrize("kind", KINDS)
def test_its_network_has_the_parameter_count_of_its_record(kind):
    record, spec = rule_kind(kind), spec_of(kind)
    layers = (OBS_DIM, *HIDDEN, ACT_DIM)
    connections = sum(a * b for a, b in zip(layers, layers[1:]))
    connections += HIDDEN[0] ** 2 if record.recurrent else 0  # W_rec, counted by hand
    assert spec.n_connections == connections
    expected = spec.n_rules * len(record.columns) if record.has_rules else connections
    assert spec.num_params == expected
    policy = build_policy(spec)
    assert type(policy) is record.network and policy.weights.size == connections
    policy.set_params(genome(spec))
    with pytest.raises(ValueError):
        policy.set_params(np.zeros(spec.num_params + 1))
    config = RunConfig(kind, hidden=HIDDEN)
    assert config.policy_spec(0).num_params == (
        connections * len(record.columns) if record.has_rules else connections
    )
    if record.has_rules:
        RunConfig(kind, hidden=HIDDEN, n_rules=connections)
        with pytest.raises(ValueError, match=f"n_rules must be 1 … {connections:,}"):
            RunConfig(kind, hidden=HIDDEN, n_rules=connections + 1)


@pytest.mark.parametrize("kind", KINDS)
def test_reset_zeroes_every_state_so_each_episode_is_a_fresh_networks(kind):
    spec = spec_of(kind)
    policy = build_policy(spec)
    policy.set_params(genome(spec))
    first = episode(policy, seed=4)
    episode(policy, seed=5)  # leaves weights, activations, any carried state behind
    policy.reset(np.random.default_rng(4), training=False)
    assert not any(layer.any() for layer in policy.activations)
    fresh = build_policy(spec)
    fresh.set_params(genome(spec))
    for a, b, c in zip(episode(policy, seed=4), episode(fresh, seed=4), first):
        assert np.array_equal(a, b) and np.array_equal(a, c)


@pytest.mark.parametrize("kind", KINDS)
def test_learn_takes_the_reward_and_only_a_kind_that_says_so_uses_it(kind):
    spec = spec_of(kind)
    policy = build_policy(spec)
    policy.set_params(genome(spec))
    assert policy.takes_reward is spec.takes_reward is rule_kind(kind).takes_reward
    _, weights = episode(policy, seed=6)
    _, other = episode(policy, seed=6, rewards=REWARDS + 0.25)
    if spec.takes_reward:
        assert not np.array_equal(weights, other)
    else:
        assert np.array_equal(weights, other)
        policy.reset(np.random.default_rng(6), training=False)
        for obs in OBSERVATIONS:  # and it may be called without one, as before
            policy.act(obs)
            policy.learn()
        assert np.array_equal(policy.weights, weights)
    policy.reset(np.random.default_rng(6), training=False)
    start = policy.weights.copy()
    assert np.array_equal(start, weights) is not rule_kind(kind).has_rules  # rules: it learned


@pytest.mark.parametrize("kind", KINDS)
def test_act_is_deterministic_and_gives_the_ants_action(kind):
    spec = spec_of(kind)
    a, b = build_policy(spec), build_policy(spec)
    for policy in (a, b):
        policy.set_params(genome(spec))
    actions_a, weights_a = episode(a, seed=7)
    actions_b, weights_b = episode(b, seed=7)
    assert np.array_equal(actions_a, actions_b) and np.array_equal(weights_a, weights_b)
    assert actions_a.shape == (len(OBSERVATIONS), ACT_DIM) and np.abs(actions_a).max() <= 1.0
    assert len(np.unique(actions_a[:, 0])) > 1  # the observations reach the action


def run_content(store: RunStore, run_id: int) -> dict:
    curves = store.generations(run_id)
    events = store.merge_events(run_id)
    return {
        "fitness": curves.fitness.tolist(),
        "env_steps": curves.env_steps.tolist(),
        "merged": [event.rule_table_after.tobytes() for event in events],
        "state": bytes(store.latest_checkpoint(run_id).state),
    }


@pytest.mark.parametrize("kind", KINDS)
def test_a_short_run_interrupted_and_resumed_is_the_run_that_never_stopped(kind, tmp_path):
    record = rule_kind(kind)
    config = RunConfig.of(
        kind,
        hidden=(4, 4),
        n_rules=16 if record.random_rules else None,
        generations=3,
        popsize=4,
        episode_steps=30,
        merge_at=(2,) if record.has_rules else (),
    )

    def interrupt_after_generation_1(report):
        if report.generation == 1:
            raise KeyboardInterrupt

    with RunStore(tmp_path / "runs.db") as store:
        straight = training_loop.start(store, config, 3, SerialExecutor(), name="straight")
        with pytest.raises(RunInterruptedError):
            training_loop.start(
                store,
                config,
                3,
                SerialExecutor(),
                name="stopped",
                listener=interrupt_after_generation_1,
            )
        resumed = training_loop.resume(store, "stopped", SerialExecutor())
        expected = run_content(store, straight)
        assert np.shape(expected["fitness"]) == (3, 4)  # every generation, every candidate
        assert len(expected["merged"]) == int(record.has_rules)
        assert run_content(store, resumed) == expected
