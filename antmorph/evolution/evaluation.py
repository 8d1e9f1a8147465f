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
from typing import Any

import numpy as np

from antmorph.env.morphology import Morphology, harsh, novel, standard
from antmorph.errors import AntmorphError, ConfigError, option
from antmorph.evolution import external, seeding
from antmorph.evolution.checkpoints import decode
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import Episode
from antmorph.evolution.seeding import Purpose
from antmorph.exec import Executor
from antmorph.policies import PolicySpec
from antmorph.store import (
    Checkpoint,
    DamagedRecordError,
    EvaluationEpisode,
    RunDeletedError,
    RunInfo,
    RunStatus,
    RunStore,
    UnknownRunError,
)
from antmorph.store.records import EpisodeKey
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
            raise ConfigError(f"evaluation protocol {self.name!r} names no body")
        if self.episodes < 1 or self.max_steps < 1:
            raise ConfigError("an evaluation protocol needs at least one episode of one step")
        if len({body.key for body in self.bodies}) != len(self.bodies):
            raise ConfigError(f"evaluation protocol {self.name!r} names a body twice")

    @property
    def definition(self) -> dict[str, Any]:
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
    def from_definition(cls, name: str, definition: dict[str, Any]) -> EvaluationProtocol:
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

    def keys(self) -> set[EpisodeKey]:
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
    store: RunStore | None,
    name: str | None = None,
    *,
    bodies: Sequence[Morphology] | None = None,
    episodes: int | None = None,
    max_steps: int | None = None,
) -> EvaluationProtocol:
    """The protocol a command asks for: a built-in or stored name, or a new one from options.

    Options that change a known protocol need a new name; options without a name make a
    protocol named by its content (``custom-1a2b3c``), kept apart from the paper's columns.
    ``store`` None: a database that does not exist yet, which knows only the built-in ones.
    """
    stored = [] if store is None else stored_protocols(store)
    known = {**{p.name: p for p in stored}, **BUILTIN_PROTOCOLS}
    base = known.get(name or "paper")
    if base is None and bodies is None and episodes is None and max_steps is None:
        names = ", ".join(sorted(known))
        raise ConfigError(
            f"unknown evaluation protocol {shown(name)}; known: {names} (or define one with "
            f"{option('morphologies')}/{option('episodes')}/{option('episode_steps')})"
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
        raise ConfigError(
            f"evaluation protocol {name!r} is {base.describe()}; to evaluate otherwise, "
            f"give the new protocol its own name with {option('protocol')} NAME"
        )
    return protocol


def stored_protocols(store: RunStore) -> list[EvaluationProtocol]:
    return [_stored_protocol(store, p.name, p.definition) for p in store.protocols()]


def _stored_protocol(store: RunStore, name: str, definition: Any) -> EvaluationProtocol:
    """A stored protocol. A definition that does not read as one (a key missing, ``"ten"``
    episodes: a hand-edited database) is a damaged record that names the protocol, not a
    KeyError or int()'s ValueError; a body parameter this antmorph does not know stays the
    ConfigError that says so."""
    try:
        return EvaluationProtocol.from_definition(name, definition)
    except AntmorphError:
        raise
    except (KeyError, TypeError, ValueError) as error:
        problem = f"{error.args[0]!r} missing" if isinstance(error, KeyError) else str(error)
        raise DamagedRecordError(
            f"evaluation protocol {name!r} in {store.location} is damaged: its definition does "
            f"not read as bodies, episodes and max_steps ({problem})"
        ) from error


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

    def build(
        self, network: external.ExternalNetwork | None = None
    ) -> Callable[[Any, EvaluationItem], EvaluationEpisode]:
        """The worker-side evaluator ``evaluate(params, item) -> EvaluationEpisode``; with
        ``network`` (an :class:`~antmorph.evolution.external.ExternalNetwork`), its episodes
        play that network instead of the spec's (``params`` is then ignored)."""
        episodes: dict[Morphology, Episode] = {}

        def evaluate(params: Any, item: EvaluationItem) -> EvaluationEpisode:  # None: network's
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
            if network is not None:  # its reset(seed) gets the episode's seed
                network.begin(item.seed)
            outcome = episodes[body].run(params, item.seed, training=False)
            alive, progress, electricity, joints_at_limit, feet_collision = outcome.terms
            return EvaluationEpisode(
                body.name,
                body.ankles,
                item.episode,
                outcome.fitness,
                alive,
                progress,
                electricity,
                joints_at_limit,
                feet_collision,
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
            raise ConfigError(f"run {run.name!r} has no finished generation to evaluate")
        return checkpoint
    kept = store.kept_checkpoints(run.id)
    start = store.latest_checkpoint(run.id)
    if start is not None and start.run_id != run.id:  # a branch with no generation of its own
        kept[start.generation] = start
    if training:
        kept = {g: checkpoint for g, checkpoint in kept.items() if _stays(run, checkpoint)}
    if generation is None:
        raise ConfigError(_still_training(run, sorted(kept)))
    if generation not in kept:
        listed = ", ".join(map(str, sorted(kept))) or "none"
        still = " (it is still training: the latest is not kept for good)" if training else ""
        raise ConfigError(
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
    store: RunStore | Callable[[], RunStore],
    policy: object,
    name: str,
    protocol: EvaluationProtocol = PAPER,
    *,
    seed: int = 0,
    identity: str | None = None,
    source: str = "",
    port_version: int | None = None,
    progress: Progress | None = None,
    began: Callable[[int, str], None] | None = None,
) -> EvaluationResult:
    """Score a policy from elsewhere (:mod:`antmorph.evolution.external`) under ``protocol``,
    as `evaluate` scores a run of seed ``seed``, on port ``port_version`` (the latest by
    default): the same bodies, episode seeds and lengths.

    Its scores are stored as run ``NAME-sSEED`` (created on first use, FINISHED, no training),
    or added to the run that holds this policy's (``identity``: ``sha256:…``, ``function:…``;
    ``name:NAME`` by default) episodes of this seed and port under any name; a second call adds
    only the episodes not stored yet, so re-scoring stores nothing twice. A name taken by
    another policy, or by this one on another port, is refused. Episodes run in this process,
    one after another (a policy from elsewhere need not pickle).

    Nothing is written before the first chunk of episodes has played: a policy that fails at
    once (it raises, or returns NaN or the wrong shape: a :class:`external.PolicyError`) leaves
    the database as it was; ``store`` given as the function that creates it (a database that
    does not exist yet) is called only then, so that no file is left either. A failure later
    keeps the chunks committed before it, as Ctrl-C does, and its message says so. ``began``
    gets the run's id and name once it is known (found, or stored with the first chunk).
    """
    from antmorph.env.morphology import PORT_VERSION, check_port_version
    from antmorph.store.runs import check_name  # the store's rule for names, one place

    port = PORT_VERSION if port_version is None else port_version
    check_port_version(port)
    check_name(f"{name}-s{seed}")  # the run's name, refused before anything plays
    config = external.external_config(name, identity or f"name:{name}", source, port)
    target = store if isinstance(store, RunStore) else None
    run = None if target is None else _external_run(target, config, name, seed)
    generation, steps = EXTERNAL_GENERATION, protocol.max_steps
    done: set[EpisodeKey] = set()
    if run is not None:
        assert target is not None  # the run was found in it
        done = target.evaluated(run.id, generation, steps)
        if began is not None:
            began(run.id, run.name)
    todo = [
        EvaluationItem(body, e, episode_seed(seed, body, e))
        for body in protocol.bodies
        for e in range(protocol.episodes)
        if (body.key, task_for(body), e) not in done
    ]
    stored = written = len(protocol.keys() & done)
    if progress is not None:
        progress(stored, protocol.size)
    problem = EvaluationProblem.of(external.PLACEHOLDER_SPEC, steps, port)
    evaluate = problem.build(external.ExternalNetwork(policy))
    batch = None
    try:
        for start in range(0, len(todo), CHUNK_EPISODES):
            results = [evaluate(None, item) for item in todo[start : start + CHUNK_EPISODES]]
            if batch is None:  # the first chunk has played: now there is something to store
                if target is None:
                    assert not isinstance(store, RunStore)  # a store given is the target at once
                    target = store()
                target.define_protocol(protocol.name, protocol.definition)
                if run is None:
                    run = _external_run(target, config, name, seed, create=True)
                    if began is not None and run is not None:  # created: never None here
                        began(run.id, run.name)
            assert target is not None and run is not None  # both there once a chunk is stored
            batch = target.record_evaluation(
                run.id, generation, results, max_steps=steps, protocol=protocol.name, batch_id=batch
            )
            stored += len(results)
            if progress is not None:
                progress(stored, protocol.size)
    except KeyboardInterrupt:
        if batch is None:  # nothing of this call is stored: Ctrl-C as anywhere
            raise
        assert target is not None and run is not None  # a chunk is stored
        stored = len(protocol.keys() & target.evaluated(run.id, generation, steps))
        raise EvaluationInterruptedError(run, protocol, stored) from None
    except external.PolicyError as error:
        kept = (
            "nothing was stored"
            if stored == written
            else f"{stored:,} of {plural(protocol.size, 'episode')} are stored; scoring it again "
            "continues from there"
        )
        raise external.PolicyError(f"the policy {name} ({source}): {error}; {kept}") from (
            error.__cause__ or error
        )
    assert target is not None and run is not None  # found, or made by the first chunk
    return EvaluationResult(
        run.id,
        generation,
        protocol,
        len(todo),
        tuple(protocol_episodes(target, run.id, generation, protocol)),
    )


def _external_run(
    store: RunStore, config: dict[str, Any], name: str, seed: int, *, create: bool = False
) -> RunInfo | None:
    """The run of this external policy, port and seed: found by identity (whatever its name),
    else created (``create``), else None. A name that another policy's rows use, or this
    policy's on another port, is refused (ValueError) before anything is stored."""
    from antmorph.store import RunStatus

    model, run_name = external.identity(config), f"{name}-s{seed}"
    runs = [summary.run for summary in store.list_runs()]
    outside = [run for run in runs if external.is_external(run.config)]
    for run in outside:
        if external.identity(run.config) == model and run.seed == seed:
            return run
    for run in runs:
        named = external.is_external(run.config) and run.config.get("name") == name
        if run.name == run_name or (named and external.identity(run.config) != model):
            raise ConfigError(_taken(run, config))
    if not create:
        return None
    run_id = store.create_run(name=run_name, config=config, seed=seed, initial_assignment=None)
    return store.set_status(run_id, RunStatus.FINISHED)


def _taken(run: RunInfo, config: dict[str, Any]) -> str:
    """Why the name of ``config``'s rows is not this policy's to use."""
    if not external.is_external(run.config):
        return (
            f"run {run.id} ({run.name}) holds the scores of an antmorph run: give this policy a "
            "new name"
        )
    policy = external.identity(config)[external.EXTERNAL]
    if external.identity(run.config)[external.EXTERNAL] == policy:
        return (
            f"run {run.id} ({run.name}) holds this policy's scores on port "
            f"{external.port_of(run.config)}: give this policy a new name for port "
            f"{external.port_of(config)}"
        )
    source = run.config.get("description") or run.config[external.EXTERNAL]
    return (
        f"run {run.id} ({run.name}) holds the scores of another policy ({source}): give this "
        "policy a new name"
    )


def protocol_episodes(
    store: RunStore, run_id: int, generation: int, protocol: EvaluationProtocol
) -> list[EvaluationEpisode]:
    """The stored episodes of ``protocol`` for the ES mean of ``generation``, by body and index,
    whichever `evaluate` calls stored them."""
    needed = protocol.keys()
    found: dict[EpisodeKey, EvaluationEpisode] = {}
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
