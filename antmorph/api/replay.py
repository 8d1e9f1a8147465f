"""``db.replay(run, body=..., episode=...)``: one evaluation episode of a run played again, with
what it did step by step.

An episode is named as ``antmorph evaluate`` stores it: the run (its seed and the ES mean of a
checkpoint), the body (whose task follows from it: the training reward on the standard body,
distance on any other), the episode length and the episode's index. Its seed is
:func:`~antmorph.evolution.evaluation.episode_seed` of these, and it is played by the same
:class:`~antmorph.evolution.episode.Episode` that ``evaluate`` plays, so a replay of a stored
episode scores what was stored, to the last bit (``Replay.matches``).

The same seed replays it in Gymnasium: ``gymnasium.make(antmorph.ENV_ID, **r.env_kwargs)``,
``env.reset(seed=r.seed)`` and ``policy.reset(r.seed)`` (docs/api.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from antmorph.api.policies import resolve_policy
from antmorph.env import CONTROL_TIMESTEP, MAX_STEPS, REWARD_TERMS
from antmorph.env.morphology import Morphology, by_name
from antmorph.errors import ConfigError
from antmorph.evolution import external
from antmorph.evolution.checkpoints import stored_policy
from antmorph.evolution.episode import Episode, Outcome
from antmorph.evolution.evaluation import EXTERNAL_GENERATION, episode_seed, task_for
from antmorph.policies import PolicySpec
from antmorph.store import EvaluationBatch, RunInfo, RunStore
from antmorph.text import plural

FRAME_SIZE = (640, 480)
"""Width, height of ``Replay.frames``: ``antmorph render``'s tile."""


@dataclass(frozen=True, eq=False)
class Replay:
    """One episode played again: what it scored, what it did, and what ``evaluate`` stored."""

    run: str
    run_id: int
    body: str
    task: str
    """``walk`` (every AntBullet term: the training reward) or ``distance`` (progress only)."""
    episode: int
    seed: int
    """The episode seed: ``env.reset(seed=...)`` and ``policy.reset(...)`` replay it."""
    generation: int
    """The checkpoint whose ES mean played (an external policy's: 0)."""
    max_steps: int
    port_version: int
    score: float
    steps: int
    distance: float
    """Metres walked towards +x (the summed progress term times the control step)."""
    terms: dict[str, float] = field(repr=False)
    """Each AntBullet reward term summed over the episode (``antmorph.env.REWARD_TERMS``)."""
    stored: float | None
    """The score ``evaluate`` stored for this episode; None where it never played it."""
    qpos: np.ndarray = field(repr=False)
    """(steps, 15): the joint positions after every control step (torso x, y, z first)."""
    morphology: Morphology = field(repr=False)

    @property
    def matches(self) -> bool:
        """Whether the replay scored exactly what was stored (False when nothing was)."""
        return self.stored is not None and self.score == self.stored

    @property
    def trajectory(self) -> np.ndarray:
        """(steps, 3): the torso's x, y, z in metres after every control step."""
        return self.qpos[:, :3].copy()

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The arguments of ``gymnasium.make(antmorph.ENV_ID, ...)`` for this episode's body,
        task, port and length; reset it with ``seed=self.seed``."""
        return {
            "morphology": self.body,
            "port_version": self.port_version,
            "task": self.task,
            "max_episode_steps": self.max_steps,
        }

    def frames(self, every: int = 1, size: tuple[int, int] = FRAME_SIZE) -> np.ndarray:
        """(frames, height, width, 3) uint8: every ``every``-th step (and the last) seen from
        the side by ``antmorph render``'s tracking camera. Needs an OpenGL back end (EGL or
        OSMesa: docs/render.md); the replay itself does not."""
        from antmorph.render.offscreen import Offscreen
        from antmorph.render.recording import frame_steps
        from antmorph.render.scene import tracking_camera, visual_model

        width, height = (int(n) for n in size)
        with Offscreen(visual_model(self.morphology), width, height) as screen:
            camera = tracking_camera(screen.model)
            chosen = frame_steps(self.steps, every)
            return np.stack([screen.render(self.qpos[step], camera) for step in chosen])


def replay(
    store: RunStore,
    run: RunInfo,
    body: str | Morphology = "standard",
    episode: int = 0,
    *,
    steps: int | None = None,
    generation: int | None = None,
    policy: Any = None,
) -> Replay:
    """Episode ``episode`` of ``run`` on ``body`` (inside a reading of ``store``): the stored
    one of that body and index, or, where the run has it at several lengths or checkpoints,
    the one ``steps`` and ``generation`` choose; an episode never stored plays at ``steps``
    (1,000 by default) from the last checkpoint, with ``stored`` None. ``policy``: the policy
    an external run's scores are of (a baseline's is built in)."""
    morphology = _body(body)
    if isinstance(episode, bool) or not isinstance(episode, (int, np.integer)) or episode < 0:
        raise ConfigError(f"episode must be an index from 0, got {episode!r}")
    episode, task = int(episode), task_for(morphology)
    found = _stored(store.evaluations(run.id), morphology, task, episode, steps, generation)
    if len(found) > 1:
        listed = "; ".join(f"steps={s}, generation={g}" for g, s in sorted(found))
        raise ConfigError(
            f"run {run.id} ({run.name}) stored episode {episode} on {morphology.name} "
            f"{plural(len(found), 'time')}: choose one with {listed}"
        )
    if found:
        (generation, steps), stored = next(iter(found.items()))
    else:
        stored = None
    seed = episode_seed(run.seed, morphology, episode)
    if external.is_external(run.config):
        spec, params, network = external.PLACEHOLDER_SPEC, None, _network(run, policy)
        generation, port = EXTERNAL_GENERATION, external.port_of(run.config)
        steps = steps or MAX_STEPS
    else:
        if policy is not None:
            raise ConfigError(
                f"run {run.id} ({run.name}) is antmorph's: it plays its own checkpoint "
                "(policy= is for a policy from elsewhere's scores)"
            )
        latest = store.latest_checkpoint(run.id)
        chosen = None if latest is not None and latest.generation == generation else generation
        kept = stored_policy(store, run.id, chosen, steps)
        spec, params, network = kept.spec, kept.params, None
        generation, port, steps = kept.generation, kept.port_version, kept.max_steps
    outcome, qpos = _play(spec, params, morphology, task, seed, steps, port, network)
    return Replay(
        run.name,
        run.id,
        morphology.name,
        task,
        episode,
        seed,
        generation,
        steps,
        port,
        outcome.fitness,
        outcome.steps,
        outcome.terms[1] * CONTROL_TIMESTEP,
        dict(zip(REWARD_TERMS, outcome.terms)),
        stored,
        qpos,
        morphology,
    )


def _body(body: str | Morphology) -> Morphology:
    if isinstance(body, Morphology):
        return body
    if isinstance(body, str):
        return by_name(body)
    raise TypeError(f"body must be a body name or a Morphology, got {body!r}")


def _stored(
    batches: Sequence[EvaluationBatch],
    morphology: Morphology,
    task: str,
    episode: int,
    steps: int | None,
    generation: int | None,
) -> dict[tuple[int, int | None], float]:
    """(generation, episode length) → the stored score of this body, task and index, for every
    checkpoint and length the run stored it under that ``steps`` and ``generation`` allow."""
    found: dict[tuple[int, int | None], float] = {}
    for batch in batches:
        if (steps is not None and batch.max_steps != steps) or (
            generation is not None and batch.generation != generation
        ):
            continue
        for stored in batch.episodes:
            if (stored.body_key, stored.task, stored.episode) == (morphology.key, task, episode):
                found.setdefault((batch.generation, batch.max_steps), stored.score)
    return found


def _network(run: RunInfo, policy: Any) -> external.ExternalNetwork:
    """The external run's policy behind the network interface: ``policy`` (checked against the
    stored content hash where there is one), or the built-in baseline the run is of."""
    identity = run.config[external.EXTERNAL]
    if policy is None and external.is_baseline(run.config):
        policy = identity
    if policy is None:
        raise ConfigError(
            f"run {run.id} ({run.name}) holds the scores of a policy from elsewhere "
            f"({external.external_name(run.config)}): pass it as policy= to replay them"
        )
    resolved = resolve_policy(policy, external.external_name(run.config))
    if identity.startswith("sha256:") and resolved.identity != identity:
        raise ConfigError(
            f"run {run.id} ({run.name}) holds the scores of policy {identity[:15]}…, not of "
            f"{resolved.identity[:15]}… ({resolved.source})"
        )
    return external.ExternalNetwork(resolved.target)


def _play(
    spec: PolicySpec,
    params: np.ndarray | None,
    morphology: Morphology,
    task: str,
    seed: int,
    steps: int,
    port: int,
    network: external.ExternalNetwork | None,
) -> tuple[Outcome, np.ndarray]:
    """The episode as ``EvaluationProblem.build`` plays it, observed after every step."""
    runner = Episode(spec, morphology, task, steps, port_version=port)
    if network is not None:
        runner.policy = network
        network.begin(seed)
    qpos: list[np.ndarray] = []
    outcome = runner.run(
        np.empty(0) if params is None else params,  # None: the network carries its own
        seed,
        training=False,
        on_step=lambda loop, _totals: qpos.append(loop.physics.data.qpos.copy()),
    )
    return outcome, np.array(qpos)
