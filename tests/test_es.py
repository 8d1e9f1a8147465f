"""OpenES against estool's formulas written out independently, plus convergence and resume."""

from __future__ import annotations

import os
import resource
import subprocess
import sys

import numpy as np
import pytest

from antmorph.evolution import seeding
from antmorph.evolution.es import (
    ESSettings,
    ESState,
    OpenES,
    candidate,
    centered_ranks,
    perturbation,
)
from antmorph.evolution.seeding import Purpose


def estool_centered_ranks(x: np.ndarray) -> np.ndarray:
    ranks = np.empty(len(x), dtype=int)
    ranks[x.argsort()] = np.arange(len(x))
    y = ranks.astype(np.float32)
    y /= x.size - 1
    y -= 0.5
    return y


class EstoolReference:
    """estool's OpenES (antithetic, rank fitness) and Adam, noise from the stated streams."""

    def __init__(self, es: OpenES, mu: np.ndarray) -> None:
        self.es, self.mu = es, mu.copy()
        self.sigma, self.learning_rate = es.settings.sigma_init, es.settings.learning_rate
        self.m = np.zeros(mu.size, dtype=np.float32)
        self.v = np.zeros(mu.size, dtype=np.float32)
        self.t = 0

    def ask(self, generation: int) -> np.ndarray:
        half = self.es.popsize // 2
        rows = [seeding.rng(self.es.seed, Purpose.ES_NOISE, generation, k) for k in range(half)]
        epsilon_half = np.stack([rng.standard_normal(self.mu.size) for rng in rows])
        self.epsilon = np.concatenate([epsilon_half, -epsilon_half])
        self.solutions = self.mu.reshape(1, -1) + self.epsilon * self.sigma
        return self.solutions

    def tell(self, fitness: np.ndarray) -> None:
        es = self.es
        reward = estool_centered_ranks(np.array(fitness))
        if es.settings.weight_decay > 0:
            reward += -es.settings.weight_decay * np.mean(self.solutions * self.solutions, axis=1)
        normalized = (reward - np.mean(reward)) / np.std(reward)
        change_mu = 1.0 / (es.popsize * self.sigma) * np.dot(self.epsilon.T, normalized)
        globalg = -change_mu
        self.t += 1
        a = self.learning_rate * np.sqrt(1 - es.beta2**self.t) / (1 - es.beta1**self.t)
        self.m = es.beta1 * self.m + (1 - es.beta1) * globalg
        self.v = es.beta2 * self.v + (1 - es.beta2) * (globalg * globalg)
        self.mu = self.mu + -a * self.m / (np.sqrt(self.v) + es.epsilon)
        if self.sigma > es.settings.sigma_limit:
            self.sigma *= es.settings.sigma_decay
        if self.learning_rate > es.settings.learning_rate_limit:
            self.learning_rate *= es.settings.learning_rate_decay


def sphere(x: np.ndarray) -> np.ndarray:
    return -np.sum((x - 1.0) ** 2, axis=-1)


# Decays that reach their limits within a few generations: σ 0.1 → 0.05 → 0.025 → 0.0125.
FAST_DECAYS = dict(sigma_decay=0.5, sigma_limit=0.02, learning_rate_decay=0.5)


@pytest.mark.parametrize("weight_decay", [0.0, 0.01])
def test_tell_matches_estool_formulas(weight_decay):
    settings = ESSettings(
        popsize=16, learning_rate_limit=0.03, weight_decay=weight_decay, **FAST_DECAYS
    )
    es = OpenES(seed=11, settings=settings)
    state = es.init(7, init_std=0.1)
    reference = EstoolReference(es, state.mean)
    fitness_rng = np.random.default_rng(0)
    for generation in range(6):
        expected = reference.ask(generation)
        solutions = es.ask(state)
        np.testing.assert_array_equal(solutions, state.mean + reference.epsilon * state.sigma)
        np.testing.assert_allclose(solutions, expected, rtol=1e-12, atol=1e-15)
        fitness = fitness_rng.normal(size=es.popsize).round(1)  # rounding makes ties
        state, nonfinite = es.tell(state, fitness)
        reference.tell(fitness)
        assert nonfinite == 0 and state.generation == generation + 1 and state.t == reference.t
        np.testing.assert_allclose(state.mean, reference.mu, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(state.m, reference.m, rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(state.v, reference.v, rtol=1e-10, atol=1e-15)
        assert (state.sigma, state.learning_rate) == (reference.sigma, reference.learning_rate)
    assert state.sigma == 0.0125 and state.learning_rate == 0.025  # stopped one step past a limit


def test_gradient_is_estools_change_mu_and_points_uphill():
    """What benchmarks/es_signal.py weighs a replayed generation by: tell's own gradient."""
    es = OpenES(seed=3, settings=ESSettings(popsize=200))
    state = es.init(6, init_std=0.1)
    reference = EstoolReference(es, state.mean)
    uphill = np.array([1.0, -2.0, 0.5, 0.0, 3.0, -1.0])
    fitness = reference.ask(state.generation) @ uphill
    gradient, nonfinite = es.gradient(state, fitness)
    ranks = estool_centered_ranks(fitness)
    z = (ranks - np.mean(ranks)) / np.std(ranks)
    expected = np.dot(reference.epsilon.T, z) / (es.popsize * reference.sigma)
    np.testing.assert_allclose(gradient, expected, rtol=1e-12, atol=1e-12)
    assert nonfinite == 0
    assert gradient @ uphill / (np.linalg.norm(gradient) * np.linalg.norm(uphill)) > 0.95
    # tell steps along it: Adam's first step from zero moments has the gradient's signs
    step = es.tell(state, fitness).state.mean - state.mean
    np.testing.assert_array_equal(np.sign(step), np.sign(gradient))


def test_centered_ranks_are_estools_on_finite_input_ties_included():
    fitness = np.random.default_rng(1).integers(0, 5, size=40).astype(float)
    ranks, nonfinite = centered_ranks(fitness)
    assert ranks.dtype == np.float32 and nonfinite == 0
    np.testing.assert_array_equal(ranks, estool_centered_ranks(fitness))


def test_nonfinite_fitness_ranks_last_in_index_order_and_is_counted():
    fitness = np.array([np.nan, 1.0, -np.inf, 0.0, np.inf, 2.0])
    ranks, nonfinite = centered_ranks(fitness)
    assert nonfinite == 3
    np.testing.assert_array_equal(ranks * 5 + 0.5 * 5, [0, 4, 1, 3, 2, 5])

    es = OpenES(seed=2, settings=ESSettings(popsize=6))
    state, counted = es.tell(es.init(3), fitness)
    assert counted == 3 and np.all(np.isfinite(state.mean))


def test_candidates_rebuild_alone_and_mirror():
    es = OpenES(seed=5, settings=ESSettings(popsize=10))
    state = es.tell(es.init(4, init_std=0.1), np.arange(10.0)).state
    solutions = es.ask(state)
    for i in range(es.popsize):
        rebuilt = candidate(state.mean, state.sigma, es.seed, state.generation, i, es.popsize)
        np.testing.assert_array_equal(rebuilt, solutions[i])
    np.testing.assert_array_equal(perturbation(5, 1, 7, 10, 4), -perturbation(5, 1, 2, 10, 4))
    with pytest.raises(IndexError):
        perturbation(5, 1, 10, 10, 4)


def test_initial_means():
    es = OpenES(seed=9)
    np.testing.assert_array_equal(es.init(5).mean, np.zeros(5))
    expected = seeding.rng(9, Purpose.INIT, 0).normal(0.0, 0.1, 5)
    np.testing.assert_array_equal(es.init(5, init_std=0.1).mean, expected)
    np.testing.assert_array_equal(es.init(mean=[1, 2]).mean, [1.0, 2.0])
    with pytest.raises(ValueError):
        es.init(3, mean=[1, 2])
    with pytest.raises(ValueError):
        OpenES(seed=0, settings=ESSettings(popsize=7))


def test_converges_on_sphere():
    decays = dict(learning_rate_decay=0.99, sigma_decay=0.99)
    settings = ESSettings(popsize=40, learning_rate=0.05, **decays)
    es = OpenES(seed=1, settings=settings)
    state = es.init(10)
    for _ in range(300):
        state = es.tell(state, sphere(es.ask(state))).state
    assert np.max(np.abs(state.mean - 1.0)) < 0.03


def test_converges_on_rastrigin_from_a_distant_start():
    def rastrigin(x):
        return -(10 * x.shape[-1] + np.sum(x**2 - 10 * np.cos(2 * np.pi * x), axis=-1))

    # A wide σ smooths the local optima away; its decay then settles into the global basin.
    settings = ESSettings(popsize=100, sigma_init=1.5, sigma_decay=0.99, learning_rate_decay=0.995)
    es = OpenES(seed=3, settings=settings)
    state = es.init(mean=np.full(4, 2.5))
    for _ in range(400):
        state = es.tell(state, rastrigin(es.ask(state))).state
    assert np.max(np.abs(state.mean)) < 0.05 and rastrigin(state.mean) > -0.1


def evolve(es: OpenES, state: ESState, generations: int) -> ESState:
    for _ in range(generations):
        solutions = es.ask(state)
        noise = seeding.rng(1, Purpose.EPISODE, state.generation).normal(size=es.popsize)
        state = es.tell(state, sphere(solutions) + noise).state
    return state


def test_resume_from_bytes_is_bit_identical():
    es = OpenES(seed=4, settings=ESSettings(popsize=12, **FAST_DECAYS))
    straight = evolve(es, es.init(6, init_std=0.1), 6)
    halfway = evolve(es, es.init(6, init_std=0.1), 3)
    resumed = evolve(es, ESState.from_bytes(halfway.to_bytes()), 3)
    assert resumed.to_bytes() == straight.to_bytes()


def test_state_bytes_reject_other_data():
    data = OpenES(seed=0).init(3).to_bytes()
    with pytest.raises(ValueError):
        ESState.from_bytes(b"XXXX" + data[4:])
    with pytest.raises(ValueError):
        ESState.from_bytes(data[:-8])


def test_resize_keeps_schedule_and_restarts_adam():
    es = OpenES(seed=6, settings=ESSettings(popsize=10, **FAST_DECAYS))
    state = evolve(es, es.init(8), 3)
    new_mean = np.arange(3.0)

    resized = es.resize(state, new_mean)
    np.testing.assert_array_equal(resized.mean, new_mean)
    assert (resized.sigma, resized.learning_rate) == (state.sigma, state.learning_rate)
    assert resized.generation == state.generation and resized.t == 0
    assert not resized.m.any() and not resized.v.any() and resized.m.shape == (3,)
    # A restarted Adam's first step moves every coordinate by almost exactly lr.
    after = es.tell(resized, np.arange(10.0)).state
    np.testing.assert_allclose(np.abs(after.mean - new_mean), state.learning_rate, rtol=1e-4)

    fresh = es.resize(state, new_mean, fresh=True)
    assert (fresh.sigma, fresh.learning_rate) == (es.settings.sigma_init, es.settings.learning_rate)
    assert fresh.generation == state.generation and fresh.t == 0


FAULTS_SCRIPT = """
import resource
import numpy as np
from antmorph.evolution.es import ESSettings, OpenES
from antmorph.evolution.generation import evaluate_generation
from antmorph.exec import SerialExecutor

class First:  # an evaluator problem whose episode costs nothing: only the rebuild is measured
    key = "first-parameter"
    def build(self):
        class Outcome:
            def __init__(self, fitness): self.fitness, self.steps = fitness, 1
        return lambda params, seed: Outcome(float(params[0]))

def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt

es = OpenES(seed=0, settings=ESSettings(popsize=200))
state = es.init(32768, init_std=0.1)
fitness = np.random.default_rng(0).normal(size=es.popsize)
executor = SerialExecutor()
es.tell(state, fitness), es.ask(state), evaluate_generation(executor, es, state, First())
counts = []
for step in (lambda: es.tell(state, fitness), lambda: es.ask(state),
             lambda: evaluate_generation(executor, es, state, First())):
    before = faults()
    step()
    counts.append(faults() - before)
print(*counts)
"""


@pytest.mark.e2e
def test_tell_ask_and_the_workers_draw_rows_into_one_buffer_not_a_fresh_array_each():
    """A fresh row per pair (or per candidate) is an mmap and fresh page faults whenever rows sit
    above glibc's mmap threshold, which made the master's ``tell`` 1.8 times slower. Here every
    large allocation is an mmap (``MALLOC_MMAP_THRESHOLD_``), so page faults count the rows that
    were allocated: a few arrays' worth, not two rows per pair (100 here) or three per candidate
    (200)."""
    env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "65536"}
    result = subprocess.run(
        [sys.executable, "-c", FAULTS_SCRIPT], capture_output=True, text=True, env=env, check=True
    )
    told, asked, workers = map(int, result.stdout.split())
    row = 32768 * 8 // resource.getpagesize()  # pages of one row
    assert told < 30 * row, told  # the gradient, its buffer, Adam's arrays
    assert asked < 1.5 * 200 * row, asked  # the (pop × n) result itself
    assert workers < 10 * row, workers  # the worker's buffer and the payload


def test_rows_drawn_into_a_buffer_are_the_rows_drawn_alone():
    es = OpenES(seed=7, settings=ESSettings(popsize=8))
    state = es.tell(es.init(5, init_std=0.1), np.arange(8.0)).state
    buffer = np.full(5, np.nan)
    for i in range(es.popsize):
        alone = perturbation(es.seed, state.generation, i, es.popsize, 5)
        assert perturbation(es.seed, state.generation, i, es.popsize, 5, out=buffer) is buffer
        np.testing.assert_array_equal(buffer, alone)
        args = state.mean, state.sigma, es.seed, state.generation, i, es.popsize
        expected = state.mean + state.sigma * alone
        np.testing.assert_array_equal(candidate(*args, out=buffer), expected)
