"""Replay what a database stores on this install and compare it bit for bit (``antmorph verify``).

A stored result is only as good as the claim that it replays. Three kinds of check, each through
the very code that produced the result, never a re-implementation of it, and one of what the
store derives:

- **summaries**: every stored generation's summary columns (mean, max, min, std and non-finite
  count of its fitness) against its fitness vector
  (:func:`antmorph.store.admin.summary_differences`): they carry no checksum, the listings and
  curves are drawn from them, and a fitness edited in a generation no replay samples changes
  what they should be;
- **training**: generation ``g`` again from the ES state kept before it (the checkpoint after
  generation ``g - 1``, the run's initial state for generation 0, or the merge a branch started
  from), evaluated on the executor by :func:`antmorph.evolution.generation.evaluate_generation`,
  updated by the run's optimizer (its ``tell``: ``OpenES.tell``, ``CMAES.tell``, ...) and
  merged by the run loop's own merge when the schedule says so; compared: every individual's
  fitness, the generation's env-step total (the store keeps the total, not each individual's
  count), σ and lr, the rule count, and the optimizer's state after it (its bytes) when that
  state is kept. The run's last generation is
  always replayed: when the state before it is not kept (it usually is not: the rolling
  checkpoint is the state after it), the replay goes on from the last kept state before it,
  generation by generation, each compared on the way, and ends at the stored latest state;
- **merge**: the run loop's merge (:func:`antmorph.evolution.loop.merge_rules`, scikit-learn
  K-Means with the merge's seed) on the stored rule table before it; compared: the new rule
  table, the new assignment, the cluster sizes and the inertia;
- **evaluation**: a deterministic sample of stored evaluation episodes, spread across bodies,
  replayed by :class:`antmorph.evolution.evaluation.EvaluationProblem` with each episode's own seed;
  compared: score, steps and every reward term.

"Bit for bit" means equal float64 values (a NaN matches a NaN); ES states are compared as their
exact bytes. Everything is read in one snapshot before any replay starts, and nothing is written:
the reads run inside :meth:`RunStore.reading`, which refuses writes. Alongside, the versions
every session of the run recorded (start, resumes, branch) are set against this install's, so
that a difference comes with its likely cause.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any, TypeVar

import numpy as np

from antmorph.env.morphology import Morphology, by_name
from antmorph.evolution import external
from antmorph.evolution.checkpoints import OptimizerState, decode, decode_state, network_at
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import EpisodeProblem
from antmorph.evolution.es import ESState
from antmorph.evolution.evaluation import EvaluationItem, EvaluationProblem, episode_seed
from antmorph.evolution.generation import evaluate_generation
from antmorph.evolution.loop import continued_state, es_of, optimizer_of
from antmorph.evolution.loop import merge_rules as run_loop_merge
from antmorph.evolution.loop import rules_in_force as run_loop_rule_count
from antmorph.evolution.protocols import get_protocol
from antmorph.exec import Executor
from antmorph.policies import PolicySpec
from antmorph.store import (
    Checkpoint,
    EvaluationEpisode,
    GenerationCurves,
    MergeEvent,
    RunInfo,
    RunStore,
    collect_provenance,
)
from antmorph.store.admin import SUMMARY_COLUMNS, summary_differences
from antmorph.store.provenance import cpu_info

DEFAULT_GENERATIONS = 3
"""Training generations replayed per run unless ``--generations`` says otherwise, spread over
those replayable from a kept state: the first, the last such and one between (each a whole
population of episodes). The run's last generation is replayed besides (:func:`_to_the_last`)."""

DEFAULT_EPISODES = 5
"""Stored evaluation episodes replayed per run unless ``--episodes`` says otherwise."""

COMPARED_PACKAGES = ("antmorph", "mujoco", "numpy", "numba", "scikit-learn", "python")
"""What can change a replayed number: the physics, the arithmetic, the JIT, K-Means, the code."""

REWARD_TERMS = ("alive", "progress", "electricity", "joints_at_limit", "feet_collision")

SHOWN_DIFFERENCES = 2
"""Differences a check's line spells out with both values; the rest it names."""

OK, DIFFERS, SKIPPED = "ok", "DIFFERS", "skipped"

T = TypeVar("T")


# -- what a check found ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Difference:
    """One compared quantity that does not replay: the first differing element, and how many."""

    what: str  # "fitness", "env steps", "ES state", "score", …
    stored: Any
    replayed: Any
    index: int | None = None  # the first differing element of a vector
    count: int = 1  # how many elements differ
    size: int = 1  # of how many

    def describe(self) -> str:
        where = self.what if self.index is None else f"{self.what}[{self.index}]"
        line = f"{where}: stored {_show(self.stored)} replayed {_show(self.replayed)}"
        if self.count > 1:
            line += f" ({self.count} of {self.size} differ)"
        return line

    def to_json(self) -> dict[str, Any]:
        return {
            "what": self.what,
            "index": self.index,
            "stored": _json_value(self.stored),
            "replayed": _json_value(self.replayed),
            "count": self.count,
            "size": self.size,
        }


@dataclass(frozen=True)
class Check:
    """One replay and its verdict: ``ok``, ``DIFFERS`` or ``skipped`` (with the reason)."""

    kind: str  # training | merge | evaluation
    label: str  # "generation 12", "standard #3"
    compared: tuple[str, ...] = ()
    differences: tuple[Difference, ...] = ()
    note: str = ""  # where the replay started, which checkpoint, …
    skipped: str | None = None
    generation: int | None = None

    @property
    def status(self) -> str:
        if self.skipped is not None:
            return SKIPPED
        return DIFFERS if self.differences else OK

    def describe(self) -> str:
        """The check's line: kind, what, verdict, and what was compared or what differs."""
        if self.status == SKIPPED:
            detail = self.skipped
        elif self.status == DIFFERS:
            shown, rest = self.differences[:SHOWN_DIFFERENCES], self.differences[SHOWN_DIFFERENCES:]
            detail = "; ".join(d.describe() for d in shown)
            if rest:
                detail += f"; {', '.join(d.what for d in rest)} differ too"
        else:
            detail = ", ".join(self.compared)
        if self.note:
            detail = f"{detail} ({self.note})"
        return f"{self.kind:<11} {self.label:<22} {self.status:<8} {detail}"

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "label": self.label,
            "generation": self.generation,
            "status": self.status.lower(),
            "compared": list(self.compared),
            "differences": [d.to_json() for d in self.differences],
            "note": self.note or None,
            "skipped": self.skipped,
        }


# -- provenance: what the run recorded against this install --------------------------------------


@dataclass(frozen=True)
class Session:
    """One process that wrote the run (its start, a resume, a branch) and what it ran on."""

    kind: str  # start | resume | branch
    at: float | None
    generation: int | None  # the first generation it computed
    provenance: dict[str, Any]


@dataclass(frozen=True)
class Environment:
    """What a provenance record says about the software and machine, as verify compares it."""

    versions: dict[str, str | None]  # None: recorded as missing; absent: not recorded
    blas: tuple[str, ...] | None  # "openblas 0.3.27 (Haswell)"; None: not recorded
    cpu_model: str | None
    cpu_flags: tuple[str, ...] | None
    machine: str | None
    source: str | None  # the antmorph checkout's commit ("fe09b68", "fe09b68+dirty")

    @classmethod
    def of(cls, provenance: dict[str, Any]) -> Environment:
        cpu = provenance.get("cpu") or {}
        pools = provenance.get("threadpools")
        return cls(
            versions=dict(provenance.get("versions") or {}),
            blas=None if pools is None else _blas(pools),
            cpu_model=cpu.get("model"),
            cpu_flags=None if cpu.get("flags") is None else tuple(sorted(cpu["flags"])),
            machine=provenance.get("machine"),
            source=_source(provenance.get("git")),
        )

    def describe(self) -> str:
        versions = ", ".join(
            f"{name} {self.versions[name] or 'missing'}"
            if name in self.versions
            else f"{name} not recorded"
            for name in COMPARED_PACKAGES
        )
        blas = "not recorded" if self.blas is None else ", ".join(self.blas) or "none"
        cpu = self.cpu_model or "not recorded"
        flags = "" if self.cpu_flags is None else f", {len(self.cpu_flags)} flags"
        return f"{versions}; BLAS {blas}; CPU {cpu}{flags} ({self.machine or '?'})"

    def unrecorded(self) -> list[str]:
        """What verify compares that this record does not hold (older antmorphs kept less)."""
        missing = [name for name in COMPARED_PACKAGES if name not in self.versions]
        if self.blas is None:
            missing.append("BLAS")
        if self.cpu_model is None and self.cpu_flags is None:
            missing.append("CPU")
        return missing

    def to_json(self) -> dict[str, Any]:
        return {
            "versions": {name: self.versions.get(name) for name in COMPARED_PACKAGES},
            "blas": None if self.blas is None else list(self.blas),
            "cpu_model": self.cpu_model,
            "cpu_flags": None if self.cpu_flags is None else len(self.cpu_flags),
            "machine": self.machine,
            "source": self.source,
            "unrecorded": self.unrecorded(),
        }

    def differences(self, here: Environment) -> list[tuple[str, str, str]]:
        """(what, recorded, here) for everything recorded that this install has otherwise."""
        found = []
        for name in COMPARED_PACKAGES:
            if name in self.versions and self.versions[name] != here.versions.get(name):
                found.append((name, str(self.versions[name]), str(here.versions.get(name))))
        if self.blas is not None and here.blas is not None:  # one the run had and this lacks
            # (not the other way round: scikit-learn brings its own BLAS once a merge loads it)
            missing = [blas for blas in self.blas if blas not in here.blas]
            if missing:
                found.append(("BLAS", ", ".join(missing), ", ".join(here.blas) or "none"))
        if self.source and here.source and self.source != here.source:
            found.append(("source", self.source, here.source))
        if self.machine and here.machine and self.machine != here.machine:
            found.append(("machine", self.machine, here.machine))
        if self.cpu_model and here.cpu_model and self.cpu_model != here.cpu_model:
            found.append(("CPU model", self.cpu_model, here.cpu_model))
        if self.cpu_flags is not None and here.cpu_flags is not None:
            missing = sorted(set(self.cpu_flags) - set(here.cpu_flags))
            extra = sorted(set(here.cpu_flags) - set(self.cpu_flags))
            if missing or extra:
                found.append(
                    (
                        "CPU flags",
                        _flag_list("missing here", missing),
                        _flag_list("new here", extra),
                    )
                )
        return found


def this_install() -> dict[str, Any]:
    """The provenance a run started here now records (numba's version and the CPU added should
    the store's record lack them)."""
    # The BLAS libraries listed are those loaded in the process at that moment: a run's master
    # has scipy's own OpenBLAS loaded by the time it records (scikit-learn, the statistics),
    # this process may not have yet, and the two would read as a BLAS change that is none.
    import scipy.linalg  # noqa: F401

    provenance = collect_provenance()
    versions = dict(provenance.get("versions") or {})
    if "numba" not in versions:
        versions["numba"] = _package_version("numba")
    return {**provenance, "versions": versions, "cpu": provenance.get("cpu") or cpu_info()}


def sessions_of(store: RunStore, run: RunInfo) -> list[Session]:
    """Every session that wrote the run, oldest first; the run's own provenance (its start)
    where the store keeps no history."""
    history = getattr(store, "provenance_history", None)
    if history is not None:
        records = history(run.id)
        if records:
            return [Session(r.kind, r.at, r.generation, dict(r.provenance)) for r in records]
    kind = "branch" if run.branched_from_merge_id is not None else "start"
    return [Session(kind, run.created_at, None, dict(run.provenance or {}))]


# -- the plan: everything a replay needs, read in one snapshot -----------------------------------


@dataclass(frozen=True)
class Overrides:
    """Settings forced on the replay instead of the run's own (to see what a change does)."""

    port_version: int | None = None
    training_protocol: str | None = None

    def apply(self, config: RunConfig) -> RunConfig:
        changes = {f.name: getattr(self, f.name) for f in fields(self)}
        changes = {name: value for name, value in changes.items() if value is not None}
        return config.replace(**changes) if changes else config

    def describe(self, config: RunConfig) -> list[str]:
        return [
            f"{f.name.replace('_', ' ')} {getattr(self, f.name)} forced "
            f"(the run's: {getattr(config, f.name)})"
            for f in fields(self)
            if getattr(self, f.name) is not None
        ]


@dataclass(frozen=True, eq=False)
class TrainingReplay:
    """Generation ``generation`` from the state before it, and what the store has for it.
    ``spec`` and ``state`` are ``None`` where no state before it is kept: the replay then goes
    on from its replay of the generation before (the plan's previous item)."""

    generation: int
    source: str
    spec: PolicySpec | None
    state: OptimizerState | None
    fitness: np.ndarray
    env_steps: int
    sigma: float
    learning_rate: float
    rule_count: int
    after: Checkpoint | None  # the stored ES state after the generation, if kept


@dataclass(frozen=True, eq=False)
class MergeReplay:
    """A stored merge with the assignment before it and the one it stored."""

    event: MergeEvent
    before: np.ndarray
    after: np.ndarray


@dataclass(frozen=True, eq=False)
class EpisodeReplay:
    episode: EvaluationEpisode
    generation: int
    max_steps: int
    checkpoint: Checkpoint


@dataclass(frozen=True, eq=False)
class RunPlan:
    run: RunInfo
    config: RunConfig  # the run's, with the overrides applied
    forced: tuple[str, ...]
    summaries: Check | None  # the stored generations' summary columns, checked from the snapshot
    training: tuple[TrainingReplay, ...]
    merges: tuple[MergeReplay, ...]
    episodes: tuple[EpisodeReplay, ...]
    skipped: tuple[Check, ...]
    sessions: tuple[Session, ...]
    here: dict[str, Any]  # this install's provenance, taken as a run takes it: before any work

    @property
    def size(self) -> int:
        """Checks to run (for progress)."""
        return len(self.training) + len(self.merges) + len(self.episodes)


def plan_run(
    store: RunStore,
    run_ref: int | str,
    *,
    generations: int = DEFAULT_GENERATIONS,
    episodes: int = DEFAULT_EPISODES,
    overrides: Overrides = Overrides(),  # noqa: B008 (frozen, never changed)
) -> RunPlan:
    """What to replay for a run, read in one snapshot of ``store``; nothing is written."""
    with store.reading():
        run = store.get_run(run_ref)
        external.refuse(run, "verify")
        stored_config = RunConfig.from_dict(run.config)
        config = overrides.apply(stored_config)
        kept = store.kept_checkpoints(run.id)
        start = _starting_point(store, run)
        curves = store.generations(run.id)
        training, unreplayable = _training_plan(
            run, stored_config, curves, kept, start, generations
        )
        merges = _merge_plan(store, run, stored_config)
        sampled, skipped = _episode_plan(store, run, kept, start, episodes)
        sessions = sessions_of(store, run)
    return RunPlan(
        run,
        config,
        tuple(overrides.describe(stored_config)),
        _summaries(curves),
        tuple(training),
        tuple(merges),
        tuple(sampled),
        (*unreplayable, *skipped),
        tuple(sessions),
        this_install(),
    )


@dataclass(frozen=True, eq=False)
class _Start:
    """Where the run's first generation began: its initial state, or a branch's merge."""

    generation: int
    source: str
    checkpoint: Checkpoint | None


def _starting_point(store: RunStore, run: RunInfo) -> _Start:
    if run.branched_from_merge_id is None:
        return _Start(0, "from the run's initial state", None)
    point = store.get_merge_event(run.branched_from_merge_id)
    return _Start(
        point.checkpoint.generation + 1,
        f"from merge event {point.event.id} it branched from",
        point.checkpoint,
    )


def _summaries(curves: GenerationCurves) -> Check | None:
    """Every stored generation's summary columns against its fitness vector; ``None`` for a
    run with no generation."""
    if not curves.generation.size:
        return None
    differences = []
    for i, generation in enumerate(curves.generation):
        stored = {column: getattr(curves, column)[i].item() for column in SUMMARY_COLUMNS}
        for column, value, derived in summary_differences(curves.fitness[i], stored):
            differences.append(Difference(f"generation {generation} {column}", value, derived))
    first, last = int(curves.generation[0]), int(curves.generation[-1])
    differing = [int(d.what.split()[1]) for d in differences]
    return Check(
        "summaries",
        f"generation {first}" if first == last else f"generations {first}–{last}",
        (f"mean, max, min, std and non-finite count of {curves.generation.size} fitness vectors",),
        tuple(differences),
        note="each recomputed from its stored fitness vector",
        generation=differing[0] if differing else None,
    )


def _training_plan(
    run: RunInfo,
    config: RunConfig,
    curves: GenerationCurves,
    kept: dict[int, Checkpoint],
    start: _Start,
    count: int,
) -> tuple[list[TrainingReplay], list[Check]]:
    """``count`` generations spread over those that can be replayed (each one after a kept
    checkpoint, or the run's start, and stored itself), and the run's last generation
    (:func:`_to_the_last`); a skipped check if the last cannot be reached."""
    if count == 0:
        return [], []
    row = {int(g): i for i, g in enumerate(curves.generation)}
    starts = {start.generation: (start.source, start.checkpoint)}
    for generation, saved in sorted(kept.items()):
        starts.setdefault(
            generation + 1, (f"from the checkpoint after generation {generation}", saved)
        )
    replayable = sorted(g for g in starts if g in row)
    chain = _to_the_last(replayable, row)
    skipped = []
    if row and not chain:
        last = max(row)
        skipped.append(
            Check(
                "training",
                f"generation {last}",
                generation=last,
                skipped=f"no kept state before generation {last} from which every generation "
                "up to it is stored",
            )
        )
    plans = []
    for generation in sorted(set(spread(replayable, count)) | set(chain)):
        i = row[generation]
        if generation in starts:
            source, checkpoint = starts[generation]
            spec = network_at(config, run.seed, checkpoint)
            if checkpoint is None:  # what loop.start begins from
                state = optimizer_of(config, run.seed).init(
                    spec.num_params, init_std=config.init_std
                )
            else:  # a branch's first generation: what loop.branch begins from
                switch = checkpoint.run_id != run.id
                state = continued_state(config, run.seed, checkpoint.state, switch=switch)
        else:  # in the chain to the last: from the replay of the generation before
            source = f"continued from the replay of generation {generation - 1}"
            spec, state = None, None
        plans.append(
            TrainingReplay(
                generation,
                source,
                spec,
                state,
                curves.fitness[i].copy(),
                int(curves.env_steps[i]),
                float(curves.sigma[i]),
                float(curves.learning_rate[i]),
                int(curves.rule_count[i]),
                kept.get(generation),
            )
        )
    return plans, skipped


def _to_the_last(replayable: Sequence[int], row: dict[int, int]) -> list[int]:
    """The generations from the last replayable one up to the run's last generation: replayed
    one after the other, each from the replay before it, they end in the run's latest state.
    Usually just the last, or the last two (the rolling checkpoint is the state after the last
    generation, the one before it is kept only every ``checkpoint_every`` generations and at a
    merge); empty where a missing generation row breaks every such chain."""
    if not row:
        return []
    last = max(row)
    for first in reversed(replayable):
        chain = list(range(first, last + 1))
        if all(g in row for g in chain):
            return chain
    return []


def _merge_plan(store: RunStore, run: RunInfo, config: RunConfig) -> list[MergeReplay]:
    """Every merge of the run, with the assignment in force before it: the previous merge's, or
    the one the run began with (the random one drawn from its seed, or its branch point's)."""
    if config.model == "static":
        return []
    if run.branched_from_merge_id is None:
        before = config.policy_spec(run.seed).assignment
    else:
        before = store.get_merge_event(run.branched_from_merge_id).checkpoint.assignment
    plans = []
    for event in store.merge_events(run.id):
        after = store.get_merge_event(event.id).checkpoint.assignment
        assert before is not None and after is not None  # a network with rules has assignments
        plans.append(MergeReplay(event, before, after))
        before = after
    return plans


def _episode_plan(
    store: RunStore,
    run: RunInfo,
    kept: dict[int, Checkpoint],
    start: _Start,
    count: int,
) -> tuple[list[EpisodeReplay], list[Check]]:
    """``count`` stored episodes spread across bodies (see :func:`spread`), and a skipped line
    for each kind of episode that cannot be replayed."""
    checkpoints = dict(kept)
    if start.checkpoint is not None:
        checkpoints.setdefault(start.checkpoint.generation, start.checkpoint)
    groups: dict[tuple, list[EpisodeReplay]] = {}
    seen: set[tuple] = set()
    unknown_length, not_kept = 0, set()
    for batch in store.evaluations(run.id):
        for episode in batch.episodes:
            key = (
                batch.generation,
                batch.max_steps,
                episode.body_key,
                episode.task,
                episode.episode,
            )
            if key in seen:
                continue
            seen.add(key)
            if batch.max_steps is None:
                unknown_length += 1
            elif batch.generation not in checkpoints:
                not_kept.add(batch.generation)
            else:
                group = groups.setdefault(key[:4], [])
                group.append(
                    EpisodeReplay(
                        episode, batch.generation, batch.max_steps, checkpoints[batch.generation]
                    )
                )
    for group in groups.values():
        group.sort(key=lambda replay: replay.episode.episode)
    skipped = []
    if unknown_length and count:
        skipped.append(
            Check(
                "evaluation",
                f"{unknown_length} episodes",
                skipped="stored before schema 2, which did not record their episode length",
            )
        )
    for generation in sorted(not_kept) if count else ():
        skipped.append(
            Check(
                "evaluation",
                f"generation {generation}",
                generation=generation,
                skipped=f"the ES mean of generation {generation} is no longer kept (the run "
                "went on after it was evaluated)",
            )
        )
    return spread_across(list(groups.values()), count), skipped


def spread(items: Sequence[T], count: int) -> list[T]:
    """``count`` of ``items`` evenly spaced, first and last included (all of them if fewer)."""
    if count >= len(items):
        return list(items)
    if count == 1:
        return [items[len(items) // 2]]
    positions = sorted({round(k * (len(items) - 1) / (count - 1)) for k in range(count)})
    return [items[p] for p in positions]


def spread_across(groups: Sequence[Sequence[T]], count: int) -> list[T]:
    """``count`` items from groups (bodies): one from each of ``count`` evenly spaced groups, in
    each group its items in order; with more items asked than groups, round after round."""
    chosen: list[T] = []
    depth = 0
    while len(chosen) < count:
        available = [group for group in groups if depth < len(group)]
        if not available:
            break
        need = count - len(chosen)
        if need < len(available):
            available = [available[k * len(available) // need] for k in range(need)]
        chosen.extend(group[depth] for group in available)
        depth += 1
    return chosen


# -- the replays ----------------------------------------------------------------------------------

Progress = Callable[[int, int, str], None]
"""Called with (checks done, checks planned, what runs next)."""


@dataclass(frozen=True, eq=False)
class RunVerification:
    """Every check of one run, its sessions, and how this install differs from each."""

    run: RunInfo
    checks: tuple[Check, ...]
    sessions: tuple[Session, ...]
    here: Environment
    forced: tuple[str, ...] = ()

    @property
    def differs(self) -> bool:
        return any(check.status == DIFFERS for check in self.checks)

    @property
    def replayed(self) -> int:
        return sum(check.status != SKIPPED for check in self.checks)

    def session_differences(self) -> list[tuple[Session, list[tuple[str, str, str]]]]:
        return [(s, Environment.of(s.provenance).differences(self.here)) for s in self.sessions]

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.run.id,
            "name": self.run.name,
            "verdict": "differs" if self.differs else "ok",
            "forced": list(self.forced),
            "checks": [check.to_json() for check in self.checks],
            "provenance": {
                "sessions": [
                    {
                        "kind": s.kind,
                        "at": s.at,
                        "generation": s.generation,
                        "environment": Environment.of(s.provenance).to_json(),
                        "differences_here": [
                            dict(zip(("what", "recorded", "here"), d)) for d in found
                        ],
                    }
                    for s, found in self.session_differences()
                ],
                "this_install": self.here.to_json(),
            },
        }


def replay(
    plan: RunPlan, executor: Executor, *, progress: Progress | None = None
) -> RunVerification:
    """Run every check of ``plan`` on ``executor`` (training and evaluation episodes on every
    worker, merges one per worker) and compare with what was stored."""
    done = 0

    def advance(step: int, upcoming: str) -> None:
        nonlocal done
        done += step
        if progress is not None:
            progress(done, plan.size, upcoming)

    checks: list[Check] = [] if plan.summaries is None else [plan.summaries]
    advance(0, "training")
    carried = None  # the spec and state after the previous replay, for the next to go on from
    for item in plan.training:
        check, carried = _replay_training(plan, item, executor, carried)
        checks.append(check)
        advance(1, "training")
    if plan.merges:
        checks.extend(_replay_merges(plan, executor))
        advance(len(plan.merges), "evaluation")
    for group in _by_problem(plan.episodes):
        checks.extend(_replay_episodes(plan, group, executor))
        advance(len(group), "evaluation")
    checks.extend(plan.skipped)
    here = Environment.of(plan.here)
    return RunVerification(plan.run, tuple(checks), plan.sessions, here, plan.forced)


def _replay_training(
    plan: RunPlan,
    item: TrainingReplay,
    executor: Executor,
    carried: tuple[PolicySpec, OptimizerState] | None,
) -> tuple[Check, tuple[PolicySpec, OptimizerState]]:
    """One generation as ``loop._evolve`` computes it, compared with the store; from the state
    kept before it, or from ``carried`` (the previous replay's spec and state) where none is.
    Returns the check and the spec and state after the generation."""
    config, seed = plan.config, plan.run.seed
    es = optimizer_of(config, seed)
    protocol = get_protocol(config.training_protocol)
    if item.state is not None:
        assert item.spec is not None  # kept with the state
        spec, before = item.spec, item.state
    else:
        assert carried is not None  # no state kept before it: the previous replay's goes on
        spec, before = carried
    problem = EpisodeProblem.of_protocol(
        protocol,
        spec,
        by_name(config.morphology),
        config.episode_steps,
        config.port_version,
    )
    evaluated = evaluate_generation(executor, es, before, problem)
    state, merge_record = es.tell(before, evaluated.fitness).state, None
    if item.generation + 1 in config.merge_at:
        spec, state, merge_record = run_loop_merge(es, config, seed, spec, state)
    differences = [
        *_vector_difference("fitness", item.fitness, evaluated.fitness),
        *_scalar_difference("env steps", item.env_steps, int(evaluated.steps.sum())),
        *_scalar_difference("σ", item.sigma, before.sigma),
        *_scalar_difference("lr", item.learning_rate, before.learning_rate),
        *_scalar_difference("rules", item.rule_count, run_loop_rule_count(spec, merge_record)),
    ]
    compared = [f"{item.fitness.size} fitnesses", "env steps", "σ and lr", "rule count"]
    if item.after is not None:
        differences += _state_difference(decode_state(item.after.state), state)
        compared.append(state.label)
        if item.after.assignment is not None and spec.assignment is not None:
            differences += _array_difference("assignment", item.after.assignment, spec.assignment)
            compared.append("assignment")
    note = item.source if item.after is not None else f"{item.source}; the state after is not kept"
    check = Check(
        "training",
        f"generation {item.generation}",
        tuple(compared),
        tuple(differences),
        note=note,
        generation=item.generation,
    )
    return check, (spec, state)


@dataclass(frozen=True)
class MergeJob:
    """One merge to redo on a worker: the rule table before it and the network it belonged to."""

    config: RunConfig
    seed: int
    spec: PolicySpec
    table: np.ndarray
    generation: int


@dataclass(frozen=True)
class MergeProblem:
    """Worker side of the merge check: the run loop's merge on a stored rule table."""

    key: str = "verify-merge"

    def build(self) -> Callable[[None, MergeJob], Any]:
        return _redo_merge


def _redo_merge(_payload: None, job: MergeJob):
    """``loop.merge_rules`` on the stored table: the state it merges is the ES mean after the
    merge's generation (its rule table, and the generation counter the K-Means seed comes from).
    The merge record reads nothing else, whatever the run's optimizer: an OpenES state, the
    cheapest to make, carries them."""
    config = job.config
    mean = np.asarray(job.table, dtype=float).ravel()
    zeros = np.zeros_like(mean)
    state = ESState(
        mean,
        zeros,
        zeros.copy(),
        0,
        config.es.sigma_init,
        config.es.learning_rate,
        job.generation + 1,
    )
    _, _, record = run_loop_merge(es_of(config, job.seed), config, job.seed, job.spec, state)
    return record


def _replay_merges(plan: RunPlan, executor: Executor) -> list[Check]:
    config, seed = plan.config, plan.run.seed
    initial = config.policy_spec(seed)
    jobs = [
        MergeJob(
            config,
            seed,
            initial.with_rules(item.event.rules_before, item.before),
            item.event.rule_table_before,
            item.event.generation,
        )
        for item in plan.merges
    ]
    records = executor.map(MergeProblem(), None, jobs)
    checks = []
    for item, record in zip(plan.merges, records):
        event = item.event
        differences = [
            *_scalar_difference("rules", event.rules_after, len(record.rule_table_after)),
            *_array_difference("rule table", event.rule_table_after, record.rule_table_after),
            *_array_difference("assignment", item.after, record.assignment),
            *_array_difference("cluster sizes", event.cluster_sizes, record.cluster_sizes),
            *_scalar_difference("inertia", event.inertia, record.inertia),
        ]
        checks.append(
            Check(
                "merge",
                f"generation {event.generation}",
                (
                    f"{event.rules_before} → {event.rules_after} rules",
                    "rule table",
                    "assignment",
                    "cluster sizes",
                    "inertia",
                ),
                tuple(differences),
                generation=event.generation,
            )
        )
    return checks


def _by_problem(episodes: Sequence[EpisodeReplay]) -> list[list[EpisodeReplay]]:
    """Episodes that share an ES mean and an episode length: one executor call each."""
    groups: dict[tuple[int, int], list[EpisodeReplay]] = {}
    for item in episodes:
        groups.setdefault((item.generation, item.max_steps), []).append(item)
    return list(groups.values())


def _replay_episodes(
    plan: RunPlan, group: Sequence[EpisodeReplay], executor: Executor
) -> list[Check]:
    """Stored evaluation episodes of one ES mean replayed as ``evaluate_run`` ran them."""
    config, seed = plan.config, plan.run.seed
    first = group[0]
    spec, mean = decode(config, seed, first.checkpoint)
    problem = EvaluationProblem.of(spec, first.max_steps, config.port_version)
    items = []
    for item in group:
        episode = item.episode
        body = Morphology.from_stored(episode.ankles, episode.morphology, episode.body_parameters)
        seed_of = episode_seed(seed, body, episode.episode)
        items.append(EvaluationItem(body, episode.episode, seed_of))
    results = executor.map(problem, mean, items)
    checks = []
    for item, result in zip(group, results):
        stored = item.episode
        differences = [
            *_scalar_difference("score", stored.score, result.score),
            *_scalar_difference("steps", stored.steps, result.steps),
            *(
                d
                for term in REWARD_TERMS
                for d in _scalar_difference(term, getattr(stored, term), getattr(result, term))
            ),
        ]
        if stored.task is not None:
            differences += _scalar_difference("task", stored.task, result.task)
        checks.append(
            Check(
                "evaluation",
                f"{stored.morphology} #{stored.episode}",
                ("score", "steps", "reward terms"),
                tuple(differences),
                note=f"ES mean of generation {item.generation}, {item.max_steps} steps",
                generation=item.generation,
            )
        )
    return checks


# -- comparisons ----------------------------------------------------------------------------------


def same(a: Any, b: Any) -> bool:
    """Equal values, a NaN matching a NaN (SQLite keeps a NaN as NULL, read back as NaN)."""
    if isinstance(a, float) or isinstance(b, float):
        a, b = float(a), float(b)
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def _scalar_difference(what: str, stored: Any, replayed: Any) -> list[Difference]:
    return [] if same(stored, replayed) else [Difference(what, stored, replayed)]


def _vector_difference(what: str, stored: np.ndarray, replayed: np.ndarray) -> list[Difference]:
    stored, replayed = np.asarray(stored, dtype=float), np.asarray(replayed, dtype=float)
    if stored.shape != replayed.shape:
        return [Difference(f"{what} count", stored.size, replayed.size)]
    unequal = ~((stored == replayed) | (np.isnan(stored) & np.isnan(replayed)))
    (where,) = np.nonzero(unequal)
    if where.size == 0:
        return []
    first = int(where[0])
    return [
        Difference(
            what,
            float(stored[first]),
            float(replayed[first]),
            first,
            int(where.size),
            int(stored.size),
        )
    ]


def _array_difference(what: str, stored: np.ndarray, replayed: np.ndarray) -> list[Difference]:
    stored, replayed = np.asarray(stored), np.asarray(replayed)
    if stored.shape != replayed.shape:
        return [Difference(f"{what} shape", stored.shape, replayed.shape)]
    flat_stored, flat_replayed = stored.ravel(), replayed.ravel()
    if stored.dtype.kind == "f" or replayed.dtype.kind == "f":
        found = _vector_difference(what, flat_stored, flat_replayed)
    else:
        (where,) = np.nonzero(flat_stored != flat_replayed)
        found = (
            []
            if where.size == 0
            else [
                Difference(
                    what,
                    int(flat_stored[where[0]]),
                    int(flat_replayed[where[0]]),
                    int(where[0]),
                    int(where.size),
                    int(flat_stored.size),
                )
            ]
        )
    return found


def _state_difference(stored: OptimizerState, replayed: OptimizerState) -> list[Difference]:
    """The optimizer state's bytes; when they differ, the first part that does, and both
    hashes."""
    if stored.to_bytes() == replayed.to_bytes():
        return []
    label = stored.label
    stored_parts, replayed_parts = stored.parts(), replayed.parts()
    for part in stored_parts:
        a, b = stored_parts[part], replayed_parts.get(part)
        if b is None or np.shape(a) != np.shape(b):
            # np.shape(None) is (), which numpy's stubs do not allow for
            return [Difference(f"{label} {part}", np.shape(a), np.shape(b))]  # type: ignore[arg-type]
        what = f"{label} {part}"
        if np.ndim(a):
            found = _vector_difference(what, np.ravel(a), np.ravel(b))
        else:
            found = _scalar_difference(what, a, b)
        if found:
            return found
    return [Difference(f"{label} sha256", _sha(stored), _sha(replayed))]


def _sha(state: OptimizerState) -> str:
    return hashlib.sha256(state.to_bytes()).hexdigest()[:16]


def _show(value: Any) -> str:
    """Floats with every digit that tells them apart (``repr``), the rest as text."""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _json_value(value: Any) -> Any:
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else str(float(value))
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, tuple):
        return list(value)
    return value


def _blas(pools: list[dict[str, Any]]) -> tuple[str, ...]:
    """Each BLAS threadpoolctl found, as 'openblas 0.3.27 (Haswell)' (thread counts left out:
    workers pin them to one)."""
    found = set()
    for pool in pools:
        if pool.get("user_api") != "blas":
            continue
        text = f"{pool.get('internal_api')} {pool.get('version')}"
        if pool.get("architecture"):
            text += f" ({pool['architecture']})"
        found.add(text)
    return tuple(sorted(found))


def _source(git: Any) -> str | None:
    """The checkout's commit as provenance records it, or ``None`` (not run from a checkout)."""
    if not isinstance(git, dict) or not git.get("commit"):
        return None
    return str(git["commit"])[:7] + ("+dirty" if git.get("dirty") else "")


def _flag_list(label: str, flags: list[str]) -> str:
    if not flags:
        return f"none {label}"
    shown = ", ".join(flags[:8]) + (", …" if len(flags) > 8 else "")
    return f"{len(flags)} {label}: {shown}"


def _package_version(name: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None
