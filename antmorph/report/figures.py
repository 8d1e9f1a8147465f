"""The paper's figures: training curves (Fig. 2, 3), score box plots, score vs. leg reduction,
and strip plots of the top-10 rules' weight changes. One colour per model across every figure
of a report (:func:`colours`, built once from all its rows); every run drawn as a point where
runs are summarised; n written where a reader needs it; the score figures name the protocol."""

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
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from antmorph.report.scores import ModelRow  # noqa: E402
from antmorph.store import RunStore  # noqa: E402

DPI = 200
MIN_BOX = 5
"""Fewer runs than this are drawn as points with their mean, not as a box: a box of two values
suggests a spread nobody measured."""

LABEL_STEP_PT = 9
"""Vertical distance between merge labels that would otherwise overlap (points)."""

LABEL_WIDTH = 0.06
"""A merge label covers about this fraction of the x axis: nearer labels are staggered."""

DODGE = 0.2
"""Models' error bars at one reduction are spread over this fraction of the reductions' spacing."""

Palette = dict[str, tuple]
"""Model key (``row.identity.key``) → colour."""


def colours(rows: Sequence[ModelRow]) -> Palette:
    """One colour per model, by its place among ``rows``: build it once from every row of a
    report and pass it to each figure, so that a model keeps its colour in all of them."""
    palette = plt.get_cmap("tab10" if len(rows) <= 10 else "tab20")
    return {row.identity.key: palette(i % palette.N) for i, row in enumerate(rows)}


def training_curves(
    store: RunStore, rows: Sequence[ModelRow], path: Path, colour: Palette | None = None
) -> Path:
    """Population mean fitness per generation, averaged across each model's runs (± std band),
    with each merge marked between the generation it followed and the next, and labelled with
    the rule count it left (labels that would overlap are staggered downwards)."""
    fig, ax = plt.subplots(figsize=(9, 5))
    colour = colour or colours(rows)
    drawn = False
    merges: list[tuple[float, int, str]] = []
    for row in rows:
        curves = [run_curve(store, run.id, row.identity.branch is None) for run in row.trained]
        curves = [c for c in curves if c[0].size]
        if not curves:
            continue
        drawn = True
        start = min(int(generation[0]) for generation, _ in curves)
        end = max(int(generation[-1]) for generation, _ in curves) + 1
        table = np.full((len(curves), end - start), np.nan)
        for i, (generation, fitness_mean) in enumerate(curves):
            table[i, generation - start] = fitness_mean
        x = np.arange(start, end)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a generation no run reached
            mean = np.nanmean(table, axis=0)
            std = np.nanstd(table, axis=0, ddof=1) if len(curves) > 1 else None
        ax.plot(
            x, mean, color=colour[row.identity.key], lw=1.4, label=f"{row.label} (n={len(curves)})"
        )
        if std is not None:
            ax.fill_between(
                x, mean - std, mean + std, color=colour[row.identity.key], alpha=0.2, lw=0
            )
        for event in store.merge_events(row.trained[0].id):
            merges.append((event.generation + 0.5, event.rules_after, row.identity.key))
    _merge_marks(ax, merges, colour)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation (numbered from 0; a merge after generation g is drawn at g + ½)")
    ax.set_ylabel("population mean fitness (each model's training fitness)")
    ax.set_title("Training curves: mean across runs, band ± std; dotted: merges (→ rules left)")
    if drawn:
        ax.legend(fontsize="small")
    else:
        ax.text(0.5, 0.5, "no generations stored yet", ha="center", transform=ax.transAxes)
    return save(fig, path)


def run_curve(store: RunStore, run_id: int, whole: bool) -> tuple[np.ndarray, np.ndarray]:
    """A run's generations and population mean fitness. ``whole`` (its row is the model of its
    own config): a branch from a generation that row counts goes on from its parent's
    generations up to that one, which are what a run of its config stores there
    (``loop.same_until``), so its curve starts at generation 0 as the others of its row do; a
    branch of another row, as one from a merge, is drawn from the generations it computed."""
    curves = store.generations(run_id)
    generation, fitness_mean = curves.generation, curves.fitness_mean
    lineage = store.lineage(run_id) if whole else None
    if lineage is None or lineage.run.branched_from_merge_id is not None or not lineage.ancestors:
        return generation, fitness_mean
    before, before_mean = run_curve(store, lineage.ancestors[0].id, whole)
    prefix = before <= lineage.branched_after
    generation = np.concatenate([before[prefix], generation])
    return generation, np.concatenate([before_mean[prefix], fitness_mean])


def _merge_marks(ax, merges: list[tuple[float, int, str]], colour: Palette) -> None:
    """A dotted line per merge and its label; a label near one already placed (same schedule
    in two models, or merges close together) goes one line lower."""
    low, high = ax.get_xlim()
    near = LABEL_WIDTH * max(high - low, 1.0)
    placed: list[tuple[float, int]] = []
    for at, rules, key in sorted(merges):
        ax.axvline(at, color=colour[key], ls=":", lw=1)
        taken = {level for x, level in placed if abs(x - at) < near}
        level = min(set(range(len(taken) + 1)) - taken)
        placed.append((at, level))
        ax.annotate(
            f"→{rules:,}",
            (at, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, -10 - LABEL_STEP_PT * level),
            textcoords="offset points",
            fontsize=7,
            color=colour[key],
        )


def score_boxes(
    rows: Sequence[ModelRow], path: Path, colour: Palette | None = None, protocol: str = ""
) -> Path:
    """Per model: every run's mean novel score and worst per-body mean, as points; a box where
    there are at least MIN_BOX runs, otherwise the mean as a black bar; n under each model; a
    legend says which is which, and the title names the protocol the scores are under."""
    colour = colour or colours(rows)
    rows = [row for row in rows if row.used]
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.6 * len(rows) + 4), 5), sharey=True)
    rng = np.random.default_rng(0)
    for ax, metric, title in (
        (axes[0], "novel", "Mean score over the novel bodies"),
        (axes[1], "worst_novel", "Worst per-body mean score"),
    ):
        for position, row in enumerate(rows, start=1):
            values = row.values(metric)
            if values.size >= MIN_BOX:
                ax.boxplot(
                    [values],
                    positions=[position],
                    widths=0.5,
                    showfliers=False,
                    medianprops={"color": "black"},
                )
            else:
                ax.hlines(values.mean(), position - 0.25, position + 0.25, color="black", lw=1.5)
            jitter = rng.uniform(-0.12, 0.12, values.size)
            ax.scatter(
                position + jitter,
                values,
                s=22,
                color=colour[row.identity.key],
                zorder=3,
                edgecolor="black",
                lw=0.4,
            )
        ax.set_xticks(range(1, len(rows) + 1))
        ax.set_xticklabels(
            [f"{_wrap(row.label)}\nn={len(row.used)}" for row in rows], fontsize="small"
        )
        ax.set_title(title)
    axes[0].set_ylabel("score (distance walked, progress units)")
    if protocol:
        fig.suptitle(f"Novel-body scores under protocol {protocol}", fontsize="medium")
    if not rows:
        axes[0].text(0.5, 0.5, "no complete evaluations", ha="center", transform=axes[0].transAxes)
    else:
        axes[1].legend(handles=_box_legend(rows), fontsize="x-small", loc="best")
    return save(fig, path)


def _box_legend(rows: Sequence[ModelRow]) -> list:
    """What the marks of :func:`score_boxes` are, for the kinds drawn."""
    handles = [
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            mfc="white",
            mec="black",
            mew=0.4,
            label="one run (colour: model)",
        )
    ]
    if any(len(row.used) < MIN_BOX for row in rows):
        handles.append(
            Line2D(
                [],
                [],
                color="black",
                lw=1.5,
                label=f"black bar: mean of the runs (fewer than {MIN_BOX})",
            )
        )
    if any(len(row.used) >= MIN_BOX for row in rows):
        handles.append(
            Line2D([], [], color="black", lw=1, label="box: quartiles, median; whiskers 1.5 IQR")
        )
    return handles


def score_vs_reduction(
    rows: Sequence[ModelRow], path: Path, colour: Palette | None = None, protocol: str = ""
) -> Path:
    """Mean score against ankle reduction (novel bodies only), mean ± std across each model's
    runs; a run's value at a reduction is its mean over the bodies with that reduction. Models
    are dodged sideways, so that error bars at one reduction stand side by side."""
    fig, ax = plt.subplots(figsize=(8, 5))
    colour = colour or colours(rows)
    used = [row for row in rows if row.used]
    shift = _dodge(used)
    for k, row in enumerate(used):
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
        ax.errorbar(
            np.asarray(xs) + shift(k),
            means,
            yerr=stds,
            marker="o",
            capsize=3,
            color=colour[row.identity.key],
            label=f"{row.label} (n={len(row.used)})",
        )
    ticks = _reductions(used)
    if ticks:
        ax.set_xticks(ticks)
    ax.set_xlabel("ankle reduction (m; models side by side at each reduction)")
    ax.set_ylabel("mean score (distance walked)")
    under = f"\nprotocol {protocol}" if protocol else ""
    ax.set_title(f"Score vs. leg reduction (mean ± std across runs){under}", fontsize="medium")
    if used:
        ax.legend(fontsize="small")
    return save(fig, path)


def _reductions(rows: Sequence[ModelRow]) -> list[float]:
    """Every ankle reduction of the novel bodies the rows' runs were scored on."""
    return sorted(
        {
            s.reductions[b]
            for row in rows
            for s in row.used
            for b in s.per_body
            if s.reductions[b] > 0
        }
    )


def _dodge(rows: Sequence[ModelRow]):
    """``shift(k)``: the sideways offset of the k-th model, centred on the true reduction and
    within DODGE of the smallest spacing between reductions."""
    xs = _reductions(rows)
    spacing = min(np.diff(xs), default=0.01) if len(xs) > 1 else 0.01
    step = DODGE * spacing / max(1, len(rows) - 1) if len(rows) > 1 else 0.0
    return lambda k: (k - (len(rows) - 1) / 2) * step


def rule_strips(
    deltas: dict[int, np.ndarray],
    counts: dict[int, int],
    title: str,
    path: Path,
    colour: tuple | None = None,
):
    """Strip plot of the Δw each of the top rules produced in one episode, in the model's
    ``colour`` (the rules are told apart by their place on the x axis)."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    rng = np.random.default_rng(0)
    for position, values in enumerate(deltas.values()):
        shown = values if values.size <= 4000 else rng.choice(values, 4000, replace=False)
        jitter = rng.uniform(-0.3, 0.3, shown.size)
        ax.scatter(position + jitter, shown, s=2, alpha=0.4, color=colour)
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
    """Write the figure, whole or not at all (antmorph.atomic: a full disk or Ctrl-C leaves no
    truncated figure, and an error names it); an SVG keeps its text as text (editable,
    searchable), not as paths."""
    from antmorph.atomic import replacing

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    with plt.rc_context({"svg.fonttype": "none"}), replacing(path) as partial:
        fig.savefig(partial, dpi=DPI)
    plt.close(fig)
    return path
