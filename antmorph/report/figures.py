"""The paper's figures: training curves (Fig. 2, 3), score box plots, score vs. leg reduction,
and strip plots of the top-10 rules' weight changes. One colour per model; every run drawn as a
point where runs are summarised; n written where a reader needs it."""

from __future__ import annotations

import textwrap
import warnings
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from antmorph.report.scores import ModelRow  # noqa: E402
from antmorph.store import RunStore  # noqa: E402

DPI = 200
MIN_BOX = 5
"""Fewer runs than this are drawn as points with their mean, not as a box: a box of two values
suggests a spread nobody measured."""


def colours(rows: Sequence[ModelRow]) -> dict[str, tuple]:
    palette = plt.get_cmap("tab10" if len(rows) <= 10 else "tab20")
    return {row.identity.key: palette(i % palette.N) for i, row in enumerate(rows)}


def training_curves(store: RunStore, rows: Sequence[ModelRow], path: Path) -> Path:
    """Population mean fitness per generation, averaged across each model's runs (± std band),
    with each merge marked and labelled with the rule count it left."""
    fig, ax = plt.subplots(figsize=(9, 5))
    colour = colours(rows)
    drawn = False
    for row in rows:
        curves = [store.generations(run.id) for run in row.trained]
        curves = [c for c in curves if c.generation.size]
        if not curves:
            continue
        drawn = True
        start = min(int(c.generation[0]) for c in curves)
        end = max(int(c.generation[-1]) for c in curves) + 1
        table = np.full((len(curves), end - start), np.nan)
        for i, c in enumerate(curves):
            table[i, c.generation - start] = c.fitness_mean
        x = np.arange(start, end)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a generation no run reached
            mean = np.nanmean(table, axis=0)
            std = np.nanstd(table, axis=0, ddof=1) if len(curves) > 1 else None
        ax.plot(x, mean, color=colour[row.identity.key], lw=1.4,
                label=f"{row.label} (n={len(curves)})")  # fmt: skip
        if std is not None:
            ax.fill_between(x, mean - std, mean + std, color=colour[row.identity.key], alpha=0.2,
                            lw=0)  # fmt: skip
        for event in store.merge_events(row.trained[0].id):
            at = event.generation + 1
            ax.axvline(at, color=colour[row.identity.key], ls=":", lw=1)
            ax.annotate(f"→{event.rules_after:,}", (at, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(2, -10), textcoords="offset points", fontsize=7,
                        color=colour[row.identity.key])  # fmt: skip
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("population mean fitness (each model's training fitness)")
    ax.set_title("Training curves: mean across runs, band ± std; dotted: merges (→ rules left)")
    if drawn:
        ax.legend(fontsize="small")
    else:
        ax.text(0.5, 0.5, "no generations stored yet", ha="center", transform=ax.transAxes)
    return save(fig, path)


def score_boxes(rows: Sequence[ModelRow], path: Path) -> Path:
    """Per model: every run's mean novel score and worst per-body mean, as points; a box where
    there are at least MIN_BOX runs, otherwise the mean as a bar; n under each model."""
    rows = [row for row in rows if row.used]
    colour = colours(rows)
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.6 * len(rows) + 4), 5), sharey=True)
    rng = np.random.default_rng(0)
    for ax, metric, title in (
        (axes[0], "novel", "Mean score over the novel bodies"),
        (axes[1], "worst_novel", "Worst per-body mean score"),
    ):
        for position, row in enumerate(rows, start=1):
            values = row.values(metric)
            if values.size >= MIN_BOX:
                ax.boxplot([values], positions=[position], widths=0.5, showfliers=False)
            else:
                ax.hlines(values.mean(), position - 0.25, position + 0.25, color="black", lw=1.5)
            jitter = rng.uniform(-0.12, 0.12, values.size)
            ax.scatter(position + jitter, values, s=22, color=colour[row.identity.key], zorder=3,
                       edgecolor="black", lw=0.4)  # fmt: skip
        ax.set_xticks(range(1, len(rows) + 1))
        ax.set_xticklabels([f"{_wrap(row.label)}\nn={len(row.used)}" for row in rows],
                           fontsize="small")  # fmt: skip
        ax.set_title(title)
    axes[0].set_ylabel("score (distance walked, progress units)")
    if not rows:
        axes[0].text(0.5, 0.5, "no complete evaluations", ha="center", transform=axes[0].transAxes)
    return save(fig, path)


def score_vs_reduction(rows: Sequence[ModelRow], path: Path) -> Path:
    """Mean score against ankle reduction (novel bodies only), mean ± std across each model's
    runs; a run's value at a reduction is its mean over the bodies with that reduction."""
    fig, ax = plt.subplots(figsize=(8, 5))
    colour = colours(rows)
    for row in rows:
        if not row.used:
            continue
        per_run: list[dict[float, float]] = []
        for scores in row.used:
            by_reduction: dict[float, list[float]] = defaultdict(list)
            for body, mean in scores.per_body.items():
                if scores.reductions[body] > 0:
                    by_reduction[scores.reductions[body]].append(mean)
            per_run.append({r: float(np.mean(v)) for r, v in by_reduction.items()})
        xs = sorted({r for run in per_run for r in run})
        values = [[run[x] for run in per_run if x in run] for x in xs]
        means = [np.mean(v) for v in values]
        stds = [np.std(v, ddof=1) if len(v) > 1 else 0.0 for v in values]
        ax.errorbar(xs, means, yerr=stds, marker="o", capsize=3, color=colour[row.identity.key],
                    label=f"{row.label} (n={len(row.used)})")  # fmt: skip
    ax.set_xlabel("ankle reduction (m)")
    ax.set_ylabel("mean score (distance walked)")
    ax.set_title("Score vs. leg reduction (mean ± std across runs)")
    if any(row.used for row in rows):
        ax.legend(fontsize="small")
    return save(fig, path)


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
    ax.set_title(title, fontsize="medium")
    return save(fig, path)


def _wrap(label: str, width: int = 16) -> str:
    return "\n".join(textwrap.wrap(label, width)) or label


def save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
