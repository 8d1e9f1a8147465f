"""The run loop: generations, the merge schedule, checkpoints, resume and branch.

One generation is: rebuild and evaluate every candidate on the executor → ES update → (a merge,
if the schedule says so) → one database transaction with the generation, the ES checkpoint
and the merge event. A run killed at any moment therefore resumes from its last committed
generation, and because every random stream is keyed by (seed, generation, index), the resumed
run is identical to one that never stopped.

The optimizer is the config's (``optimizer``: OpenES, es.py, CMA-ES, cma_es.py, or another in the
registry, optimizers.py); each is ``init``/``ask``/``tell``/``resize`` over a state value whose
bytes are the checkpoint (optimizer.py).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from antmorph.env.morphology import by_name
from antmorph.errors import ConfigError, option
from antmorph.evolution import external, optimizers, seeding
from antmorph.evolution.checkpoints import decode_state, network_at, state_optimizer
from antmorph.evolution.config import RunConfig, check_effective
from antmorph.evolution.episode import EpisodeProblem
from antmorph.evolution.es import OpenES
from antmorph.evolution.generation import evaluate_generation
from antmorph.evolution.optimizer import Optimizer, State
from antmorph.evolution.presets import PRESETS, preset_of
from antmorph.evolution.protocols import get_protocol
from antmorph.evolution.seeding import Purpose
from antmorph.exec import Executor
from antmorph.policies import PolicySpec, merge
from antmorph.store import (
    BranchStart,
    Checkpoint,
    DuplicateRunNameError,
    GenerationRecord,
    MergeRecord,
    RunDeletedError,
    RunFinishedError,
    RunInfo,
    RunStatus,
    RunStore,
    RunTakenOverError,
    collect_provenance,
    version_differences,
)
from antmorph.text import command, plural


@dataclass(frozen=True)
class GenerationReport:
    """What the progress display shows after each committed generation."""

    run_id: int
    generation: int
    total: int
    fitness_mean: float
    fitness_max: float
    rule_count: int
    env_steps: int
    wall_time_s: float
    nonfinite: int
    merged_to: int | None  # rule count after a merge in this generation
    name: str | None = None  # the run's name as this generation's commit read it (renamed: new)


Listener = Callable[[GenerationReport], None]
Ended = Callable[[RunInfo], None]
"""Called with the run as its last commit left it (FINISHED, under its current name)."""
Began = Callable[[int, str], None]
"""Called with a new run's id and name once it is stored, before its first generation (the
progress lines name the run from then on)."""


class RunInterruptedError(Exception):
    """Ctrl-C during a run: it is stored as INTERRUPTED and can be resumed."""

    def __init__(
        self, run_id: int, generation: int, *, name: str | None = None, total: int | None = None
    ) -> None:
        super().__init__(f"run {run_id} interrupted; {plural(generation, 'generation')} stored")
        self.run_id = run_id
        self.generation = generation
        self.name = name  # the run's name when it stopped (it may have been renamed meanwhile)
        self.total = total  # the generations it runs to


def finished_message(run: RunInfo) -> str:
    """Why a FINISHED run is not resumed: its generations are all done (or it has none: the
    scores of a policy from elsewhere)."""
    if external.is_external(run.config):
        return (
            f"run {run.id} ({run.name}) holds the scores of an external policy "
            f"({external.external_name(run.config)}): it has no training to resume"
        )
    return f"run {run.id} ({run.name}) is FINISHED; nothing to resume (branch or evaluate it)"


def es_of(config: RunConfig, seed: int) -> OpenES:
    """The ES of a run: its seed and its config's ES settings."""
    return OpenES(seed=seed, settings=config.es)


def optimizer_of(config: RunConfig, seed: int) -> Optimizer:
    """The optimizer a run's config names (the registry's), with its seed and the settings it
    reads of the config's (CMA-ES: the population and initial σ)."""
    return optimizers.build(config.optimizer, seed, config.es)


BRANCH_KEEPS = ("model", "hidden", "n_rules", "generations", "merge_at")
"""Settings a branch cannot ``--set``: the parent's network, which its merged rule set belongs
to, and its length and merges, which ``--generations`` and ``--merge-at`` give."""


def continued_state(config: RunConfig, seed: int, data: bytes, *, switch: bool = False) -> State:
    """A stored state for the config's optimizer. ``switch`` (a branch that ``--set`` another
    optimizer): a state of the other one starts the config's anew at its mean (OpenES: σ and lr
    at their initial values, Adam at zero; CMA-ES: σ = ``sigma_init``, C = I), the generation
    counter going on; otherwise a state of another optimizer is refused."""
    state = decode_state(data)
    written = state_optimizer(state)
    if written == config.optimizer:
        return state
    if not switch:
        raise ConfigError(
            f"the checkpoint holds a state of optimizer {written}, the run's config names "
            f"{config.optimizer}"
        )
    fresh = optimizer_of(config, seed).init(mean=state.mean)
    return replace(fresh, generation=state.generation)


def start(
    store: RunStore,
    config: RunConfig,
    seed: int,
    executor: Executor,
    *,
    name: str | None = None,
    preset: str | None = None,
    listener: Listener | None = None,
    close_executor: bool = False,
    ended: Ended | None = None,
    began: Began | None = None,
) -> int:
    """Create a run and evolve it to the end; returns its id.

    ``close_executor`` stops the executor's workers before the run's last commit, so that the
    run stays held (RUNNING) until none of its work runs (the command line's executor serves
    one run; a study's serves many and stays open); ``ended`` gets the run as that commit left it,
    ``began`` its id and name once it is stored. Without a ``name``, the run is ``PRESET-sSEED``
    (``demo-s0``), or ``demo-s0-2`` … where that is taken: short, and never a name in use.
    """
    spec = config.policy_spec(seed)
    run_id = _create_run(
        store,
        name=f"{preset or config.model}-s{seed}" if name is None else name,
        numbered=name is None,
        config=config.to_dict(),
        seed=seed,
        initial_assignment=spec.assignment,
        preset=preset,
    )
    with _holding(store, run_id, executor, close_executor, ended, began):
        state = optimizer_of(config, seed).init(spec.num_params, init_std=config.init_std)
        _evolve(store, run_id, config, seed, spec, state, executor, listener)
    return run_id


def resume(
    store: RunStore,
    run_ref: int | str,
    executor: Executor,
    *,
    listener: Listener | None = None,
    warn: Callable[[str], None] = lambda message: None,
    force: bool = False,
    close_executor: bool = False,
    ended: Ended | None = None,
) -> int:
    """Continue a stopped run from its last committed generation.

    A run whose process died on this host resumes at once; ``force`` is for a run held by a
    process on another host, whose heartbeat is still fresh, that the user knows is dead (if it
    is not, it stops at its next commit). A live process on this host is never overridden, and
    a FINISHED run is refused (:class:`RunFinishedError`): nothing is left to resume.
    ``close_executor`` and ``ended`` as for :func:`start`.
    """
    run = store.get_run(run_ref)
    if run.status is RunStatus.FINISHED:  # before any warning: the refusal is the one line
        raise RunFinishedError(finished_message(run))
    for difference in version_differences(run.provenance, collect_provenance()):
        warn(f"resuming under other versions than the run started with: {difference}")
    config = RunConfig.from_dict(run.config)
    checkpoint = store.resume_run(run.id, force=force)
    with _holding(store, run.id, executor, close_executor, ended):
        store.record_resume(run.id)  # `antmorph show` lists what each resume ran under
        if (
            run.status is RunStatus.RUNNING
            and run.holder
            and not run.holder.endswith(f"@{socket.gethostname()}")
        ):  # another host's process could not be checked: say what the takeover rested on
            age = time.time() - run.heartbeat_at
            reason = (
                "--force" if force and not run.is_stale else f"its heartbeat was {age:.0f} s old"
            )
            warn(f"took over run {run.name!r} from process {run.holder} on another host ({reason})")
        spec = network_at(config, run.seed, checkpoint)
        if checkpoint is None:
            state = optimizer_of(config, run.seed).init(spec.num_params, init_std=config.init_std)
        else:
            state = continued_state(config, run.seed, checkpoint.state)
        _evolve(store, run.id, config, run.seed, spec, state, executor, listener)
    return run.id


def branch(
    store: RunStore,
    merge_event_id: int,
    executor: Executor,
    *,
    generations: int | None = None,
    merge_at: tuple[int, ...] = (),
    settings: Mapping[str, Any] | None = None,
    name: str | None = None,
    listener: Listener | None = None,
    close_executor: bool = False,
    ended: Ended | None = None,
    began: Began | None = None,
) -> int:
    """A child run from a merge's post-merge state, to the parent's total by default.

    It keeps the parent's seed, so its noise streams are those the parent would have used; it
    differs from the parent only in the merges it does (none unless ``merge_at`` asks) and in
    ``settings`` (flat names, as ``--set``; not :data:`BRANCH_KEEPS`), e.g. ``optimizer="cma"``
    to continue a merged rule set with CMA-ES, which starts there at the merged rule table
    (:func:`continued_state`). A branch that would compute the parent's own generations (of
    its last merge, nothing changed: :func:`repeats_parent`) is refused before anything is
    stored. ``close_executor``, ``ended`` and ``began`` as for :func:`start`.
    """
    settings = _branch_settings(settings, "the merge")
    point = store.get_merge_event(merge_event_id)
    parent = store.get_run(point.event.run_id)
    parent_config = RunConfig.from_dict(parent.config)
    start_generation = point.event.generation + 1
    total = generations or parent_config.generations
    if total <= start_generation:
        raise ConfigError(
            f"the branch starts at generation {start_generation} (the merge came after "
            f"generation {start_generation - 1}); {option('generations')}, a count, must be "
            f"larger than {start_generation}, got {total}"
        )
    outside = [g for g in merge_at if not start_generation < g < total]
    if outside:  # a merge the branch would never reach: refused, never silently dropped
        raise ConfigError(
            f"{option('merge_at')} {','.join(map(str, outside))}: the branch runs generations "
            f"{start_generation} … {total - 1}, so its merges (after that many generations) "
            f"lie in {start_generation + 1} … {total - 1}"
        )
    config = check_effective(
        parent_config.replace(generations=total, merge_at=tuple(merge_at), **settings)
    )
    if repeats_parent(parent_config, config, start_generation):
        raise ConfigError(_repeat_message(parent, point.event, parent_config, start_generation))
    run_id = _create_run(
        store,
        name=f"{parent.name}-{point.event.rules_after}rules" if name is None else name,
        config=config.to_dict(),
        seed=parent.seed,
        initial_assignment=point.checkpoint.assignment,
        preset=parent.preset,
        branched_from_merge_id=merge_event_id,
    )
    with _holding(store, run_id, executor, close_executor, ended, began):
        spec = network_at(config, parent.seed, point.checkpoint)
        state = continued_state(config, parent.seed, point.checkpoint.state, switch=True)
        _evolve(store, run_id, config, parent.seed, spec, state, executor, listener)
    return run_id


@dataclass(frozen=True, eq=False)
class Continuation:
    """A branch from a generation, checked and not yet stored (:func:`continuation`): ``parent``
    continued from the checkpoint it kept after ``generation``, under ``config`` (the parent's
    but for what was asked), labelled ``preset``; ``warnings``: what to tell the user."""

    parent: RunInfo
    generation: int
    checkpoint: Checkpoint
    config: RunConfig
    preset: str | None
    name: str
    warnings: tuple[str, ...] = ()

    @property
    def start(self) -> int:
        """The first generation the branch computes."""
        return self.generation + 1


def continuation(
    store: RunStore,
    run_ref: int | str,
    generation: int,
    *,
    generations: int | None = None,
    merge_at: tuple[int, ...] | None = None,
    settings: Mapping[str, Any] | None = None,
    name: str | None = None,
) -> Continuation:
    """The branch that continues a run from the checkpoint it kept after ``generation``, every
    refusal made before anything is stored or started.

    It keeps the parent's seed, so its noise streams are those the parent would have used, and
    the parent's config but for ``generations``, ``merge_at`` (by default the parent's merges
    that fall inside; ``()`` for none; a merge after ``generation`` itself is done first) and
    ``settings`` (flat names, as ``--set``; not :data:`BRANCH_KEEPS`). Where those change no
    setting that decides generations 0 … ``generation`` (:func:`same_until`), it stores from
    there on exactly what a run of its config from scratch stores: αABCD's checkpoint after
    generation 599 with ``merge_at=PAPER_MERGES`` is Evolve & Merge, 600 generations sooner.
    A generation is taken before the run's first merge only (its network is then the one its
    seed draws); a merged rule set is continued by :func:`branch` from the merge.
    """
    parent = store.get_run(run_ref)
    external.refuse(parent, "branch")
    checkpoint = _continued_checkpoint(store, parent, generation)
    parent_config = RunConfig.from_dict(parent.config)
    config, preset, warnings = continued_config(
        parent_config,
        parent.preset,
        generation,
        generations=generations,
        merge_at=merge_at,
        settings=settings,
    )
    if repeats_parent(parent_config, config, generation + 1):
        raise ConfigError(
            f"a branch of run {parent.id} ({parent.name}) after generation {generation} with "
            "these settings repeats its parent: the same seed, state, merges and settings, so "
            f"its result would be the parent's own; make it differ: {option('merge_at')} (e.g. the "
            f"Evolve & Merge schedule), a longer {option('generations')}, or a setting in "
            f"{option('settings')} that acts after the branch point (e.g. optimizer=cma)"
        )
    return Continuation(
        parent,
        generation,
        checkpoint,
        config,
        preset,
        f"{parent.name}-after{generation}" if name is None else name,
        warnings,
    )


def continued_config(
    parent: RunConfig,
    preset: str | None,
    generation: int,
    *,
    generations: int | None = None,
    merge_at: tuple[int, ...] | None = None,
    settings: Mapping[str, Any] | None = None,
) -> tuple[RunConfig, str | None, tuple[str, ...]]:
    """(config, preset, warnings) of a branch of a run of ``parent`` (labelled ``preset``) from
    generation ``generation``: as :func:`continuation` describes. Its preset is the one its
    config is (:func:`~antmorph.evolution.presets.preset_of`), the parent's where that is
    still one, with that preset's description; else the parent's label."""
    settings = _branch_settings(settings, "its generation")
    start = generation + 1
    total = generations or parent.generations
    if total <= start:
        raise ConfigError(
            f"the branch continues after generation {generation}, so it starts at generation "
            f"{start}; {option('generations')}, a count, must be larger than {start}, got {total}"
        )
    warnings = []
    if merge_at is None:  # the parent's schedule, as far as the branch runs
        merge_at = tuple(g for g in parent.merge_at if g < total)
        dropped = [g for g in parent.merge_at if g >= total]
        if dropped:
            warnings.append(
                f"the parent's merges after {', '.join(map(str, dropped))} generations fall "
                f"outside the branch's {plural(total, 'generation')}: dropped "
                f"({option('merge_at')} sets its merges)"
            )
    outside = [g for g in merge_at if not start <= g < total]
    if outside:  # a merge the branch would never reach: refused, never silently dropped
        raise ConfigError(
            f"{option('merge_at')} {','.join(map(str, outside))}: the branch continues after "
            f"generation {generation} and runs generations {start} … {total - 1}, so its merges "
            f"(after that many generations) lie in {start} … {total - 1}"
        )
    config = check_effective(
        parent.replace(generations=total, merge_at=tuple(merge_at), **settings)
    )
    named = preset_of(config, prefer=preset)
    if named is None:
        return config, preset, tuple(warnings)
    if named != preset:  # e.g. αABCD given Evolve & Merge's merges: that model
        config = config.replace(description=PRESETS[named].description)
    return config, named, tuple(warnings)


def branch_from_generation(
    store: RunStore,
    plan: Continuation,
    executor: Executor,
    *,
    listener: Listener | None = None,
    close_executor: bool = False,
    ended: Ended | None = None,
    began: Began | None = None,
) -> int:
    """Store and evolve the branch of a :func:`continuation` to its end; returns its id.

    Its first checkpoint, after ``plan.generation``, is written with the run: the parent's
    state, or where the schedule merges after that generation, the merged one with its merge
    event (the parent did not merge there), exactly as a run of its config from scratch stores
    them. ``close_executor``, ``ended`` and ``began`` as for :func:`start`.
    """
    config, seed = plan.config, plan.parent.seed
    spec = network_at(config, seed, plan.checkpoint)
    initial_assignment = spec.assignment
    state = continued_state(config, seed, plan.checkpoint.state, switch=True)
    merge_record = None
    if plan.start in config.merge_at:
        spec, state, merge_record = merge_rules(
            optimizer_of(config, seed), config, seed, spec, state
        )
    run_id = _create_run(
        store,
        name=plan.name,
        config=config.to_dict(),
        seed=seed,
        initial_assignment=initial_assignment,
        preset=plan.preset,
        continues=BranchStart(
            plan.parent.id, plan.generation, state.to_bytes(), merge_record, config.checkpoint_every
        ),
    )
    with _holding(store, run_id, executor, close_executor, ended, began):
        _evolve(store, run_id, config, seed, spec, state, executor, listener)
    return run_id


def repeats_parent(parent: RunConfig, branch: RunConfig, start: int) -> bool:
    """Whether a branch of ``branch``'s config from the parent's merge before generation
    ``start`` would store the parent's own generations from there: the same seed and
    post-merge state, the same merges after it, and no change to a setting it reads (all but
    :data:`AT_A_START`, and :data:`AT_A_MERGE` where no merge follows and the optimizer stays;
    ``checkpoint_every`` and the description decide nothing). Its Table 1 row would be the
    parent's numbers again, under another name."""
    later = [g for g in parent.merge_at if g > start]
    if later != [g for g in branch.merge_at if g > start]:
        return False
    ignored = {"merge_at", "description", "checkpoint_every", *AT_A_START}
    if not later and parent.optimizer == branch.optimizer:
        ignored |= set(AT_A_MERGE)

    def deciding(config: RunConfig) -> dict[str, Any]:
        return {k: v for k, v in config.to_dict().items() if k not in ignored}

    return deciding(parent) == deciding(branch)


AT_A_START = ("init_std",)
"""Settings read only when an optimizer starts from nothing, never by a branch."""

AT_A_MERGE = ("sigma_init", "learning_rate", "fresh_es_at_merge")
"""Settings a branch reads only at a merge (OpenES's fresh σ and lr, CMA-ES's new σ) or where it
switches optimizer: the step sizes themselves go on in the state it continues."""


def _repeat_message(parent: RunInfo, event: Any, config: RunConfig, start: int) -> str:
    """Why a branch that :func:`repeats_parent` is refused, and what would make it differ."""
    later = [g for g in config.merge_at if g > start]
    ending = (
        "ends with that rule set and no later merge"
        if not later
        else f"goes on from that rule set with the merges after {', '.join(map(str, later))} "
        "generations the branch would do too"
    )
    return (
        f"a branch of merge event {event.id} with these settings repeats its parent: run "
        f"{parent.id} ({parent.name}) {ending}, with the same seed and settings, so the "
        "branch's result would be the parent's own; branch from an earlier merge, or make it "
        f"differ: a setting in {option('settings')} that acts after the merge (e.g. "
        f"optimizer=cma; not {', '.join(AT_A_START + (AT_A_MERGE if not later else ()))}), a "
        f"longer {option('generations')}, or {option('merge_at')}"
    )


def same_until(first: RunConfig, second: RunConfig, generation: int) -> bool:
    """Whether runs of the two configs, with one seed, store the same generations 0 …
    ``generation`` and the same optimizer state after it (before a merge due then): what
    tells them apart is only their length, their merges after ``generation`` and what decides
    nothing (the description, ``checkpoint_every``). A branch from a generation whose config
    is its parent's in this sense is the model of its own config."""

    def head(config: RunConfig) -> RunConfig:
        return config.replace(
            generations=generation + 2,  # every merge kept below lies inside
            merge_at=tuple(g for g in config.merge_at if g <= generation),
            checkpoint_every=1,
        )

    return head(first) == head(second)


def _create_run(store: RunStore, **fields: Any) -> int:
    """``store.create_run``, a taken name refused with what to do about the run that holds it:
    a run that failed or stopped under that name is resumed or removed, not made again."""
    try:
        return store.create_run(**fields)
    except DuplicateRunNameError as error:
        hint = _taken_hint(store.get_run(fields["name"]), store.location)
        raise DuplicateRunNameError(f"{error}; {hint}") from None


def _taken_hint(run: RunInfo, database: str) -> str:
    """What the user can do with the run that holds a name they asked for, as commands on its
    database (named: from Python no ``--db`` was typed, and the process's last one may be
    another)."""
    remove = command("rm", run.name, database=database)
    if run.status is RunStatus.FINISHED:
        return f"it is FINISHED: give the new run another name, or remove it first ({remove})"
    resume = command("resume", run.name, database=database)
    return (
        f"it is {run.state}: {resume} continues it, {remove} removes it, or give the new run "
        "another name"
    )


def _branch_settings(settings: Mapping[str, Any] | None, point: str) -> dict[str, Any]:
    """A branch's ``--set`` changes, refusing the settings it keeps (:data:`BRANCH_KEEPS`)."""
    settings = dict(settings or {})
    kept = [name for name in BRANCH_KEEPS if name in settings]
    if kept:
        raise ConfigError(
            f"a branch cannot set {', '.join(kept)} ({option('settings')}): it continues its "
            f"parent's network (model, hidden, n_rules) from {point}; {option('generations')} "
            f"and {option('merge_at')} give its length and merges"
        )
    return settings


def _continued_checkpoint(store: RunStore, run: RunInfo, generation: int) -> Checkpoint:
    """The run's own checkpoint after ``generation``, before any merge of its rules; refused
    naming the nearest kept ones, or the merge to branch from instead."""
    kept = store.kept_checkpoints(run.id)
    if generation not in kept:
        raise ConfigError(
            f"run {run.id} ({run.name}) kept no checkpoint of generation {generation}; "
            f"{_nearest(sorted(kept), generation)}"
        )
    if run.branched_from_merge_id is not None:
        raise ConfigError(
            f"run {run.id} ({run.name}) is a branch of merge event {run.branched_from_merge_id}: "
            "its network is that merge's, not the one its seed draws; a branch from a generation "
            "continues a run before its first merge (`antmorph branch --from-merge` continues a "
            "merged rule set)"
        )
    earlier = [e for e in store.merge_events(run.id) if e.generation <= generation]
    if earlier:
        event = earlier[-1]
        raise ConfigError(
            f"run {run.id} ({run.name}) merged its rules after generation {event.generation} "
            f"(merge event {event.id}); a branch from a generation continues a run before its "
            f"first merge: `antmorph branch --from-merge {event.id}` continues that rule set"
        )
    return kept[generation]


def _nearest(kept: list[int], generation: int) -> str:
    """The kept generations either side of ``generation``, and how generations are counted
    where the number asked for looks like a count (600 for the checkpoint after generation 599)."""
    if not kept:
        return "it keeps none yet"
    below = [g for g in kept if g < generation][-1:]
    above = [g for g in kept if g > generation][:1]
    nearest = " and ".join(map(str, below + above))
    hint = ""
    if generation - 1 in kept:
        hint = (
            f" (generations are numbered from 0: the checkpoint after {generation} generations "
            f"is generation {generation - 1}'s)"
        )
    return f"the nearest kept: {nearest}{hint}"


def _evolve(
    store: RunStore,
    run_id: int,
    config: RunConfig,
    seed: int,
    spec: PolicySpec,
    state: State,
    executor: Executor,
    listener: Listener | None,
) -> None:
    es = optimizer_of(config, seed)
    body = by_name(config.morphology)
    protocol = get_protocol(config.training_protocol)
    problem = EpisodeProblem.of_protocol(
        protocol, spec, body, config.episode_steps, config.port_version
    )
    while state.generation < config.generations:
        generation, sigma, learning_rate = state.generation, state.sigma, state.learning_rate
        started = time.perf_counter()
        evaluated = evaluate_generation(executor, es, state, problem)
        told = es.tell(state, evaluated.fitness)
        state, merge_record = told.state, None
        if generation + 1 in config.merge_at:
            spec, state, merge_record = merge_rules(es, config, seed, spec, state)
            problem = EpisodeProblem.of_protocol(
                protocol, spec, body, config.episode_steps, config.port_version
            )
        record = GenerationRecord(
            generation=generation,
            fitness=evaluated.fitness,
            sigma=sigma,
            learning_rate=learning_rate,
            rule_count=rules_in_force(spec, merge_record),
            env_steps=int(evaluated.steps.sum()),
            wall_time_s=time.perf_counter() - started,
        )
        store.record_generation(
            run_id,
            record,
            state.to_bytes(),
            merge=merge_record,
            keep_every=config.checkpoint_every,
        )
        if listener is not None:
            name = store.held_name(run_id)
            listener(_report(run_id, name, config, record, told.nonfinite, merge_record))


@contextmanager
def _holding(
    store: RunStore,
    run_id: int,
    executor: Executor,
    close_executor: bool,
    ended: Ended | None,
    began: Began | None = None,
) -> Iterator[None]:
    """What this process does with a run it holds, from the commit that made it the holder to
    the run's last commit. Ctrl-C ends the run INTERRUPTED (resumable) and an error FAILED; a run
    deleted or taken over under it is not this process's to end, and is left as it is."""
    try:
        if began is not None:  # within: Ctrl-C here too leaves the run INTERRUPTED
            name = store.held_name(run_id)
            assert name is not None  # this store made or resumed it: it holds it
            began(run_id, name)
        yield
        if close_executor:
            executor.close()
    except KeyboardInterrupt:
        info = store.set_status(run_id, RunStatus.INTERRUPTED)
        raise RunInterruptedError(
            run_id, _committed(store, run_id), name=info.name, total=info.config.get("generations")
        ) from None
    except (RunDeletedError, RunTakenOverError):
        raise
    except BaseException:
        store.set_status(run_id, RunStatus.FAILED)
        raise
    info = store.set_status(run_id, RunStatus.FINISHED)
    if ended is not None:
        ended(info)


def _committed(store: RunStore, run_id: int) -> int:
    """Generations done as the store has them: Ctrl-C can land after ``tell`` (or a merge) and
    before the commit, when the ES state in memory is a generation ahead of what a resume gets."""
    checkpoint = store.latest_checkpoint(run_id)
    return 0 if checkpoint is None else checkpoint.generation + 1


def merge_rules(
    es: Optimizer, config: RunConfig, seed: int, spec: PolicySpec, state: State
) -> tuple[PolicySpec, State, MergeRecord]:
    """Halve the rule count with K-Means on the optimizer mean's rule table; the optimizer goes
    on from the centres (OpenES: Adam restarts; CMA-ES: a fresh pycma, :meth:`CMAES.resize`)."""
    n_rules, width, assignment = spec.n_rules, spec.rule_width, spec.assignment
    assert n_rules is not None and width is not None and assignment is not None  # rules to merge
    table = state.mean.reshape(n_rules, width)
    target = max(1, n_rules // 2)
    kmeans_seed = seeding.derive_seed(seed, Purpose.MERGE, state.generation)
    result = merge(table, assignment, target, seed=kmeans_seed)
    merged_spec = spec.with_rules(result.n_rules, result.assignment)
    merged_state = es.resize(state, result.rules.ravel(), fresh=config.fresh_es_at_merge)
    record = MergeRecord(
        rule_table_before=table,
        rule_table_after=result.rules,
        assignment=result.assignment,
        inertia=result.inertia,
        cluster_sizes=result.rules_per_cluster,
    )
    return merged_spec, merged_state, record


def rules_in_force(spec: PolicySpec, merge_record: MergeRecord | None) -> int:
    """Rules in force during the generation (before its merge, if any)."""
    if spec.kind == "static":
        return 0
    if merge_record is not None:
        return len(merge_record.rule_table_before)
    assert spec.n_rules is not None  # not static: a network with rules
    return spec.n_rules


def _report(
    run_id: int,
    name: str | None,
    config: RunConfig,
    record: GenerationRecord,
    nonfinite: int,
    merge_record: MergeRecord | None,
) -> GenerationReport:
    finite = record.fitness[np.isfinite(record.fitness)]
    return GenerationReport(
        run_id=run_id,
        generation=record.generation,
        total=config.generations,
        fitness_mean=float(finite.mean()) if finite.size else float("nan"),
        fitness_max=float(finite.max()) if finite.size else float("nan"),
        rule_count=record.rule_count,
        env_steps=record.env_steps,
        wall_time_s=record.wall_time_s,
        nonfinite=nonfinite,
        merged_to=None if merge_record is None else len(merge_record.rule_table_after),
        name=name,
    )
