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
from antmorph.env.morphology import PORT_VERSION, Morphology
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import FITNESS_TERMS, Episode, Outcome
from antmorph.evolution.es import ESState
from antmorph.evolution.evaluation import PAPER_STEPS, episode_seed, task_for
from antmorph.evolution.loop import spec_at
from antmorph.policies import PolicySpec
from antmorph.store import Checkpoint, EvaluationBatch, RunStore


@dataclass(frozen=True, eq=False)
class StoredPolicy:
    """A run's ES mean at one checkpoint, with what ``evaluate`` runs it with."""

    run_name: str
    run_seed: int
    generation: int
    spec: PolicySpec
    params: np.ndarray
    max_steps: int
    port_version: int = PORT_VERSION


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


def load_policy(
    store: RunStore, run_ref: int | str, generation: int | None = None, steps: int | None = None
) -> StoredPolicy:
    """The ES mean ``evaluate`` would score: last checkpoint, or a kept one of ``generation``.

    Episodes last ``steps`` control steps, by default the paper protocol's 1,000, as
    ``evaluate`` plays them (not the run's training length: a score is comparable with a
    stored one only for the same length)."""
    run = store.get_run(run_ref)
    if generation is None:
        checkpoint = store.latest_checkpoint(run.id)
        if checkpoint is None:
            raise ValueError(f"run {run.name!r} has no finished generation to render")
    else:
        checkpoint = checkpoint_at(store, run.id, generation)
    config = RunConfig.from_dict(run.config)
    if steps is not None and steps < 1:
        raise ValueError(f"--steps must be at least 1, got {steps}")
    return StoredPolicy(
        run_name=run.name,
        run_seed=run.seed,
        generation=checkpoint.generation,
        spec=spec_at(config, run.seed, checkpoint),
        params=ESState.from_bytes(checkpoint.state).mean,
        max_steps=steps or PAPER_STEPS,
        port_version=config.port_version,
    )


def checkpoint_at(store: RunStore, run_id: int, generation: int) -> Checkpoint:
    """The checkpoint kept after ``generation`` (numbered from 0, as stored and as every
    command prints it): one of the run's own, or for a branch, the post-merge checkpoint it
    started from."""
    kept = store.kept_checkpoints(run_id)
    if generation in kept:
        return kept[generation]
    start = store.latest_checkpoint(run_id)
    if start is not None and start.generation == generation and start.run_id != run_id:
        return start
    listed = ", ".join(map(str, kept_generations(store, run_id))) or "none"
    raise ValueError(
        f"run {run_id} kept no checkpoint of generation {generation}; kept generations: {listed}"
        f"{_numbering_hint(store, run_id, generation)}"
    )


def kept_generations(store: RunStore, run_id: int) -> list[int]:
    """The generations whose checkpoint ``--generation`` can take: the run's kept ones and, for
    a branch, the parent's post-merge checkpoint it started from."""
    kept = set(store.kept_checkpoints(run_id))
    start = store.latest_checkpoint(run_id)
    if start is not None and start.run_id != run_id:
        kept.add(start.generation)
    return sorted(kept)


def _numbering_hint(store: RunStore, run_id: int, generation: int) -> str:
    """Where the number asked for is past the run's last generation, say how they count."""
    curves = store.generations(run_id)
    if not curves.generation.size or generation <= int(curves.generation[-1]):
        return ""
    return (f" (generations are numbered from 0: this run's last is "
            f"{int(curves.generation[-1])})")  # fmt: skip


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
                tuple(episode.ankles) == recording.morphology.ankles
                and episode.task == recording.task
                and episode.episode == recording.episode
            ):
                return episode.score
    return None


def record(policy: StoredPolicy, morphology: Morphology, episode: int = 0) -> Recording:
    """Evaluation episode ``episode`` of the policy on a body, exactly as ``evaluate`` runs it."""
    if episode < 0:
        raise ValueError(f"the episode index must be 0 or more, got {episode}")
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
        morphology, task, episode, seed, policy.max_steps,
        np.array(qpos), np.array(totals), outcome,
    )  # fmt: skip


def frame_steps(steps: int, every: int) -> np.ndarray:
    """Indices of the steps drawn: every ``every``-th from the first, and always the last."""
    if every < 1:
        raise ValueError(f"--every must be at least 1, got {every}")
    chosen = np.arange(0, steps, every)
    return chosen if chosen[-1] == steps - 1 else np.append(chosen, steps - 1)
