"""The run loop: generations, the merge schedule, checkpoints, resume and branch.

One generation is: rebuild and evaluate every candidate on the executor → ES update → (a merge,
if the schedule says so) → one database transaction with the generation, the ES checkpoint
and the merge event. A run killed at any moment therefore resumes from its last committed
generation, and because every random stream is keyed by (seed, generation, index), the resumed
run is identical to one that never stopped.

The optimizer is the config's (``optimizer``: OpenES, es.py, or CMA-ES, cma_es.py); both are
``init``/``ask``/``tell``/``resize`` over a state value whose bytes are the checkpoint.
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
from antmorph.evolution import external, seeding
from antmorph.evolution.checkpoints import decode_state, network_at, state_optimizer
from antmorph.evolution.cma_es import CMAES, CMASettings
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import EpisodeProblem
from antmorph.evolution.es import OpenES
from antmorph.evolution.generation import Optimizer, State, evaluate_generation
from antmorph.evolution.protocols import get_protocol
from antmorph.evolution.seeding import Purpose
from antmorph.exec import Executor
from antmorph.policies import PolicySpec, merge
from antmorph.store import (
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
from antmorph.text import plural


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


Listener = Callable[[GenerationReport], None]
Ended = Callable[[RunInfo], None]
"""Called with the run as its last commit left it (FINISHED, under its current name)."""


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
    """The optimizer a run's config names, with its seed: OpenES, or CMA-ES with the config's
    population and initial σ."""
    if config.optimizer == "cma":
        return CMAES(seed, CMASettings(config.es.popsize, config.es.sigma_init))
    return es_of(config, seed)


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
        raise ValueError(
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
) -> int:
    """Create a run and evolve it to the end; returns its id.

    ``close_executor`` stops the executor's workers before the run's last commit, so that the
    run stays held (RUNNING) until none of its work runs (the command line's executor serves
    one run; a study's serves many and stays open); ``ended`` gets the run as that commit left it.
    """
    spec = config.policy_spec(seed)
    run_id = store.create_run(
        name=_default_name(preset or config.model, seed) if name is None else name,
        config=config.to_dict(),
        seed=seed,
        initial_assignment=spec.assignment,
        preset=preset,
    )
    with _holding(store, run_id, executor, close_executor, ended):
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
) -> int:
    """A child run from a merge's post-merge state, to the parent's total by default.

    It keeps the parent's seed, so its noise streams are those the parent would have used; it
    differs from the parent only in the merges it does (none unless ``merge_at`` asks) and in
    ``settings`` (flat names, as ``--set``; not :data:`BRANCH_KEEPS`), e.g. ``optimizer="cma"``
    to continue a merged rule set with CMA-ES, which starts there at the merged rule table
    (:func:`continued_state`). ``close_executor`` and ``ended`` as for :func:`start`.
    """
    settings = dict(settings or {})
    kept = [name for name in BRANCH_KEEPS if name in settings]
    if kept:
        raise ValueError(
            f"a branch cannot --set {', '.join(kept)}: it continues its parent's network "
            "(model, hidden, n_rules) from the merge; --generations and --merge-at give its "
            "length and merges"
        )
    point = store.get_merge_event(merge_event_id)
    parent = store.get_run(point.event.run_id)
    parent_config = RunConfig.from_dict(parent.config)
    start_generation = point.event.generation + 1
    total = generations or parent_config.generations
    if total <= start_generation:
        raise ValueError(
            f"the branch starts at generation {start_generation} (the merge came after "
            f"generation {start_generation - 1}); --generations, a count, must be larger than "
            f"{start_generation}, got {total}"
        )
    outside = [g for g in merge_at if not start_generation < g < total]
    if outside:  # a merge the branch would never reach: refused, never silently dropped
        raise ValueError(
            f"--merge-at {','.join(map(str, outside))}: the branch runs generations "
            f"{start_generation} … {total - 1}, so its merges (after that many generations) "
            f"lie in {start_generation + 1} … {total - 1}"
        )
    config = parent_config.replace(generations=total, merge_at=tuple(merge_at), **settings)
    run_id = store.create_run(
        name=f"{parent.name}-{point.event.rules_after}rules" if name is None else name,
        config=config.to_dict(),
        seed=parent.seed,
        initial_assignment=point.checkpoint.assignment,
        preset=parent.preset,
        branched_from_merge_id=merge_event_id,
    )
    with _holding(store, run_id, executor, close_executor, ended):
        spec = network_at(config, parent.seed, point.checkpoint)
        state = continued_state(config, parent.seed, point.checkpoint.state, switch=True)
        _evolve(store, run_id, config, parent.seed, spec, state, executor, listener)
    return run_id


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
            spec, state, merge_record = _merge(es, config, seed, spec, state)
            problem = EpisodeProblem.of_protocol(
                protocol, spec, body, config.episode_steps, config.port_version
            )
        record = GenerationRecord(
            generation=generation,
            fitness=evaluated.fitness,
            sigma=sigma,
            learning_rate=learning_rate,
            rule_count=_rule_count(spec, merge_record),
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
            listener(_report(run_id, config, record, told.nonfinite, merge_record))


@contextmanager
def _holding(
    store: RunStore, run_id: int, executor: Executor, close_executor: bool, ended: Ended | None
) -> Iterator[None]:
    """What this process does with a run it holds, from the commit that made it the holder to
    the run's last commit. Ctrl-C ends the run INTERRUPTED (resumable) and an error FAILED; a run
    deleted or taken over under it is not this process's to end, and is left as it is."""
    try:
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


def _merge(
    es: Optimizer, config: RunConfig, seed: int, spec: PolicySpec, state: State
) -> tuple[PolicySpec, State, MergeRecord]:
    """Halve the rule count with K-Means on the optimizer mean's rule table; the optimizer goes
    on from the centres (OpenES: Adam restarts; CMA-ES: a fresh pycma, :meth:`CMAES.resize`)."""
    width = spec.rule_width
    table = state.mean.reshape(spec.n_rules, width)
    target = max(1, spec.n_rules // 2)
    kmeans_seed = seeding.derive_seed(seed, Purpose.MERGE, state.generation)
    result = merge(table, spec.assignment, target, seed=kmeans_seed)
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


def _rule_count(spec: PolicySpec, merge_record: MergeRecord | None) -> int:
    """Rules in force during the generation (before its merge, if any)."""
    if spec.kind == "static":
        return 0
    if merge_record is not None:
        return len(merge_record.rule_table_before)
    return spec.n_rules


def _report(
    run_id: int,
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
    )


def _default_name(label: str, seed: int) -> str:
    return f"{label}-s{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
