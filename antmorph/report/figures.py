"""The paper's figures as PNGs: training curves, score box plots, score vs. leg reduction, and
strip plots of the top-10 rules' weight changes."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from antmorph.report.tables import RunScores  # noqa: E402
from antmorph.store import RunStore  # noqa: E402


def training_curves(store: RunStore, scores: Sequence[RunScores], path: Path) -> Path:
    """Population mean fitness per generation for every run, merges marked."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for score in scores:
        curves = store.generations(score.run.id)
        if curves.generation.size == 0:
            continue
        (line,) = ax.plot(curves.generation, curves.fitness_mean, label=score.run.name)
        for event in store.merge_events(score.run.id):
            ax.axvline(event.generation + 0.5, color=line.get_color(), ls=":", lw=1)
    ax.set_xlabel("generation")
    ax.set_ylabel("population mean fitness")
    ax.set_title("Training curves (dotted: merges)")
    ax.legend(fontsize="small")
    return _save(fig, path)


def score_boxes(scores: Sequence[RunScores], path: Path) -> Path:
    """Box plots per model: mean novel score and worst per-body mean score across runs."""
    groups: dict[str, list[RunScores]] = defaultdict(list)
    for score in scores:
        if score.novel is not None:
            groups[score.model].append(score)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5), sharey=True)
    labels = list(groups)
    for ax, attribute, title in (
        (axes[0], "novel", "Mean scores (novel bodies)"),
        (axes[1], "worst_novel", "Worst mean scores (novel bodies)"),
    ):
        data = [[getattr(s, attribute) for s in groups[label]] for label in labels]
        if data:
            ax.boxplot(data, tick_labels=labels)
        ax.set_title(title)
        ax.tick_params(axis="x", rotation=30)
    axes[0].set_ylabel("score")
    return _save(fig, path)


def score_vs_reduction(scores: Sequence[RunScores], path: Path) -> Path:
    """Mean score against ankle reduction (0 = standard body), one line per model."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    groups: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for score in scores:
        for body, mean in score.per_body.items():
            if body != "standard":
                groups[score.model][score.reductions[body]].append(mean)
    for model, by_reduction in groups.items():
        xs = sorted(by_reduction)
        ax.plot(xs, [np.mean(by_reduction[x]) for x in xs], marker="o", label=model)
    ax.set_xlabel("ankle reduction (m)")
    ax.set_ylabel("mean score (distance)")
    ax.set_title("Score vs. leg reduction")
    ax.legend(fontsize="small")
    return _save(fig, path)


def rule_strips(deltas: dict[int, np.ndarray], counts: dict[int, int], title: str, path: Path):
    """Strip plot of the Δw each of the top rules produced in one episode."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    rng = np.random.default_rng(0)
    for position, values in enumerate(deltas.values()):
        shown = values if values.size <= 4000 else rng.choice(values, 4000, replace=False)
        jitter = rng.uniform(-0.3, 0.3, shown.size)
        ax.scatter(position + jitter, shown, s=2, alpha=0.4)
    ax.set_xticks(range(len(deltas)))
    ax.set_xticklabels([f"{rule}\n({counts[rule]})" for rule in deltas], fontsize="small")
    ax.axhline(0.0, color="grey", lw=0.5)
    ax.set_xlabel("rule (connections following it)")
    ax.set_ylabel("Δw per step")
    ax.set_title(title)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
