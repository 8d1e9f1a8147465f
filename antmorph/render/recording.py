"""The episode to show: a run's stored policy, and one evaluation episode of it, recorded.

Nothing here renders. An episode is simulated once, by the same ``Episode.run`` that
``evaluate`` calls with the same seed, task and length, and only observed (``on_step`` copies
the joint positions and the summed reward terms); frames are drawn from the recording
afterwards. So the score printed under a video is evaluate's score of that episode, and
simulation cost and rendering cost stay apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from antmorph.env import CONTROL_TIMESTEP
from antmorph.env.morphology import Morphology
from antmorph.errors import ConfigError, option
from antmorph.evolution.checkpoints import StoredPolicy
from antmorph.evolution.episode import FITNESS_TERMS, Episode, Outcome
from antmorph.evolution.evaluation import episode_seed, task_for
from antmorph.store import EvaluationBatch


@dataclass(frozen=True, eq=False)
class Recording:
    """One episode, step by step: the state after every control step and the terms so far."""

    morphology: Morphology
    task: str
    episode: int
    seed: int
    max_steps: int
    qpos: np.ndarray
    """(steps, nq): joint positions after each control step."""
    totals: np.ndarray
    """(steps, reward terms): the terms summed up to and including each step."""
    outcome: Outcome

    @property
    def steps(self) -> int:
        return len(self.qpos)

    @property
    def score(self) -> np.ndarray:
        """The task's fitness so far after each step; the last entry is the episode's score."""
        return self.totals[:, FITNESS_TERMS[self.task]].sum(axis=1)

    @property
    def distance(self) -> np.ndarray:
        """Metres walked towards +x after each step (progress x control step)."""
        return self.totals[:, 1] * CONTROL_TIMESTEP


def stored_score(
    batches: Sequence[EvaluationBatch], policy: StoredPolicy, recording: Recording
) -> float | None:
    """The score ``evaluate`` stored for the recorded episode (same ES mean, episode length,
    body, task and index) in a run's ``batches``, or ``None`` where it has not evaluated it."""
    for batch in batches:
        if batch.generation != policy.generation or batch.max_steps != policy.max_steps:
            continue
        for episode in batch.episodes:
            if (
                episode.body_key == recording.morphology.key
                and episode.task == recording.task
                and episode.episode == recording.episode
            ):
                return episode.score
    return None


def record(policy: StoredPolicy, morphology: Morphology, episode: int = 0) -> Recording:
    """Evaluation episode ``episode`` of the policy on a body, exactly as ``evaluate`` runs it."""
    if episode < 0:
        raise ConfigError(f"the episode index must be 0 or more, got {episode}")
    task = task_for(morphology)
    seed = episode_seed(policy.run_seed, morphology, episode)
    runner = Episode(
        policy.spec, morphology, task, policy.max_steps, port_version=policy.port_version
    )
    qpos, totals = [], []

    def observe(loop, summed: np.ndarray) -> None:
        qpos.append(loop.physics.data.qpos.copy())
        totals.append(summed.copy())

    outcome = runner.run(policy.params, seed, training=False, on_step=observe)
    return Recording(
        morphology,
        task,
        episode,
        seed,
        policy.max_steps,
        np.array(qpos),
        np.array(totals),
        outcome,
    )


def frame_steps(steps: int, every: int) -> np.ndarray:
    """Indices of the steps drawn: every ``every``-th from the first, and always the last."""
    if every < 1:
        raise ConfigError(f"{option('every')} must be at least 1, got {every}")
    chosen = np.arange(0, steps, every)
    return chosen if chosen[-1] == steps - 1 else np.append(chosen, steps - 1)
