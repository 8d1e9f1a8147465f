"""Episodes: shared rules vs. their per-connection expansion, seeding, training-only noise."""

import numpy as np

from antmorph.evolution.episode import Episode, EpisodeProblem
from antmorph.policies import PolicySpec


def test_a_shared_rule_table_and_its_per_connection_copy_give_identical_episodes():
    shared = PolicySpec.hebbian_random_rules(50, seed=3)
    table = np.random.default_rng(0).normal(0.0, 0.1, (50, 5))
    per_connection = PolicySpec.hebbian_per_connection()
    expanded = table[shared.assignment]
    a = Episode(shared, max_steps=150).run(table.ravel(), seed=9)
    b = Episode(per_connection, max_steps=150).run(expanded.ravel(), seed=9)
    assert a == b and a.steps > 20


def test_same_seed_same_episode_other_seed_other_episode():
    spec = PolicySpec.hebbian_random_rules(20, seed=1)
    params = np.random.default_rng(1).normal(0.0, 0.1, spec.num_params)
    runner = Episode(spec, max_steps=100)
    first, again, other = runner.run(params, 4), runner.run(params, 4), runner.run(params, 5)
    assert first == again
    assert first != other


def test_input_noise_only_in_training_episodes():
    params = np.random.default_rng(2).normal(0.0, 0.1, PolicySpec.static().num_params)
    noisy = Episode(PolicySpec.static(input_noise=0.1), max_steps=80)
    clean = Episode(PolicySpec.static(), max_steps=80)
    assert noisy.run(params, 0, training=False) == clean.run(params, 0, training=False)
    assert noisy.run(params, 0, training=True) != clean.run(params, 0, training=True)
    assert clean.run(params, 0, training=True) == clean.run(params, 0, training=False)


def test_fitness_is_the_summed_reward_or_progress_only():
    spec = PolicySpec.static(hidden=(32, 16))
    params = np.random.default_rng(3).normal(0.0, 0.3, spec.num_params)
    walk = Episode(spec, task="walk", max_steps=60).run(params, seed=1)
    distance = Episode(spec, task="distance", max_steps=60).run(params, seed=1)
    assert walk.terms == distance.terms
    assert walk.fitness == sum(walk.terms)
    assert distance.fitness == walk.terms[1]


def test_problem_key_changes_with_the_assignment():
    a = EpisodeProblem(PolicySpec.hebbian_random_rules(10, seed=1))
    b = EpisodeProblem(PolicySpec.hebbian_random_rules(10, seed=2))
    assert a.key != b.key
    assert a.key == EpisodeProblem(PolicySpec.hebbian_random_rules(10, seed=1)).key
