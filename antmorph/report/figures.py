"""The paper's figures: training curves (Fig. 2, 3), score box plots, score vs. leg reduction,
and strip plots of the top-10 rules' weight changes. One style per model across every figure of
a report (:func:`styles`: a colour, a line style and a marker, built once from all its rows);
every run drawn as a point where runs are summarised; n written where a reader needs it; axes
that say what was measured, in which units, over episodes of which length; legends beside or
under the axes, never over the data; the score figures name the protocol."""

from __future__ import annotations

import warnings
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import EngFormatter, MaxNLocator  # noqa: E402

from antmorph.errors import ConfigError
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

DODGE = 0.5
"""Models' marks at one reduction are spread over this fraction of the reductions' spacing."""

RASTER_POINTS = 1000
"""A scatter of more points than this is drawn as an image in PDF and SVG (the axes, text and
lines stay vector): 40,000 vector dots made a rule strip PDF half a megabyte."""

DEFAULT_PALETTE = "tab10"
LINESTYLES = ("-", "--", "-.", ":")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*")
QUALITATIVE = 32
"""A colormap of at most this many colours is a list of colours (tab10, Set2, okabe_ito):
models take them in turn; a longer one (viridis) is a ramp, sampled evenly."""

FITNESS_WORDS = {"antbullet": "all AntBullet reward terms", "hml": "progress only"}
"""What a training protocol's fitness sums (evolution/protocols.py), for the training axis."""

X_AXES = ("generations", "env-steps")

BAND_SHADE = 1.2
"""The training curves' bands share this much opacity between the models drawn (0.2 each at
most): a dozen bands at 0.2 wash into one grey."""

MARKS = 12
"""About this many markers on a training curve: enough to tell a model by, few enough not to
hide its line."""


@dataclass(frozen=True)
class Style:
    """How one model is drawn in every figure of a report."""

    colour: tuple[float, float, float, float]
    linestyle: str
    marker: str


Styles = dict[str, Style]
"""Model key (``row.identity.key``) → its style."""


def colormap(name: str):
    """The matplotlib colormap of that name; an unknown one is a one-line error naming the
    qualitative palettes."""
    try:
        return matplotlib.colormaps[name]
    except KeyError:
        qualitative = (
            n
            for n in matplotlib.colormaps
            if _qualitative(matplotlib.colormaps[n]) and not n.endswith("_r")
        )
        listed = ", ".join(sorted(qualitative, key=str.lower))
        raise ConfigError(
            f"unknown palette {name!r}: a matplotlib colormap, e.g. a qualitative one ({listed}) "
            "or a ramp (viridis, plasma, cividis); any of them reversed with _r"
        ) from None


def _qualitative(cmap) -> bool:
    return isinstance(cmap, ListedColormap) and cmap.N <= QUALITATIVE


def styles(rows: Sequence[ModelRow], palette: str = DEFAULT_PALETTE) -> Styles:
    """One style per model, by its place among ``rows``: build it once from every row of a
    report and pass it to each figure, so that a model keeps its look in all of them.

    Models take the palette's colours in turn (or points evenly along a ramp) and the line
    styles and markers in turn with them, one step further each time the colours come round:
    neighbours differ in colour and line style alike (which a grey print keeps), and models of
    up to colours × line styles (40 with tab10) never share a (colour, line style) pair."""
    cmap = colormap(palette)
    n = len(rows)
    if _qualitative(cmap):
        size = cmap.N
        colours = [cmap(i % size) for i in range(n)]
    else:
        size = max(n, 1)
        colours = [cmap(x) for x in np.linspace(0.1, 0.9, n)] if n > 1 else [cmap(0.1)] * n
    drawn: Styles = {}
    for i, row in enumerate(rows):
        turn = i % size + i // size
        drawn[row.identity.key] = Style(
            tuple(colours[i]), LINESTYLES[turn % len(LINESTYLES)], MARKERS[turn % len(MARKERS)]
        )
    return drawn


@dataclass(frozen=True)
class FigureOptions:
    """What a reader of a report may change in its figures (`report --plots`' options).

    ``labels``: a model (its label as the report prints it, or its id) → the text its figures
    call it; ``palette``: a matplotlib colormap name (:func:`styles`); ``x``: what the training
    curves' x axis counts, generations or the env steps spent (which tells apart models whose
    generations cost different amounts)."""

    labels: Mapping[str, str] = field(default_factory=dict)
    palette: str = DEFAULT_PALETTE
    x: str = "generations"

    def __post_init__(self) -> None:
        colormap(self.palette)
        if self.x not in X_AXES:
            raise ConfigError(f"x must be {' or '.join(X_AXES)}, got {self.x!r}")
        for model, text in self.labels.items():
            if not str(text).strip():
                raise ConfigError(f"the label of {model!r} is empty: give it a text")

    def relabelled(self, rows: Sequence[ModelRow]) -> list[ModelRow]:
        """``rows`` as the figures name them; a model no row is, or one named twice, is an
        error that lists the models there are."""
        texts: dict[str, str] = {}
        for model, text in self.labels.items():
            row = _model(rows, model)
            if row.identity.key in texts:
                raise ConfigError(f"model {row.identity.short} ({row.label}) is labelled twice")
            texts[row.identity.key] = text
        return [replace(row, label=texts.get(row.identity.key, row.label)) for row in rows]


def _model(rows: Sequence[ModelRow], ref: str) -> ModelRow:
    """The row a label (as the report prints it) or a model id (6 or more of its hex digits)
    names."""
    for row in rows:
        if ref == row.label or (len(ref) >= 6 and row.identity.key.startswith(ref)):
            return row
    listed = "; ".join(f"{row.identity.short} ({row.label})" for row in rows) or "none"
    raise ConfigError(f"no model {ref!r} in this report to label; its models: {listed}")


# -- training curves ------------------------------------------------------------------------------


def training_curves(
    store: RunStore,
    rows: Sequence[ModelRow],
    path: Path,
    style: Styles | None = None,
    x: str = "generations",
    evaluation_steps: int | None = None,
) -> Path:
    """:func:`training_figure`, written to ``path``."""
    return save(training_figure(store, rows, style, x, evaluation_steps), path)


def training_figure(
    store: RunStore,
    rows: Sequence[ModelRow],
    style: Styles | None = None,
    x: str = "generations",
    evaluation_steps: int | None = None,
):
    """Population mean fitness per generation, averaged across each model's runs (± s.e.m. band:
    where the mean is, not how far runs spread, which the score figures show run by run), with
    each merge marked between the generation it followed and the next, and labelled with the
    rule count it left (labels that would overlap are staggered downwards). ``x``: generations,
    or the env steps spent by the end of each generation (mean across the runs);
    ``evaluation_steps``: the length of the episodes Table 1 scores, which the title sets
    against the training episodes' (a fitness of 340 over 500 steps is no score of 340)."""
    fig, ax = plt.subplots(figsize=(11, 5), layout="constrained")
    style = style or styles(rows)
    handles: list = []
    merges: list[tuple[float, int, str]] = []
    shade = min(0.2, BAND_SHADE / max(1, sum(1 for row in rows if row.trained)))  # see BAND_SHADE
    for row in rows:
        whole = row.identity.branch is None
        curves = [
            (*run_curve(store, r.id, whole), run_steps(store, r.id, whole)[1]) for r in row.trained
        ]
        curves = [c for c in curves if c[0].size]
        if not curves:
            continue
        start = min(int(generation[0]) for generation, _, _ in curves)
        end = max(int(generation[-1]) for generation, _, _ in curves) + 1
        fitness = np.full((len(curves), end - start), np.nan)
        spent = np.full((len(curves), end - start), np.nan)
        for i, (generation, fitness_mean, steps) in enumerate(curves):
            fitness[i, generation - start] = fitness_mean
            spent[i, generation - start] = steps
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a generation no run reached
            mean = np.nanmean(fitness, axis=0)
            counted = np.sum(~np.isnan(fitness), axis=0)
            sem = np.nanstd(fitness, axis=0, ddof=1) / np.sqrt(counted)
            at = np.arange(start, end) if x == "generations" else np.nanmean(spent, axis=0)
        look = style[row.identity.key]
        every = max(1, len(at) // MARKS)  # markers a few apart, each model's at its own place
        (line,) = ax.plot(
            at,
            mean,
            color=look.colour,
            ls=look.linestyle,
            marker=look.marker,
            markevery=(len(handles) * max(1, every // 5) % every, every),
            ms=4,
            lw=1.4,
            label=f"{row.label} (n={len(curves)})",
        )
        handles.append(line)
        if len(curves) > 1:
            ax.fill_between(at, mean - sem, mean + sem, color=look.colour, alpha=shade, lw=0)
        for event in store.merge_events(row.trained[0].id):
            if x == "generations":
                merges.append((event.generation + 0.5, event.rules_after, row.identity.key))
            elif start <= event.generation < end:  # after the steps of the generation it followed
                merges.append((at[event.generation - start], event.rules_after, row.identity.key))
    _merge_marks(ax, merges, style)
    if x == "generations":
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("generation (numbered from 0; a merge after generation g is drawn at g + ½)")
    else:
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        ax.set_xlabel(
            "env steps spent in training (every candidate's episodes, from the first "
            "generation; mean across runs)"
        )
    ax.set_ylabel(f"training fitness ({training_steps(rows)}-step episodes)\npopulation mean")
    scale = (
        f"\nTable 1 scores {evaluation_steps:,}-step evaluation episodes"
        if evaluation_steps
        else ""
    )
    ax.set_title(
        "Training curves: mean across runs, band ± s.e.m.; dotted verticals: merges (→ rules "
        f"left)\nfitness summed over a training episode ({training_sums(rows)}){scale}",
        fontsize="medium",
    )
    if handles:
        _legend_beside(fig, handles)
    else:
        ax.text(0.5, 0.5, "no generations stored yet", ha="center", transform=ax.transAxes)
    return fig


def training_steps(rows: Sequence[ModelRow]) -> str:
    """The training episodes' length of the models drawn ("500", or "300 or 1,000")."""
    configs = [row.identity.config for row in rows if row.trained]
    lengths = sorted({int(c["episode_steps"]) for c in configs if c.get("episode_steps")})
    return " or ".join(f"{n:,}" for n in lengths) or "?"


def training_sums(rows: Sequence[ModelRow]) -> str:
    """What the training fitness of the models drawn sums (FITNESS_WORDS), per training
    protocol where they differ."""
    configs = [row.identity.config for row in rows if row.trained]
    kinds = sorted({c.get("training_protocol", "antbullet") for c in configs})
    if len(kinds) == 1:
        return FITNESS_WORDS.get(kinds[0], f"protocol {kinds[0]}'s terms")
    return "; ".join(f"{k}: {FITNESS_WORDS.get(k, 'its terms')}" for k in kinds)


def run_curve(
    store: RunStore, run_id: int, whole: bool, column: str = "fitness_mean"
) -> tuple[np.ndarray, np.ndarray]:
    """A run's generations and population mean fitness (or another ``column`` of its stored
    generations). ``whole`` (its row is the model of its own config): a branch from a
    generation that row counts goes on from its parent's generations up to that one, which are
    what a run of its config stores there (``loop.same_until``), so its curve starts at
    generation 0 as the others of its row do; a branch of another row, as one from a merge, is
    drawn from the generations it computed."""
    curves = store.generations(run_id)
    generation, values = curves.generation, getattr(curves, column)
    lineage = store.lineage(run_id) if whole else None
    if lineage is None or lineage.run.branched_from_merge_id is not None or not lineage.ancestors:
        return generation, values
    before, before_values = run_curve(store, lineage.ancestors[0].id, whole, column)
    prefix = before <= lineage.branched_after
    generation = np.concatenate([before[prefix], generation])
    return generation, np.concatenate([before_values[prefix], values])


def run_steps(store: RunStore, run_id: int, whole: bool) -> tuple[np.ndarray, np.ndarray]:
    """A run's generations (as :func:`run_curve` draws them) and the env steps spent by the end
    of each, counted from the first generation of its lineage: a branch drawn from the
    generations it computed starts from what its parent had spent by the generation it goes on
    after, so that a reduced model stands where its rule set cost that much to reach."""
    generation, steps = run_curve(store, run_id, whole, "env_steps")
    spent = np.cumsum(steps)
    if not generation.size or generation[0] == 0:
        return generation, spent
    lineage = store.lineage(run_id)
    if not lineage.ancestors or lineage.branched_after is None:
        return generation, spent
    before, before_spent = run_steps(store, lineage.ancestors[0].id, True)
    earlier = before_spent[before <= lineage.branched_after]
    return generation, spent + (earlier[-1] if earlier.size else 0)


def _merge_marks(ax, merges: list[tuple[float, int, str]], style: Styles) -> None:
    """A dotted vertical per merge and its label; a label near one already placed (same
    schedule in two models, or merges close together) goes one line lower."""
    low, high = ax.get_xlim()
    near = LABEL_WIDTH * max(high - low, 1.0)
    placed: list[tuple[float, int]] = []
    for at, rules, key in sorted(merges):
        ax.axvline(at, color=style[key].colour, ls=":", lw=0.9)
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
            color=style[key].colour,
        )


# -- scores ---------------------------------------------------------------------------------------


def run_distance(scores, metric: str) -> float:
    """A run's distance for a score figure: its mean over the novel bodies (``"novel"``) or on
    its worst novel body (``"worst_novel"``, the body its ``worst_body`` names)."""
    if metric == "worst_novel":
        return scores.distance[scores.worst_body]
    return float(np.mean([scores.distance[b] for b in scores.novel_bodies if b in scores.distance]))


def _distance_axis(max_steps: int | None) -> str:
    """The score figures' distance axis: each run's ``RunScores.distance``, the stored progress
    term as metres walked towards the target per 1,000 control steps, as Table 1 gives them
    (scaled where the protocol's episodes are of another length, which the label then says)."""
    scaled = "" if max_steps in (None, 1000) else f"; scaled from {max_steps:,}-step episodes"
    return f"distance walked (m per 1,000 steps{scaled})"


def score_boxes(
    rows: Sequence[ModelRow],
    path: Path,
    style: Styles | None = None,
    protocol: str = "",
    max_steps: int | None = None,
) -> Path:
    """:func:`score_figure`, written to ``path``."""
    return save(score_figure(rows, style, protocol, max_steps), path)


def score_figure(
    rows: Sequence[ModelRow],
    style: Styles | None = None,
    protocol: str = "",
    max_steps: int | None = None,
):
    """Per model (a row each, in the report's order): every run's mean novel distance and worst
    per-body mean, as points jittered up and down (two runs that walk and three that stand show
    as two clusters); a box where there are at least MIN_BOX runs, otherwise the mean as a black
    bar; n beside each model; a legend under the axes says which is which, and the title names
    the protocol the scores are under."""
    style = style or styles(rows)
    rows = [row for row in rows if row.used]
    height = max(4.5, 0.42 * len(rows) + 2.0)
    fig, axes = plt.subplots(1, 2, figsize=(11, height), sharey=True, layout="constrained")
    rng = np.random.default_rng(0)
    ys = np.arange(len(rows), 0, -1)  # the report's first row on top
    for ax, metric, title in (
        (axes[0], "novel", "Mean over the novel bodies"),
        (axes[1], "worst_novel", "Worst body (lowest per-body mean)"),
    ):
        for y, row in zip(ys, rows, strict=True):
            values = np.array([run_distance(scores, metric) for scores in row.used])
            if values.size >= MIN_BOX:
                ax.boxplot(
                    [values],
                    positions=[y],
                    widths=0.55,
                    orientation="horizontal",
                    showfliers=False,
                    medianprops={"color": "black"},
                )
            else:
                ax.vlines(values.mean(), y - 0.3, y + 0.3, color="black", lw=1.5)
            look = style[row.identity.key]
            _scatter(
                ax,
                values,
                y + rng.uniform(-0.18, 0.18, values.size),
                s=24,
                color=look.colour,
                marker=look.marker,
                zorder=3,
                edgecolor="black",
                lw=0.4,
            )
        ax.axvline(0.0, color="grey", lw=0.5, zorder=0)
        ax.set_title(title, fontsize="medium")
        ax.set_xlabel(_distance_axis(max_steps))
    axes[0].set_yticks(ys)
    axes[0].set_yticklabels([f"{row.label} (n={len(row.used)})" for row in rows])
    axes[0].set_ylim(0.4, len(rows) + 0.6)
    if protocol:
        fig.suptitle(f"Novel-body distances under protocol {protocol}", fontsize="medium")
    if not rows:
        axes[0].text(0.5, 0.5, "no complete evaluations", ha="center", transform=axes[0].transAxes)
    else:
        fig.legend(handles=_box_legend(rows), loc="outside lower center", ncols=3, fontsize="small")
    return fig


def _box_legend(rows: Sequence[ModelRow]) -> list:
    """What the marks of :func:`score_figure` are, for the kinds drawn."""
    handles = [
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            mfc="white",
            mec="black",
            mew=0.4,
            label="one run (colour and marker: model)",
        )
    ]
    if any(len(row.used) < MIN_BOX for row in rows):
        handles.append(
            Line2D(
                [],
                [],
                ls="",
                marker="|",
                ms=10,
                mec="black",
                mew=1.5,
                label=f"black bar: mean of the runs (fewer than {MIN_BOX})",
            )
        )
    if any(len(row.used) >= MIN_BOX for row in rows):
        handles.append(
            Line2D([], [], color="black", lw=1, label="box: quartiles, median; whiskers 1.5 IQR")
        )
    return handles


def score_vs_reduction(
    rows: Sequence[ModelRow],
    path: Path,
    style: Styles | None = None,
    protocol: str = "",
    max_steps: int | None = None,
) -> Path:
    """:func:`reduction_figure`, written to ``path``."""
    return save(reduction_figure(rows, style, protocol, max_steps), path)


def reduction_figure(
    rows: Sequence[ModelRow],
    style: Styles | None = None,
    protocol: str = "",
    max_steps: int | None = None,
):
    """Distance walked against ankle reduction (novel bodies only): each run's value as a small
    hollow mark, and a line through the means of each model's runs; a run's value at a
    reduction is its mean over the bodies with that reduction. Every run is drawn, so that a
    model whose runs split into walkers and standers shows two clusters where a mean ± std bar
    would show one long bar. Models are dodged sideways, so that their marks at one reduction
    stand side by side."""
    fig, ax = plt.subplots(figsize=(11, 5.5), layout="constrained")
    style = style or styles(rows)
    used = [row for row in rows if row.used]
    shift = _dodge(used)
    handles = []
    for k, row in enumerate(used):
        per_run: list[dict[float, float]] = []
        for scores in row.used:
            by_reduction: dict[float, list[float]] = defaultdict(list)
            for body, metres in scores.distance.items():
                if scores.reductions[body] > 0:
                    by_reduction[scores.reductions[body]].append(metres)
            per_run.append({r: float(np.mean(v)) for r, v in by_reduction.items()})
        xs = sorted({r for run in per_run for r in run})
        values = [[run[x] for run in per_run if x in run] for x in xs]
        look = style[row.identity.key]
        at = np.asarray(xs) + shift(k)
        runs_x = np.concatenate([np.full(len(v), x) for x, v in zip(at, values, strict=True)])
        _scatter(
            ax,
            runs_x,
            np.concatenate([np.asarray(v) for v in values]) if values else np.empty(0),
            s=14,
            marker=look.marker,
            facecolors="none",
            edgecolors=[look.colour],
            lw=0.7,
            alpha=0.8,
            zorder=2,
        )
        (line,) = ax.plot(
            at,
            [np.mean(v) for v in values],
            color=look.colour,
            ls=look.linestyle,
            marker=look.marker,
            ms=5,
            lw=1.4,
            zorder=3,
            label=f"{row.label} (n={len(row.used)})",
        )
        handles.append(line)
    ticks = _reductions(used)
    if ticks:
        ax.set_xticks(ticks)
    ax.axhline(0.0, color="grey", lw=0.5, zorder=0)
    ax.set_xlabel("ankle reduction (m; models side by side at each reduction)")
    ax.set_ylabel(_distance_axis(max_steps))
    under = f"\nprotocol {protocol}" if protocol else ""
    ax.set_title(
        f"Distance vs. leg reduction: line, mean of each model's runs; hollow marks, each run"
        f"{under}",
        fontsize="medium",
    )
    if handles:
        _legend_beside(fig, handles, title="model (line: mean; marks: runs)")
    return fig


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


# -- rule strips ----------------------------------------------------------------------------------


def rule_strips(
    deltas: dict[int, np.ndarray],
    counts: dict[int, int],
    title: str,
    path: Path,
    colour: tuple | None = None,
):
    """:func:`rule_figure`, written to ``path``."""
    return save(rule_figure(deltas, counts, title, colour), path)


def rule_figure(
    deltas: dict[int, np.ndarray], counts: dict[int, int], title: str, colour: tuple | None = None
):
    """Strip plot of the Δw each of the top rules produced in one episode, in the model's
    ``colour`` (the rules are told apart by their place on the x axis); the dots are an image
    in vector output (RASTER_POINTS)."""
    fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    rng = np.random.default_rng(0)
    for position, values in enumerate(deltas.values()):
        shown = values if values.size <= 4000 else rng.choice(values, 4000, replace=False)
        jitter = rng.uniform(-0.3, 0.3, shown.size)
        _scatter(ax, position + jitter, shown, s=2, alpha=0.4, color=colour, lw=0)
    ax.set_xticks(range(len(deltas)))
    ax.set_xticklabels([f"{rule}\n({counts[rule]})" for rule in deltas], fontsize="small")
    ax.axhline(0.0, color="grey", lw=0.5)
    ax.set_xlabel("rule (connections following it)")
    ax.set_ylabel("Δw per step")
    ax.set_title(title, fontsize="medium")
    return fig


# -- drawing and writing --------------------------------------------------------------------------


def _scatter(ax, x, y, **style):
    """``ax.scatter``, rasterised where it is dense (RASTER_POINTS)."""
    return ax.scatter(x, y, rasterized=np.size(x) > RASTER_POINTS, **style)


def _legend_beside(fig, handles: list, title: str | None = None):
    """The models' legend right of the axes, in columns of at most 18 entries."""
    return fig.legend(
        handles=handles,
        loc="outside right upper",
        fontsize="small",
        ncols=1 + (len(handles) - 1) // 18,
        title=title,
        title_fontsize="small",
        alignment="left",
    )


def save(fig, path: Path) -> Path:
    """Write the figure, whole or not at all (antmorph.atomic: a full disk or Ctrl-C leaves no
    truncated figure, and an error names it); an SVG keeps its text as text (editable,
    searchable), not as paths; a PDF embeds its fonts as TrueType (Type 42), as journals ask."""
    from antmorph.atomic import replacing

    path.parent.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    with (
        plt.rc_context({"svg.fonttype": "none", "pdf.fonttype": 42}),
        replacing(path) as partial,
    ):
        fig.savefig(partial, dpi=DPI)
    plt.close(fig)
    return path
