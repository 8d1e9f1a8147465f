"""The paper's Table 1 and the per-morphology breakdown, from what the store holds."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from rich.table import Table

from antmorph.es import ESState
from antmorph.morphology import standard
from antmorph.store import EvaluationEpisode, RunInfo, RunStore


@dataclass(frozen=True)
class RunScores:
    """One run's model, parameter count and latest evaluation."""

    run: RunInfo
    model: str
    parameters: int
    original: float | None  # mean score on the standard body
    novel: float | None  # mean score over every novel body's episodes
    worst_novel: float | None  # lowest per-body mean over the novel bodies
    per_body: dict[str, float]  # body name -> mean score
    reductions: dict[str, float]  # body name -> ankle reduction


def model_label(run: RunInfo, rule_count: int | None) -> str:
    """Table 1's row name: the preset, or '<N> rules' for a branch of a merge."""
    if run.branched_from_merge_id is not None and rule_count:
        return f"{rule_count:,} rules"
    return run.preset or run.config.get("model", "?")


def run_scores(store: RunStore, run: RunInfo) -> RunScores:
    checkpoint = store.latest_checkpoint(run.id)
    parameters = 0 if checkpoint is None else ESState.from_bytes(checkpoint.state).mean.size
    width = {"hebbian": 5, "abc": 3}.get(run.config.get("model"))
    rules = parameters // width if width else None
    batches = store.evaluations(run.id)
    episodes = batches[-1].episodes if batches else ()
    by_body: dict[str, list[float]] = defaultdict(list)
    reductions: dict[str, float] = {}
    for episode in episodes:
        by_body[episode.morphology].append(episode.score)
        reductions[episode.morphology] = round(0.4 - min(episode.ankles), 10)
    per_body = {name: float(np.mean(scores)) for name, scores in by_body.items()}
    standard_name = standard().name
    novel_means = [m for name, m in per_body.items() if name != standard_name]
    novel_scores = [e.score for e in episodes if e.morphology != standard_name]
    return RunScores(
        run=run,
        model=model_label(run, rules),
        parameters=parameters,
        original=per_body.get(standard_name),
        novel=float(np.mean(novel_scores)) if novel_scores else None,
        worst_novel=min(novel_means) if novel_means else None,
        per_body=per_body,
        reductions=reductions,
    )


def _mean_std(values: Sequence[float | None]) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:,.0f}"
    return f"{np.mean(values):,.0f} ± {np.std(values):,.0f}"


def table_one(scores: Sequence[RunScores]) -> Table:
    """Parameters, original score and novel score per model, mean ± std across its runs."""
    table = Table(title="Table 1: parameters and scores (mean ± std across runs)")
    for column in ("model", "runs", "parameters", "orig. score", "novel score", "worst novel"):
        table.add_column(column, justify="left" if column == "model" else "right")
    groups: dict[str, list[RunScores]] = defaultdict(list)
    for score in scores:
        groups[score.model].append(score)
    for model, members in groups.items():
        table.add_row(
            model,
            str(len(members)),
            f"{members[0].parameters:,}",
            _mean_std([m.original for m in members]),
            _mean_std([m.novel for m in members]),
            _mean_std([m.worst_novel for m in members]),
        )
    return table


def breakdown_table(scores: Sequence[RunScores]) -> Table:
    """Mean score of every run on every body it was evaluated on."""
    table = Table(title="Per-morphology mean scores")
    table.add_column("body")
    for score in scores:
        table.add_column(f"{score.run.name}", justify="right")
    bodies = sorted({b for s in scores for b in s.per_body}, key=lambda n: (n != "standard", n))
    for body in bodies:
        cells = [f"{s.per_body[body]:,.1f}" if body in s.per_body else "-" for s in scores]
        table.add_row(body, *cells)
    return table


def evaluation_table(run_name: str, episodes: Sequence[EvaluationEpisode]) -> Table:
    """One evaluation: per body, mean ± std score and mean length."""
    table = Table(title=f"Evaluation of {run_name}")
    for column in ("body", "episodes", "score", "steps"):
        table.add_column(column, justify="left" if column == "body" else "right")
    by_body: dict[str, list[EvaluationEpisode]] = defaultdict(list)
    for episode in episodes:
        by_body[episode.morphology].append(episode)
    for body, group in by_body.items():
        scores = [e.score for e in group]
        table.add_row(
            body, str(len(group)), f"{np.mean(scores):,.1f} ± {np.std(scores):,.1f}",
            f"{np.mean([e.steps for e in group]):.0f}",
        )  # fmt: skip
    return table


def lineage_table(store: RunStore, runs: Sequence[RunInfo]) -> Table:
    """Where each run came from: parent and the merge event it branched from."""
    table = Table(title="Lineage")
    for column in ("run", "state", "parent", "from merge", "children"):
        table.add_column(column)
    for run in runs:
        lineage = store.lineage(run.id)
        parent = lineage.ancestors[0].name if lineage.ancestors else "-"
        table.add_row(
            f"{run.id} {run.name}", run.state, parent,
            str(run.branched_from_merge_id or "-"),
            ", ".join(str(child.id) for child in lineage.children) or "-",
        )  # fmt: skip
    return table
