"""Per-run scores under one evaluation protocol, and Table 1's rows built from them.

A run counts in its model's row only when it is FINISHED (unless unfinished runs are asked for)
and every episode of the protocol is stored for the ES mean of its last checkpoint; every other
run of the row is listed as left out, with the reason. Episodes outside the protocol (a custom
body, a 2-episode check, an evaluation from before schema 2) are kept as "other evaluations":
shown in the per-body breakdown, never in the protocol's columns.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from antmorph.env.morphology import standard
from antmorph.evolution import external
from antmorph.evolution.checkpoints import genome
from antmorph.evolution.evaluation import EXTERNAL_GENERATION, EvaluationProtocol
from antmorph.report.identity import IdentityResolver, ModelIdentity, labels
from antmorph.store import (
    Checkpoint,
    EvaluationBatch,
    EvaluationEpisode,
    RunInfo,
    RunStatus,
    RunStore,
)
from antmorph.text import plural

METRICS = {
    "original": "original score (standard body, training reward)",
    "novel": "novel score (mean over the novel bodies, distance)",
    "worst_novel": "worst novel score (lowest per-body mean)",
}

METRIC_WORDS = {
    "original": "original score",
    "novel": "mean novel score",
    "worst_novel": "worst-body score",
}
"""How a comparison's sentence names each metric."""


@dataclass(frozen=True)
class OtherEvaluation:
    """Episodes of a run outside the protocol, grouped by how they were asked for."""

    label: str  # e.g. "custom-1a2b3c · 2 ep × 300 steps · gen 29"
    per_body: dict[str, float]


@dataclass(frozen=True)
class RunScores:
    """One run under one protocol: what is stored, and the scores if it is complete."""

    run: RunInfo
    parameters: int
    generation: int | None  # the ES mean evaluated: the run's last checkpoint
    episodes_stored: int
    episodes_needed: int
    per_body: dict[str, float]  # protocol body name -> mean score (bodies evaluated so far)
    reductions: dict[str, float]  # protocol body name -> ankle reduction
    others: tuple[OtherEvaluation, ...] = ()
    novel_bodies: frozenset[str] = frozenset()
    """The protocol's bodies the novel columns average over (``evaluation.is_novel``): those
    with a reduced ankle, as the paper's 30, and those changed beyond the ankles."""
    distance: dict[str, float] = field(default_factory=dict)
    """Body name -> mean distance walked towards the target, in metres per 1,000 control steps
    of the protocol's episodes (:func:`metres_per_1000_steps`)."""
    body_effect_p: float | None = None
    """Whether the novel bodies score differently at all: the p of a one-way F test of their
    episodes' scores (scipy.stats.f_oneway); None with under 2 episodes a body. Where it is
    large, the worst body is the lowest of noisy means, not a body the policy handles worst."""

    @property
    def walked(self) -> float | None:
        """Metres per 1,000 steps on the standard body (the distance a walker covers)."""
        return self.distance.get(standard().name) if self.complete else None

    @property
    def walks(self) -> bool | None:
        """Whether the run walks: :data:`WALKS_M` metres per 1,000 steps on the standard body."""
        walked = self.walked
        return None if walked is None else walked >= WALKS_M

    @property
    def complete(self) -> bool:
        return self.episodes_needed > 0 and self.episodes_stored == self.episodes_needed

    @property
    def original(self) -> float | None:
        return self.per_body.get(standard().name) if self.complete else None

    def _novel_means(self) -> dict[str, float]:
        return {b: m for b, m in self.per_body.items() if b in self.novel_bodies}

    @property
    def novel(self) -> float | None:
        means = self._novel_means()  # equal episodes per body: the mean of means is the mean
        return float(np.mean(list(means.values()))) if self.complete and means else None

    @property
    def worst_body(self) -> str | None:
        means = self._novel_means()
        return min(means, key=means.__getitem__) if self.complete and means else None

    @property
    def best_body(self) -> str | None:
        means = self._novel_means()
        return max(means, key=means.__getitem__) if self.complete and means else None

    @property
    def worst_novel(self) -> float | None:
        worst = self.worst_body
        return None if worst is None else self.per_body[worst]

    @property
    def novel_q10(self) -> float | None:
        """The 10 % quantile of the novel bodies' means (linear interpolation): a low score that
        is not the single lowest of them, so less the extreme of their episodes' noise (the
        minimum of 30 noise draws lies about 2.0 sd below their mean, the 10 % quantile 1.3)."""
        means = self._novel_means()
        return float(np.quantile(list(means.values()), 0.1)) if self.complete and means else None

    def metric(self, name: str) -> float | None:
        return getattr(self, name)


WALKS_M = 4.0
"""A run walks when its ES mean covers at least this many metres per 1,000 control steps (16.5 s)
on the standard body, averaged over the protocol's episodes: 0.24 m/s, five lengths of the ant's
0.8 m leg span. Standing still, swaying or shuffling covers 0–1 m (αABCD's five medium-study
runs: 0.6–1.1 m); the paper's trained ants cover roughly 25–30 m (progress of ~1,750 of their
~2,500 score). Set after the medium study was seen (its static-family walkers went 4–10 m, its
Hebbian runs at most 3.4 m), and fixed since: docs/evaluation.md."""


def metres_per_1000_steps(progress: float, max_steps: int) -> float:
    """An episode's summed progress term as metres per 1,000 control steps: the potential is
    minus the distance to the target over the control step (env/tasks.py), so the summed
    progress is the distance gained over CONTROL_TIMESTEP; episodes of another length are
    scaled to 1,000 steps (one that ended early, by a fall, counts what it covered)."""
    from antmorph.env.physics import CONTROL_TIMESTEP

    return progress * CONTROL_TIMESTEP * 1000.0 / max_steps


def run_scores(
    store: RunStore,
    run: RunInfo,
    protocol: EvaluationProtocol,
    checkpoint: Checkpoint | None = None,
) -> RunScores:
    """A run's scores for the ES mean of ``checkpoint`` (`evaluate` passes the one it scored:
    a run still training has moved on since); by default its last, as Table 1 counts."""
    checkpoint = store.latest_checkpoint(run.id) if checkpoint is None else checkpoint
    parameters = 0 if checkpoint is None else genome(checkpoint.state).size
    generation = None if checkpoint is None else checkpoint.generation
    if external.is_external(run.config):
        generation = EXTERNAL_GENERATION  # no training: its episodes are stored as generation 0
    batches = store.evaluations(run.id)
    counted, others = _split(batches, generation, protocol)
    names = {body.key: body.name for body in protocol.bodies}
    by_body: dict[str, list[float]] = defaultdict(list)
    walked: dict[str, list[float]] = defaultdict(list)
    for episode in counted:
        by_body[names[episode.body_key]].append(episode.score)
        walked[names[episode.body_key]].append(
            metres_per_1000_steps(episode.progress, protocol.max_steps)
        )
    return RunScores(
        run=run,
        parameters=parameters,
        generation=generation,
        episodes_stored=len(counted),
        episodes_needed=protocol.size,
        per_body={
            body.name: float(np.mean(by_body[body.name]))
            for body in protocol.bodies
            if by_body.get(body.name)
        },
        reductions={body.name: body.reduction for body in protocol.bodies},
        others=others,
        novel_bodies=frozenset(body.name for body in protocol.novel_bodies()),
        distance={body: float(np.mean(metres)) for body, metres in walked.items()},
        body_effect_p=_body_effect(by_body, {body.name for body in protocol.novel_bodies()}),
    )


def _body_effect(by_body: dict[str, list[float]], novel: set[str]) -> float | None:
    """The one-way F test's p over the novel bodies' episode scores (see RunScores)."""
    from scipy import stats

    groups = [scores for body, scores in by_body.items() if body in novel]
    if len(groups) < 2 or min(len(g) for g in groups) < 2:
        return None
    if all(np.ptp(g) == 0 for g in groups):
        return None
    return float(stats.f_oneway(*groups).pvalue)


def _split(
    batches: Sequence[EvaluationBatch], generation: int | None, protocol: EvaluationProtocol
) -> tuple[list[EvaluationEpisode], tuple[OtherEvaluation, ...]]:
    """The protocol's episodes for the evaluated ES mean (each once), and everything else."""
    needed = protocol.keys()
    counted: dict[tuple, EvaluationEpisode] = {}
    other: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for batch in batches:
        same_mean = batch.generation == generation and batch.max_steps == protocol.max_steps
        for episode in batch.episodes:
            if same_mean and episode.key in needed:
                counted.setdefault(episode.key, episode)
            else:
                other[_other_label(batch)][episode.morphology].append(episode.score)
    others = tuple(
        OtherEvaluation(label, {b: float(np.mean(s)) for b, s in bodies.items()})
        for label, bodies in other.items()
    )
    return list(counted.values()), others


def _other_label(batch: EvaluationBatch) -> str:
    steps = "steps not recorded" if batch.max_steps is None else f"{batch.max_steps} steps"
    return f"{batch.protocol or 'before schema 2'} · {steps} · gen {batch.generation}"


@dataclass
class ModelRow:
    """One Table 1 row: a model, the runs that count, and those left out with the reason."""

    identity: ModelIdentity
    label: str
    used: list[RunScores] = field(default_factory=list)
    left_out: list[tuple[RunScores, str]] = field(default_factory=list)
    trained: list[RunInfo] = field(default_factory=list)  # runs whose curves are drawn

    @property
    def parameters(self) -> int:
        members = self.used or [s for s, _ in self.left_out]
        return members[0].parameters if members else 0

    def values(self, metric: str) -> np.ndarray:
        return np.array([s.metric(metric) for s in self.used], dtype=float)

    @property
    def walkers(self) -> int:
        """How many of the counted runs walk (:data:`WALKS_M`)."""
        return sum(bool(s.walks) for s in self.used)


def build_rows(
    store: RunStore,
    runs: Sequence[RunInfo],
    protocol: EvaluationProtocol,
    *,
    include_unfinished: bool = False,
) -> list[ModelRow]:
    """Table 1's rows, in the order their first run appears."""
    resolve = IdentityResolver(store)
    rows: dict[str, ModelRow] = {}
    for run in runs:
        identity = resolve(run)
        row = rows.setdefault(identity.key, ModelRow(identity, identity.label))
        scores = run_scores(store, run, protocol)
        finished = run.status is RunStatus.FINISHED
        if not finished and not include_unfinished:
            row.left_out.append((scores, f"{run.state.lower()}, not finished"))
            continue
        row.trained.append(run)
        if scores.episodes_stored == 0:
            row.left_out.append((scores, f"not evaluated under {protocol.name!r}"))
        elif not scores.complete:
            row.left_out.append(
                (
                    scores,
                    f"evaluation incomplete ({scores.episodes_stored:,} of "
                    f"{plural(scores.episodes_needed, 'episode')})",
                )
            )
        else:
            row.used.append(scores)
    shown = labels([row.identity for row in rows.values()])
    for row in rows.values():
        row.label = shown[row.identity.key]
    return list(rows.values())
