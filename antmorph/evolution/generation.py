"""One ES generation on any executor: workers rebuild their candidates from seeds.

An episode problem plugs in by convention: a :class:`~antmorph.exec.base.Problem` whose
``build()`` returns ``evaluate(params, seed) -> Scored`` (``Scored`` has ``.fitness`` and
``.steps``). :class:`GenerationProblem` turns it into a problem over candidate indices: for index
``i`` a worker rebuilds the candidate from (mean, σ, root seed, generation, i) and runs the
episode with seed ``derive_seed(root, EPISODE, generation, i)``. Only the mean and four numbers
travel, once per chunk; the (pop × n) candidate matrix never exists. Each worker rebuilds its
candidates into one buffer (a fresh 491 kB array per candidate would be an mmap or a heap trim
with fresh page faults, as it was in the ES update), so ``evaluate`` must copy what it keeps of
``params``: the next candidate overwrites them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from antmorph.evolution import seeding
from antmorph.evolution.es import ESState, OpenES, candidate
from antmorph.evolution.seeding import Purpose
from antmorph.exec.base import Executor


class Scored(Protocol):
    """What an evaluator returns: an episode's :class:`~antmorph.evolution.episode.Outcome`,
    or anything else with these two fields (the test toys)."""

    fitness: float
    steps: int  # environment steps taken


Evaluate = Callable[[np.ndarray, int], Scored]  # evaluate(params, episode_seed); params reused


class EvaluatorProblem(Protocol):
    """A :class:`~antmorph.exec.base.Problem` whose built function is an evaluator."""

    @property
    def key(self) -> str: ...

    def build(self) -> Evaluate: ...


@dataclass(frozen=True)
class GenerationPayload:
    """What changes every generation; shipped once per chunk."""

    mean: np.ndarray
    sigma: float
    seed: int
    generation: int
    popsize: int


@dataclass(frozen=True)
class GenerationProblem:
    """Candidate index → (fitness, steps), for an evaluator problem."""

    evaluator: EvaluatorProblem

    @property
    def key(self) -> str:
        return f"generation[{self.evaluator.key}]"

    def build(self) -> Callable[[GenerationPayload, int], tuple[float, int]]:
        return _CandidateEvaluator(self.evaluator.build())


class _CandidateEvaluator:
    """A worker's evaluator over candidate indices, with the buffer its candidates are built in."""

    def __init__(self, evaluate: Evaluate) -> None:
        self.evaluate = evaluate
        self.params = np.empty(0)

    def __call__(self, payload: GenerationPayload, index: int) -> tuple[float, int]:
        p = payload
        if self.params.shape != p.mean.shape:
            self.params = np.empty_like(p.mean, dtype=np.float64)
        params = candidate(p.mean, p.sigma, p.seed, p.generation, index, p.popsize, self.params)
        episode_seed = seeding.derive_seed(p.seed, Purpose.EPISODE, p.generation, index)
        outcome = self.evaluate(params, episode_seed)
        return float(outcome.fitness), int(outcome.steps)


class Evaluated(NamedTuple):
    fitness: np.ndarray  # (popsize,) float64, by candidate index
    steps: np.ndarray  # (popsize,) int64


class Generation(NamedTuple):
    state: ESState  # after the update
    fitness: np.ndarray
    steps: np.ndarray
    nonfinite: int  # candidates whose fitness was NaN or ±inf (ranked last)


def evaluate_generation(
    executor: Executor, es: OpenES, state: ESState, evaluator: EvaluatorProblem
) -> Evaluated:
    """Fitness and steps of every candidate of ``state``'s generation, in index order."""
    payload = GenerationPayload(state.mean, state.sigma, es.seed, state.generation, es.popsize)
    results = executor.map(GenerationProblem(evaluator), payload, range(es.popsize))
    fitness, steps = zip(*results)
    return Evaluated(np.array(fitness, dtype=float), np.array(steps, dtype=np.int64))


def run_generation(
    executor: Executor, es: OpenES, state: ESState, evaluator: EvaluatorProblem
) -> Generation:
    """Evaluate the generation, then update the ES."""
    fitness, steps = evaluate_generation(executor, es, state, evaluator)
    told = es.tell(state, fitness)
    return Generation(told.state, fitness, steps, told.nonfinite)
