"""Scores of a run's ES mean on the standard body and the 30 novel ones, in parallel.

On the standard body the score is the training reward (the paper's "original score"); on a
novel body it is progress only (distance walked in +x), so that staying alive earns nothing.
Episode ``e`` on morphology ``m`` draws from ``(seed, EVALUATION, crc32(m.name), e)``: the same
episodes whatever subset of bodies is asked for and however many workers run them.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from antmorph import seeding
from antmorph.es import ESState
from antmorph.exec import Executor
from antmorph.experiment import spec_at
from antmorph.morphology import Morphology, novel, standard
from antmorph.policies import PolicySpec
from antmorph.presets import RunConfig
from antmorph.rollout import Episode
from antmorph.seeding import Purpose
from antmorph.store import EvaluationEpisode, RunStore


def default_morphologies() -> list[Morphology]:
    """The standard body first, then the paper's 30 variants."""
    return [standard(), *novel()]


def task_for(morphology: Morphology) -> str:
    return "walk" if morphology.ankles == standard().ankles else "distance"


@dataclass(frozen=True)
class EvaluationItem:
    morphology: Morphology
    episode: int
    seed: int


@dataclass(frozen=True, eq=False)
class EvaluationProblem:
    """Worker side: one Episode per body, built on first use and kept."""

    policy_spec: PolicySpec
    max_steps: int
    key: str

    def build(self):
        episodes: dict[Morphology, Episode] = {}

        def evaluate(params: np.ndarray, item: EvaluationItem) -> EvaluationEpisode:
            body = item.morphology
            if body not in episodes:
                episodes[body] = Episode(self.policy_spec, body, task_for(body), self.max_steps)
            outcome = episodes[body].run(params, item.seed, training=False)
            return EvaluationEpisode(
                body.name, body.ankles, item.episode, outcome.fitness, *outcome.terms,
                steps=outcome.steps,
            )  # fmt: skip

        return evaluate


def evaluate_run(
    store: RunStore,
    run_ref: int | str,
    executor: Executor,
    *,
    episodes: int = 100,
    morphologies: Sequence[Morphology] | None = None,
    max_steps: int | None = None,
) -> tuple[int, list[EvaluationEpisode]]:
    """Evaluate the ES mean of the run's last checkpoint and store it; (batch id, episodes)."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    run = store.get_run(run_ref)
    checkpoint = store.latest_checkpoint(run.id)
    if checkpoint is None:
        raise ValueError(f"run {run.name!r} has no finished generation to evaluate")
    config = RunConfig.from_dict(run.config)
    spec = spec_at(config, run.seed, checkpoint)
    mean = ESState.from_bytes(checkpoint.state).mean
    steps = max_steps or config.episode_steps
    items = [
        EvaluationItem(body, e, episode_seed(run.seed, body, e))
        for body in (morphologies or default_morphologies())
        for e in range(episodes)
    ]
    problem = EvaluationProblem(spec, steps, key=f"evaluate[{run.id}:{checkpoint.generation}]")
    results = executor.map(problem, mean, items)
    batch = store.record_evaluation(run.id, checkpoint.generation, results)
    return batch, results


def episode_seed(run_seed: int, morphology: Morphology, episode: int) -> int:
    """The seed of evaluation episode ``episode`` on ``morphology`` for a run."""
    return seeding.derive_seed(run_seed, Purpose.EVALUATION, _key(morphology), episode)


def _key(morphology: Morphology) -> int:
    return zlib.crc32(repr(morphology.ankles).encode())
