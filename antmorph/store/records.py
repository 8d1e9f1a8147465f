"""What goes into the store and what comes out: plain, immutable values.

Reads return these rather than ORM objects, so nothing lazy-loads after its session has closed
(no hidden N+1 queries, no detached-instance errors in reports). Records that hold arrays compare
by identity (``eq=False``): element-wise array equality has no single truth value.
"""

from __future__ import annotations

import hashlib
import json
import statistics
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np


class RunStatus(str, Enum):
    """What the run's own process last said about it."""

    RUNNING = "RUNNING"
    FINISHED = "FINISHED"
    FAILED = "FAILED"
    INTERRUPTED = "INTERRUPTED"


STALE = "STALE"
"""The derived state of a RUNNING run whose process died (SIGKILL, power cut, OOM): its holder is
gone from this host, or, held on another host, its heartbeat is older than the grace period. It
can be resumed at once."""

EpisodeKey = tuple[tuple[Any, ...], str | None, int]
"""(body, task, episode index): what an episode is stored once per (``EvaluationEpisode.key``)."""


@dataclass(frozen=True, eq=False)
class GenerationRecord:
    """One generation as the run loop reports it; the store derives the fitness summaries."""

    generation: int
    fitness: np.ndarray
    sigma: float
    learning_rate: float
    rule_count: int
    env_steps: int
    wall_time_s: float


@dataclass(frozen=True, eq=False)
class MergeRecord:
    """A merge done in the generation it is recorded with (the checkpoint is post-merge)."""

    rule_table_before: np.ndarray
    rule_table_after: np.ndarray
    assignment: np.ndarray
    inertia: float
    cluster_sizes: np.ndarray


@dataclass(frozen=True)
class EvaluationEpisode:
    """One evaluation episode: score, summed reward terms, length."""

    morphology: str
    ankles: tuple[float, float, float, float]
    episode: int
    score: float
    alive: float
    progress: float
    electricity: float
    joints_at_limit: float
    feet_collision: float
    steps: int
    task: str | None = None  # walk (training reward) or distance; None only before schema 2
    body_parameters: str | None = None
    """The body's parameters beyond its ankles as JSON text (thighs, masses, gears: only those
    that differ from the standard body); None for a body given by its ankles alone, as every
    body was before schema 6."""

    @property
    def body_key(self) -> tuple[Any, ...]:
        """What identifies the body: its ankles, then its other parameters' text if it has any
        (``Morphology.key`` of the body it ran on)."""
        ankles = tuple(self.ankles)
        return ankles if self.body_parameters is None else (*ankles, self.body_parameters)

    @property
    def key(self) -> EpisodeKey:
        """(body, task, episode index): what an episode is stored once per, for one ES mean and
        episode length."""
        return self.body_key, self.task, self.episode


@dataclass(frozen=True)
class RunInfo:
    id: int
    name: str
    preset: str | None
    config: dict[str, Any]
    config_hash: str
    seed: int
    status: RunStatus
    created_at: float
    started_at: float
    ended_at: float | None
    heartbeat_at: float
    provenance: dict[str, Any]
    parent_run_id: int | None
    branched_from_merge_id: int | None
    is_stale: bool
    holder: str | None = None  # "pid@host" of the process that last held it
    tags: tuple[str, ...] = ()
    note: str | None = None

    @property
    def state(self) -> str:
        """The status, or ``STALE`` for a RUNNING run whose process died."""
        return STALE if self.is_stale else self.status.value


SESSION_KINDS = ("start", "resume", "branch")
"""How a process began writing a run: ``start`` (a new run), ``resume`` or ``branch`` (a new run
that continues from another's merge)."""


@dataclass(frozen=True)
class ProvenanceRecord:
    """One process's stint on a run: how it began (:data:`SESSION_KINDS`), when, the first
    generation it computed, and the software and machine it ran on
    (:func:`antmorph.store.provenance.collect_provenance`)."""

    kind: str
    at: float
    generation: int
    provenance: dict[str, Any]


PACE_GENERATIONS = 10
"""A run's pace: the median wall time of its last ten stored generations; a running run's ETA
is the generations it has left at that pace (`runs`, `show` and the dashboard alike). The
median, not the mean: a merge's K-Means, a kept checkpoint or a resume's first generation takes
longer once, and a mean would carry that into ten ETAs in a row."""


def seconds_per_generation(wall_times_s: Iterable[float | None]) -> float | None:
    """The pace from a run's latest generations' wall times (oldest first; of the last
    PACE_GENERATIONS, those that took any time), or None when none did."""
    times = [float(t) for t in list(wall_times_s)[-PACE_GENERATIONS:] if t is not None and t > 0]
    return statistics.median(times) if times else None


@dataclass(frozen=True)
class RunSummary:
    """A run as listings show it."""

    run: RunInfo
    last_generation: int | None
    best_mean_fitness: float | None
    seconds_per_generation: float | None = None
    """Its pace, for a run whose process is training it (RUNNING, not STALE); else None."""

    @property
    def eta_s(self) -> float | None:
        """About how long the generations it has left take at its pace (None unless it trains)."""
        total = self.run.config.get("generations") if isinstance(self.run.config, dict) else None
        done = 0 if self.last_generation is None else self.last_generation + 1
        if self.seconds_per_generation is None or not isinstance(total, int) or done >= total:
            return None
        return self.seconds_per_generation * (total - done)


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """What an exact resume needs: the ES state after ``generation`` and the rules in force.

    ``run_id`` is the run that wrote it: a branch that has not finished a generation of its own
    resumes from its parent's post-merge checkpoint.
    """

    run_id: int
    generation: int
    state: bytes
    assignment: np.ndarray | None
    assignment_version: int | None


@dataclass(frozen=True, eq=False)
class GenerationCurves:
    """Every generation of a run, column by column; ``fitness`` is (generations, population)."""

    run_id: int
    generation: np.ndarray
    fitness: np.ndarray
    fitness_mean: np.ndarray
    fitness_max: np.ndarray
    fitness_min: np.ndarray
    fitness_std: np.ndarray
    nonfinite_count: np.ndarray
    sigma: np.ndarray
    learning_rate: np.ndarray
    rule_count: np.ndarray
    env_steps: np.ndarray
    wall_time_s: np.ndarray


@dataclass(frozen=True, eq=False)
class MergeEvent:
    id: int
    run_id: int
    generation: int
    rules_before: int
    rules_after: int
    rule_table_before: np.ndarray
    rule_table_after: np.ndarray
    inertia: float
    cluster_sizes: np.ndarray
    recorded_at: float


@dataclass(frozen=True, eq=False)
class BranchPoint:
    """A merge event with the post-merge checkpoint a branch starts from."""

    event: MergeEvent
    checkpoint: Checkpoint


@dataclass(frozen=True, eq=False)
class BranchStart:
    """Where a branch from a generation begins (``create_run(continues=...)``): the parent run
    and its generation, and the branch's own first checkpoint there, the optimizer state it
    goes on from (the parent's, or with ``merge``, the one the merge its schedule does after
    that generation left). It is kept as :meth:`record_generation` keeps a checkpoint
    (``keep_every``), so the branch stores from that generation on what a run of its config
    from scratch stores."""

    run_id: int
    generation: int
    state: bytes
    merge: MergeRecord | None = None
    keep_every: int | None = None


@dataclass(frozen=True)
class EvaluationBatch:
    """One `antmorph evaluate` call: the protocol it asked for, the episode length (``None``
    for batches from before schema 2) and the episodes it stored."""

    id: int
    run_id: int
    generation: int
    recorded_at: float
    episodes: tuple[EvaluationEpisode, ...]
    protocol: str | None = None
    max_steps: int | None = None


@dataclass(frozen=True)
class StoredProtocol:
    """An evaluation protocol as the database keeps it: its name and its definition (JSON)."""

    name: str
    definition: dict[str, Any]
    created_at: float


@dataclass(frozen=True)
class Lineage:
    """Where a run came from (parent first) and the runs branched from it; ``branched_after``:
    the generation of its parent it continues after (a merge's, or the one ``branch
    --from-generation`` named), ``None`` for a run that is no branch."""

    run: RunInfo
    ancestors: tuple[RunInfo, ...]
    children: tuple[RunInfo, ...]
    branched_after: int | None = None


@dataclass(frozen=True)
class PlannedTask:
    """One task of a study as :meth:`~antmorph.store.studies.StudyStore.create` stores it: its
    key, kind (run, branch, evaluate, report), exact spec, and the tasks it waits for. What a
    spec means is :mod:`antmorph.study`'s business; the store keeps it as given."""

    key: str
    kind: str  # run, branch, evaluate, report
    spec: dict[str, Any]
    cost_steps: int  # env steps at most (episodes that end early cost less)
    depends: tuple[tuple[str, int | None], ...] = ()  # (task key, merge generation or None)


@dataclass(frozen=True)
class Plan:
    """A study as stored: its name, settings as given, and its tasks in order
    (:func:`antmorph.study.build_plan` makes one)."""

    name: str
    settings: dict[str, Any]
    tasks: tuple[PlannedTask, ...] = field(default=())

    @property
    def hash(self) -> str:
        """What a second `study create` of the same name must reproduce exactly."""
        content = {
            "settings": {k: v for k, v in self.settings.items() if k != "report_dir"},
            "tasks": [[t.key, t.kind, t.spec, t.cost_steps, list(t.depends)] for t in self.tasks],
        }
        return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()
