"""One ES generation on any executor, whatever the optimizer: candidates out, fitness back.

An episode problem plugs in by convention: a :class:`~antmorph.exec.base.Problem` whose
``build()`` returns ``evaluate(params, seed) -> Scored`` (``Scored`` has ``.fitness`` and
``.steps``). The optimizer says how its candidates travel
(:meth:`~antmorph.evolution.optimizer.Optimizer.travel`), one of two ways:

- :class:`~antmorph.evolution.optimizer.Seeded` (OpenES): :class:`GenerationProblem` is a
  problem over candidate indices; for index ``i`` a worker rebuilds the candidate from the
  payload (OpenES's: mean, σ, root seed, generation) and runs the episode with seed
  ``derive_seed(root, EPISODE, generation, i)``. Only the payload travels, once per chunk; the
  (pop × n) candidate matrix never exists. Each worker rebuilds its candidates into one buffer
  (a fresh 491 kB array per candidate would be an mmap or a heap trim with fresh page faults, as
  it was in the ES update), so ``evaluate`` must copy what it keeps of ``params``: the next
  candidate overwrites them.
- :class:`~antmorph.evolution.optimizer.Rows` (CMA-ES, whose candidates depend on its
  covariance matrix, not on a seed alone): the master samples them and
  :class:`CandidatesProblem` ships each row once, with the chunk it is in, to the worker that
  evaluates it; the episode seeds are the same, ``derive_seed(root, EPISODE, generation, i)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from antmorph.evolution import seeding
from antmorph.evolution.es import GenerationPayload  # noqa: F401  (OpenES's, also named here)
from antmorph.evolution.optimizer import Optimizer, Rows, Seeded, State
from antmorph.evolution.seeding import Purpose
from antmorph.exec.base import Executor


class Scored(Protocol):
    """What an evaluator returns: an episode's :class:`~antmorph.evolution.episode.Outcome`,
    or anything else with these two fields (the test toys)."""

    @property
    def fitness(self) -> float: ...
    @property
    def steps(self) -> int: ...  # environment steps taken


Evaluate = Callable[[np.ndarray, int], Scored]  # evaluate(params, episode_seed); params reused


class EvaluatorProblem(Protocol):
    """A :class:`~antmorph.exec.base.Problem` whose built function is an evaluator."""

    @property
    def key(self) -> str: ...

    def build(self) -> Evaluate: ...


@dataclass(frozen=True)
class GenerationProblem:
    """Candidate index → (fitness, steps), for an evaluator problem; the payload is a
    :class:`~antmorph.evolution.optimizer.Seeded` (OpenES's :class:`GenerationPayload`)."""

    evaluator: EvaluatorProblem

    @property
    def key(self) -> str:
        return f"generation[{self.evaluator.key}]"

    def build(self) -> Callable[[Seeded, int], tuple[float, int]]:
        return _CandidateEvaluator(self.evaluator.build())


class _CandidateEvaluator:
    """A worker's evaluator over candidate indices, with the buffer its candidates are built in."""

    def __init__(self, evaluate: Evaluate) -> None:
        self.evaluate = evaluate
        self.params = np.empty(0)

    def __call__(self, payload: Seeded, index: int) -> tuple[float, int]:
        p = payload
        if self.params.shape != (p.n_params,):
            self.params = np.empty(p.n_params, dtype=np.float64)
        params = p.candidate(index, self.params)
        episode_seed = seeding.derive_seed(p.seed, Purpose.EPISODE, p.generation, index)
        outcome = self.evaluate(params, episode_seed)
        return float(outcome.fitness), int(outcome.steps)


@dataclass(frozen=True)
class CandidatesProblem:
    """(index, parameters) → (fitness, steps), for an evaluator problem; the payload is (root
    seed, generation)."""

    evaluator: EvaluatorProblem

    @property
    def key(self) -> str:
        return f"candidates[{self.evaluator.key}]"

    def build(self) -> Callable[[tuple[int, int], tuple[int, np.ndarray]], tuple[float, int]]:
        return _GivenEvaluator(self.evaluator.build())


class _GivenEvaluator:
    """A worker's evaluator over candidates that arrive whole."""

    def __init__(self, evaluate: Evaluate) -> None:
        self.evaluate = evaluate

    def __call__(self, payload: tuple[int, int], item: tuple[int, np.ndarray]) -> tuple[float, int]:
        (seed, generation), (index, params) = payload, item
        episode_seed = seeding.derive_seed(seed, Purpose.EPISODE, generation, index)
        outcome = self.evaluate(params, episode_seed)
        return float(outcome.fitness), int(outcome.steps)


class Evaluated(NamedTuple):
    fitness: np.ndarray  # (popsize,) float64, by candidate index
    steps: np.ndarray  # (popsize,) int64


class Generation(NamedTuple):
    state: State  # after the update
    fitness: np.ndarray
    steps: np.ndarray
    nonfinite: int  # candidates whose fitness was NaN or ±inf (ranked last)


def evaluate_generation(
    executor: Executor, es: Optimizer, state: State, evaluator: EvaluatorProblem
) -> Evaluated:
    """Fitness and steps of every candidate of ``state``'s generation, in index order."""
    travel = es.travel(state)
    if isinstance(travel, Rows):
        items = list(enumerate(travel.rows))
        payload = (travel.seed, travel.generation)
        results = executor.map(CandidatesProblem(evaluator), payload, items)
    else:
        results = executor.map(GenerationProblem(evaluator), travel, range(travel.popsize))
    fitness, steps = zip(*results)
    return Evaluated(np.array(fitness, dtype=float), np.array(steps, dtype=np.int64))


def run_generation(
    executor: Executor, es: Optimizer, state: State, evaluator: EvaluatorProblem
) -> Generation:
    """Evaluate the generation, then update the ES."""
    fitness, steps = evaluate_generation(executor, es, state, evaluator)
    told = es.tell(state, fitness)
    return Generation(told.state, fitness, steps, told.nonfinite)
