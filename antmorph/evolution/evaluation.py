"""Scores of a run's ES mean under a named evaluation protocol, in parallel and resumable.

A protocol is which bodies, how many episodes each and how long they last; the task follows from
the body. On the standard body the score is the training reward (the paper's "original score");
on any other body it is progress only (distance walked in +x), so that staying alive earns
nothing. ``paper`` is the paper's protocol: the standard body and the 30 novel ones, 100
episodes each, 1,000 steps; ``harsh`` goes beyond it: the standard body and 14 harsher ones
(shorter ankles still, other thighs, heavier legs, weaker motors, a lame leg; docs/bodies.md).

Episode ``e`` on body ``m`` draws from ``(run seed, EVALUATION, crc32(m.key), e)`` (the key is
the ankles, and for a body beyond the paper's its other parameters too): the same episodes
whatever protocol asks for them, whatever subset of bodies and however many workers run them.
Episodes are stored chunk by chunk, keyed by (ES mean, episode length, body, task, index), so an
evaluation stopped halfway continues where it stopped and equals one done at once.
"""

from __future__ import annotations

import hashlib
import json
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from antmorph.env.morphology import Morphology, harsh, novel, standard
from antmorph.evolution import external, seeding
from antmorph.evolution.checkpoints import decode
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import Episode
from antmorph.evolution.seeding import Purpose
from antmorph.exec import Executor
from antmorph.policies import PolicySpec
from antmorph.store import (
    Checkpoint,
    EvaluationEpisode,
    RunDeletedError,
    RunInfo,
    RunStatus,
    RunStore,
    UnknownRunError,
)
from antmorph.text import plural, shown

PAPER_EPISODES = 100
PAPER_STEPS = 1000
EXTERNAL_GENERATION = 0
"""The generation an external policy's episodes are stored under (it has no training)."""
CHUNK_EPISODES = 100
"""Episodes per commit: about 5 s of work on 2 cores at 1,000 steps; little lost to a kill."""


def default_morphologies() -> list[Morphology]:
    """The standard body first, then the paper's 30 variants."""
    return [standard(), *novel()]


_BODY_FIELDS = ("name", "ankles", "task")
"""What a stored protocol keeps of every body; any other field is a parameter beyond the ankles."""


def task_for(morphology: Morphology) -> str:
    """The training reward on the standard body, progress only on any other."""
    return "walk" if morphology.key == standard().key else "distance"


def is_novel(morphology: Morphology) -> bool:
    """Whether a body counts in Table 1's novel columns: an ankle shorter than the standard's
    (the paper's 30 bodies, and any custom body so reduced), or any parameter beyond the ankles
    changed (the harsher bodies). A body whose only change is a longer ankle never counted."""
    return morphology.reduction > 0 or bool(morphology.changes)


def harsh_morphologies() -> list[Morphology]:
    """The standard body first, then the 14 harsher ones (``morphology.HARSH_BODIES``)."""
    return [standard(), *harsh()]


@dataclass(frozen=True)
class EvaluationProtocol:
    """Bodies × episodes × steps; each body's task follows from the body (:func:`task_for`)."""

    name: str
    bodies: tuple[Morphology, ...]
    episodes: int
    max_steps: int

    def __post_init__(self) -> None:
        if not self.bodies:
            raise ValueError(f"evaluation protocol {self.name!r} names no body")
        if self.episodes < 1 or self.max_steps < 1:
            raise ValueError("an evaluation protocol needs at least one episode of one step")
        if len({body.key for body in self.bodies}) != len(self.bodies):
            raise ValueError(f"evaluation protocol {self.name!r} names a body twice")

    @property
    def definition(self) -> dict:
        """What the database keeps (and compares) under the protocol's name: per body its name,
        ankles and task, and a parameter beyond the ankles only where the body changes it, so
        that the definitions stored before those parameters existed read back unchanged."""
        return {
            "bodies": [
                {
                    "name": b.name,
                    "ankles": list(b.ankles),
                    **{parameter: list(values) for parameter, values in b.changes.items()},
                    "task": task_for(b),
                }
                for b in self.bodies
            ],
            "episodes": self.episodes,
            "max_steps": self.max_steps,
        }

    @classmethod
    def from_definition(cls, name: str, definition: dict) -> EvaluationProtocol:
        bodies = tuple(
            Morphology.from_stored(
                b["ankles"],
                b["name"],
                {key: value for key, value in b.items() if key not in _BODY_FIELDS},
                what=f"body of protocol {name!r}",
            )
            for b in definition["bodies"]
        )
        return cls(name, bodies, int(definition["episodes"]), int(definition["max_steps"]))

    @property
    def size(self) -> int:
        return len(self.bodies) * self.episodes

    def keys(self) -> set[tuple[tuple, str, int]]:
        """(body key, task, episode) of every episode the protocol needs."""
        return {(b.key, task_for(b), e) for b in self.bodies for e in range(self.episodes)}

    def describe(self) -> str:
        from antmorph.text import plural

        return " × ".join(
            plural(n, noun)
            for n, noun in (
                (len(self.bodies), "body"),
                (self.episodes, "episode"),
                (self.max_steps, "step"),
            )
        )

    def is_paper_shaped(self) -> bool:
        """The standard body and all 30 novel ones: Table 1's columns are the paper's."""
        return {b.key for b in self.bodies} == {b.key for b in default_morphologies()}

    def novel_bodies(self) -> tuple[Morphology, ...]:
        """The bodies Table 1's novel columns average over (:func:`is_novel`): for a protocol
        of the paper's shape its 30 novel bodies, for ``harsh`` its 14 harsher ones."""
        return tuple(body for body in self.bodies if is_novel(body))


PAPER = EvaluationProtocol("paper", tuple(default_morphologies()), PAPER_EPISODES, PAPER_STEPS)
QUICK = EvaluationProtocol("quick", tuple(default_morphologies()), 10, PAPER_STEPS)
HARSH = EvaluationProtocol("harsh", tuple(harsh_morphologies()), PAPER_EPISODES, PAPER_STEPS)
HARSH_QUICK = EvaluationProtocol("harsh-quick", tuple(harsh_morphologies()), 10, PAPER_STEPS)
BUILTIN_PROTOCOLS = {protocol.name: protocol for protocol in (PAPER, QUICK, HARSH, HARSH_QUICK)}
"""paper: the paper's protocol (3,100 episodes). quick: the same bodies, 10 episodes each.
harsh: the standard body and the 14 harsher bodies, 100 episodes each (1,500 episodes).
harsh-quick: the same bodies, 10 episodes each. Each name keeps its meaning for good: the
database refuses a name stored with another definition."""


def resolve_protocol(
    store: RunStore,
    name: str | None = None,
    *,
    bodies: Sequence[Morphology] | None = None,
    episodes: int | None = None,
    max_steps: int | None = None,
) -> EvaluationProtocol:
    """The protocol a command asks for: a built-in or stored name, or a new one from options.

    Options that change a known protocol need a new name; options without a name make a
    protocol named by its content (``custom-1a2b3c``), kept apart from the paper's columns.
    """
    known = {**{p.name: p for p in stored_protocols(store)}, **BUILTIN_PROTOCOLS}
    base = known.get(name or "paper")
    if base is None and bodies is None and episodes is None and max_steps is None:
        names = ", ".join(sorted(known))
        raise ValueError(
            f"unknown evaluation protocol {shown(name)}; known: {names} (or define one with "
            "--morphologies/--episodes/--episode-steps)"
        )
    template = base or PAPER
    protocol = EvaluationProtocol(
        name or "custom",
        tuple(bodies) if bodies is not None else template.bodies,
        episodes or template.episodes,
        max_steps or template.max_steps,
    )
    if base is not None and protocol.definition == base.definition:
        return base
    if name is None:
        for candidate in known.values():
            if candidate.definition == protocol.definition:
                return candidate
        digest = hashlib.sha256(json.dumps(protocol.definition, sort_keys=True).encode())
        return EvaluationProtocol(
            f"custom-{digest.hexdigest()[:6]}",
            protocol.bodies,
            protocol.episodes,
            protocol.max_steps,
        )
    if base is not None:
        raise ValueError(
            f"evaluation protocol {name!r} is {base.describe()}; to evaluate otherwise, "
            "give the new protocol its own name with --protocol NAME"
        )
    return protocol


def stored_protocols(store: RunStore) -> list[EvaluationProtocol]:
    return [EvaluationProtocol.from_definition(p.name, p.definition) for p in store.protocols()]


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
    port_version: int

    @classmethod
    def of(cls, spec: PolicySpec, max_steps: int, port_version: int) -> EvaluationProblem:
        """The problem with its worker-cache key made from its content (network, rules, length,
        port), so that no evaluator a worker built for another run, another database or a forced
        setting can stand in for this one (a run id is only unique within one database)."""
        digest = hashlib.sha256(
            repr(
                (spec.kind, spec.hidden, spec.n_rules, spec.input_noise, max_steps, port_version)
            ).encode()
        )
        if spec.assignment is not None:
            digest.update(np.ascontiguousarray(spec.assignment).tobytes())
        return cls(spec, max_steps, f"evaluate[{digest.hexdigest()[:16]}]", port_version)

    def build(self, network: object | None = None):
        """The worker-side evaluator ``evaluate(params, item) -> EvaluationEpisode``; with
        ``network`` (an :class:`~antmorph.evolution.external.ExternalNetwork`), its episodes
        play that network instead of the spec's (``params`` is then ignored)."""
        episodes: dict[Morphology, Episode] = {}

        def evaluate(params: np.ndarray, item: EvaluationItem) -> EvaluationEpisode:
            body = item.morphology
            if body not in episodes:
                episodes[body] = Episode(
                    self.policy_spec,
                    body,
                    task_for(body),
                    self.max_steps,
                    port_version=self.port_version,
                )
                if network is not None:
                    episodes[body].policy = network
            outcome = episodes[body].run(params, item.seed, training=False)
            return EvaluationEpisode(
                body.name,
                body.ankles,
                item.episode,
                outcome.fitness,
                *outcome.terms,
                steps=outcome.steps,
                task=task_for(body),
                body_parameters=body.parameters_text,
            )

        return evaluate


@dataclass(frozen=True)
class EvaluationResult:
    """What one `evaluate` left in the store for a run: every episode of the protocol so far."""

    run_id: int
    generation: int
    protocol: EvaluationProtocol
    added: int  # episodes this call computed
    episodes: tuple[EvaluationEpisode, ...]  # the protocol's episodes now stored
    checkpoint: Checkpoint | None = None  # the one whose ES mean was scored

    @property
    def complete(self) -> bool:
        return len(self.episodes) == self.protocol.size


Progress = Callable[[int, int], None]
"""Called with (episodes of the protocol stored, episodes it needs) after every commit."""


class EvaluationInterruptedError(Exception):
    """Ctrl-C during an evaluation: every committed chunk is kept; the same call continues."""

    def __init__(self, run: RunInfo, protocol: EvaluationProtocol, stored: int) -> None:
        super().__init__(
            f"evaluation of run {run.id} interrupted; {stored:,} of "
            f"{plural(protocol.size, 'episode')} of protocol {protocol.name} stored"
        )
        self.run, self.protocol, self.stored = run, protocol, stored


def is_training(run: RunInfo) -> bool:
    """RUNNING with a live holder: its last checkpoint moves on with every generation."""
    return run.status is RunStatus.RUNNING and not run.is_stale


def _stays(run: RunInfo, checkpoint: Checkpoint) -> bool:
    """Whether a checkpoint is kept for good: one after a merge or after every
    ``checkpoint_every``-th generation, or a branch's starting point (its parent's, after a
    merge). The run's rolling latest is not: its next commit replaces it."""
    config = RunConfig.from_dict(run.config)
    done = checkpoint.generation + 1
    return (
        checkpoint.run_id != run.id
        or done % config.checkpoint_every == 0
        or (done in config.merge_at)
    )


def scored_checkpoint(store: RunStore, run: RunInfo, generation: int | None) -> Checkpoint:
    """The checkpoint whose ES mean `evaluate` scores: the last one, or the one kept after
    ``generation``. A run still training is refused without ``generation`` (its last checkpoint
    is a moving target: episodes of one generation, then a summary of the next), and is scored
    only at a checkpoint kept for good with it."""
    external.refuse(run, "evaluate")
    training = is_training(run)
    if generation is None and not training:
        checkpoint = store.latest_checkpoint(run.id)
        if checkpoint is None:
            raise ValueError(f"run {run.name!r} has no finished generation to evaluate")
        return checkpoint
    kept = store.kept_checkpoints(run.id)
    start = store.latest_checkpoint(run.id)
    if start is not None and start.run_id != run.id:  # a branch with no generation of its own
        kept[start.generation] = start
    if training:
        kept = {g: checkpoint for g, checkpoint in kept.items() if _stays(run, checkpoint)}
    if generation is None:
        raise ValueError(_still_training(run, sorted(kept)))
    if generation not in kept:
        listed = ", ".join(map(str, sorted(kept))) or "none"
        still = " (it is still training: the latest is not kept for good)" if training else ""
        raise ValueError(
            f"run {run.id} ({run.name}) kept no checkpoint of generation {generation}{still}; "
            f"kept generations: {listed}"
        )
    return kept[generation]


def _still_training(run: RunInfo, snapshots: Sequence[int]) -> str:
    from antmorph.text import command

    message = f"run {run.id} ({run.name}) is still training"
    if not snapshots:
        every = RunConfig.from_dict(run.config).checkpoint_every
        return (
            f"{message} and keeps no checkpoint yet (one after every "
            f"{plural(every, 'generation')}); "
            f"evaluate it once it has finished, or then `--generation G` scores a kept checkpoint"
        )
    latest = snapshots[-1]
    return (
        f"{message}; the latest kept checkpoint is generation {latest}: "
        f"`{command('evaluate', run.id, '--generation', latest)}` scores it "
        "(`--generation G` scores any kept checkpoint), or evaluate it once it has finished"
    )


def evaluate_run(
    store: RunStore,
    run_ref: int | str,
    executor: Executor,
    protocol: EvaluationProtocol = PAPER,
    *,
    progress: Progress | None = None,
    generation: int | None = None,
) -> EvaluationResult:
    """Evaluate the ES mean of the run's last checkpoint (or the one kept after ``generation``)
    under ``protocol``, adding only the episodes not stored yet, one commit per chunk.

    Ctrl-C keeps every finished chunk (:class:`EvaluationInterruptedError` says how many); a run
    still training is refused without ``generation`` (:func:`scored_checkpoint`); a run deleted
    meanwhile stops it at its next commit (:class:`RunDeletedError`).
    """
    run = store.get_run(run_ref)
    checkpoint = scored_checkpoint(store, run, generation)
    config = RunConfig.from_dict(run.config)
    spec, mean = decode(config, run.seed, checkpoint)
    generation, steps = checkpoint.generation, protocol.max_steps
    store.define_protocol(protocol.name, protocol.definition)
    done = store.evaluated(run.id, generation, steps)
    needed = protocol.keys()
    todo = [
        EvaluationItem(body, e, episode_seed(run.seed, body, e))
        for body in protocol.bodies
        for e in range(protocol.episodes)
        if (body.key, task_for(body), e) not in done
    ]
    stored = len(needed & done)
    if progress is not None:
        progress(stored, protocol.size)
    problem = EvaluationProblem.of(spec, steps, config.port_version)
    batch = None
    try:
        for start in range(0, len(todo), CHUNK_EPISODES):
            chunk = todo[start : start + CHUNK_EPISODES]
            results = executor.map(problem, mean, chunk)
            batch = store.record_evaluation(
                run.id,
                generation,
                results,
                max_steps=steps,
                protocol=protocol.name,
                batch_id=batch,
            )
            stored += len(chunk)
            if progress is not None:
                progress(stored, protocol.size)
    except KeyboardInterrupt:  # the chunk in flight may or may not have committed: count them
        stored = len(needed & store.evaluated(run.id, generation, steps))
        raise EvaluationInterruptedError(run, protocol, stored) from None
    except UnknownRunError:
        raise RunDeletedError(
            f"run {run.id} ({run.name}) was deleted while it was evaluated; nothing more is stored"
        ) from None
    return EvaluationResult(
        run.id,
        generation,
        protocol,
        len(todo),
        tuple(protocol_episodes(store, run.id, generation, protocol)),
        checkpoint,
    )


def score_external(
    store: RunStore,
    policy: object,
    name: str,
    protocol: EvaluationProtocol = PAPER,
    *,
    seed: int = 0,
    identity: str | None = None,
    source: str = "",
    port_version: int | None = None,
    progress: Progress | None = None,
) -> EvaluationResult:
    """Score a policy from elsewhere (:mod:`antmorph.evolution.external`) under ``protocol``,
    as `evaluate` scores a run of seed ``seed``: the same bodies, episode seeds and lengths.

    Its scores are stored as run ``NAME-sSEED`` (created on first use, FINISHED, no training),
    or added to the run that holds this policy's (``identity``: its content hash) episodes of
    this seed under any name; a second call adds only the episodes not stored yet, so
    re-scoring stores nothing twice. A name taken by another policy is refused.
    Episodes run in this process, one after another (a policy from elsewhere need not pickle).
    """
    from antmorph.env.morphology import PORT_VERSION

    config = external.external_config(name, identity, source)
    run = _external_run(store, config, name, seed)
    generation, steps = EXTERNAL_GENERATION, protocol.max_steps
    store.define_protocol(protocol.name, protocol.definition)
    done = store.evaluated(run.id, generation, steps)
    todo = [
        EvaluationItem(body, e, episode_seed(seed, body, e))
        for body in protocol.bodies
        for e in range(protocol.episodes)
        if (body.key, task_for(body), e) not in done
    ]
    stored = len(protocol.keys() & done)
    if progress is not None:
        progress(stored, protocol.size)
    problem = EvaluationProblem.of(external.PLACEHOLDER_SPEC, steps, port_version or PORT_VERSION)
    evaluate = problem.build(external.ExternalNetwork(policy))
    batch = None
    try:
        for start in range(0, len(todo), CHUNK_EPISODES):
            results = [evaluate(None, item) for item in todo[start : start + CHUNK_EPISODES]]
            batch = store.record_evaluation(
                run.id, generation, results, max_steps=steps, protocol=protocol.name, batch_id=batch
            )
            stored += len(results)
            if progress is not None:
                progress(stored, protocol.size)
    except KeyboardInterrupt:
        stored = len(protocol.keys() & store.evaluated(run.id, generation, steps))
        raise EvaluationInterruptedError(run, protocol, stored) from None
    return EvaluationResult(
        run.id,
        generation,
        protocol,
        len(todo),
        tuple(protocol_episodes(store, run.id, generation, protocol)),
    )


def _external_run(store: RunStore, config: dict, name: str, seed: int) -> RunInfo:
    """The run of this external policy and seed: found by identity, else created."""
    from antmorph.store import RunStatus

    for summary in store.list_runs():
        run = summary.run
        if (
            external.is_external(run.config)
            and run.config[external.EXTERNAL] == config[external.EXTERNAL]
            and run.seed == seed
        ):
            return run
    run_name = f"{name}-s{seed}"
    try:
        taken = store.get_run(run_name)
    except UnknownRunError:
        run_id = store.create_run(name=run_name, config=config, seed=seed, initial_assignment=None)
        return store.set_status(run_id, RunStatus.FINISHED)
    what = "an antmorph run" if not external.is_external(taken.config) else "another policy"
    raise ValueError(
        f"run {taken.id} ({run_name}) holds the scores of {what}: give this policy a new name"
    )


def protocol_episodes(
    store: RunStore, run_id: int, generation: int, protocol: EvaluationProtocol
) -> list[EvaluationEpisode]:
    """The stored episodes of ``protocol`` for the ES mean of ``generation``, by body and index,
    whichever `evaluate` calls stored them."""
    needed = protocol.keys()
    found: dict[tuple[tuple, str, int], EvaluationEpisode] = {}
    for batch in store.evaluations(run_id):
        if batch.generation != generation or batch.max_steps != protocol.max_steps:
            continue
        for episode in batch.episodes:
            if episode.key in needed:
                found.setdefault(episode.key, episode)
    order = {body.key: i for i, body in enumerate(protocol.bodies)}
    return sorted(found.values(), key=lambda e: (order[e.body_key], e.episode))


def episode_seed(run_seed: int, morphology: Morphology, episode: int) -> int:
    """The seed of evaluation episode ``episode`` on ``morphology`` for a run."""
    return seeding.derive_seed(run_seed, Purpose.EVALUATION, _key(morphology), episode)


def _key(morphology: Morphology) -> int:
    """``repr(morphology.key)``: for every ankles-only body ``repr(morphology.ankles)``, as the
    seeds of evaluation episodes always were."""
    return zlib.crc32(repr(morphology.key).encode())
