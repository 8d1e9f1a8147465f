"""The report as a library call: :func:`build_report` reads Table 1, the paper's comparisons
and the lineage from an open store; :func:`render_text`, :func:`report_json`,
:func:`write_figures` and :func:`write_report` show or write it. `antmorph report` and a
study's report task (:mod:`antmorph.study.runner`) both call these.

A :class:`Report` holds the store it was built from: the figures read generations and
checkpoints, and replay episodes, so it is written while that store is open.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console

from antmorph.atomic import write_text
from antmorph.evolution.external import is_external
from antmorph.report.scores import METRIC_WORDS  # the sentences' words; compare takes them here
from antmorph.text import command

if TYPE_CHECKING:
    from rich.table import Table

    from antmorph.evolution.evaluation import EvaluationProtocol
    from antmorph.report.figures import FigureOptions
    from antmorph.report.scores import ModelRow, RunScores
    from antmorph.report.statistics import Comparison
    from antmorph.store import RunInfo, RunStore

TEXT_COLUMNS = 160
"""Width of table1.txt's tables (the file is read in an editor, not a terminal)."""


Warn = Callable[[str], None]


@dataclass
class Report:
    """Table 1 of ``runs`` under ``protocol``: a row per model, the paper's comparisons where
    both sides exist, and the lineage of the runs (``store``: what it was read from;
    ``database``: the database its hints name, ``antmorph show RUN --db …``; None: this
    process's, :func:`antmorph.text.use_database`)."""

    store: RunStore
    runs: list[RunInfo]
    protocol: EvaluationProtocol
    rows: list[ModelRow]
    comparisons: list[Comparison]
    lineage: Table
    database: str | None = None
    primary: list[Comparison] = field(default_factory=list)
    """The declared primary comparisons, one family (:mod:`antmorph.report.primary`); with
    them, ``comparisons`` are the paper's others, an exploratory family of their own."""
    primary_missing: list[str] = field(default_factory=list)
    grid: Mapping[str, Sequence] = field(default_factory=dict)
    """A sweep's settings and their values (a study's ``--grid``): its rows are named by them
    and :attr:`grid_comparisons` compare the rows one setting apart."""
    grid_comparisons: list[Comparison] = field(default_factory=list)


def build_report(
    store: RunStore,
    runs: Sequence[RunInfo],
    protocol: EvaluationProtocol | str,
    *,
    include_unfinished: bool = False,
    database: str | None = None,
    primary: Sequence = (),
    grid: Mapping[str, Sequence] | None = None,
) -> Report:
    """The report of ``runs`` (as the store lists them) under ``protocol`` (or its name), read
    in one snapshot of the store; ``database``: what its hints call the store (see
    :class:`Report`); ``primary``: the declared comparisons
    (:class:`~antmorph.report.primary.Primary`), adjusted apart from the paper's others;
    ``grid``: a sweep's settings → values (:attr:`Report.grid`)."""
    from antmorph.evolution.evaluation import resolve_protocol
    from antmorph.report.pairing import LineageKeys
    from antmorph.report.primary import primary_comparisons
    from antmorph.report.scores import build_rows
    from antmorph.report.statistics import adjust
    from antmorph.report.tables import lineage_table

    with store.reading():
        if isinstance(protocol, str):
            protocol = resolve_protocol(store, protocol)
        runs = list(runs)
        rows = build_rows(store, runs, protocol, include_unfinished=include_unfinished)
        grid = dict(grid or {})
        name_by_grid(rows, grid)
        keys = LineageKeys(store)
        declared, missing = primary_comparisons(rows, primary, keys) if primary else ([], [])
        if primary:  # the paper's others, apart from the declared ones, as a family of their own
            taken = {(c.a, c.b, c.metric) for c in declared}
            others = paper_comparisons(rows, keys, family=None)
            paper = adjust([c for c in others if (c.a, c.b, c.metric) not in taken], "exploratory")
        else:
            paper = paper_comparisons(rows, keys, grid=grid)
        return Report(
            store,
            runs,
            protocol,
            rows,
            paper,
            lineage_table(store, runs),
            database,
            declared,
            missing,
            grid,
            grid_comparisons(rows, grid, keys) if grid else [],
        )


def report_json(report: Report, figures: Sequence[Path] = ()) -> dict:
    """What `antmorph report --json` prints (``figures``: the paths written, if any)."""
    from antmorph.report.tables import rows_json

    protocol = report.protocol
    return {
        "protocol": {"name": protocol.name, **protocol.definition},
        "rows": rows_json(report.rows),
        "comparisons": [c.to_json() for c in report.comparisons],
        "primary": [c.to_json() for c in report.primary],
        **({"grid": [c.to_json() for c in report.grid_comparisons]} if report.grid else {}),
        "figures": [str(p) for p in figures],
    }


def render_text(report: Report, out: Console, figures: Sequence[Path] = ()) -> None:
    """Table 1, the left-out runs, the runs, the comparisons, the per-body breakdown and the
    lineage, then a line per figure written: `antmorph report`'s text."""
    from antmorph.report.tables import (
        breakdown_table,
        comparison_lines,
        comparisons_table,
        left_out_lines,
        novel_note,
        runs_table,
        table_one,
        worst_note,
    )

    rows, protocol, paper = report.rows, report.protocol, report.comparisons
    hint = {} if report.database is None else {"database": report.database}
    out.print(table_one(rows, protocol))
    for note in (novel_note(protocol), worst_note(rows)):
        if note is not None:
            out.print(note, markup=False)
    for line in left_out_lines(rows, database=report.database):
        out.print(line, markup=False)
    if any(row.used for row in rows):
        out.print(runs_table(rows))
    if report.primary:
        out.print(comparisons_table(report.primary, "Primary comparisons (declared in advance)"))
        for line in comparison_lines(report.primary):
            out.print(line, markup=False)
    for line in report.primary_missing:
        out.print(line, markup=False)
    if paper:
        title = "The paper's comparisons (per-run scores)"
        if report.primary or report.primary_missing:
            title = "Exploratory: the paper's other comparisons (adjusted among themselves)"
        out.print(comparisons_table(paper, title))
        for line in comparison_lines(paper):
            out.print(line, markup=False)
    if report.grid_comparisons:
        settings = ", ".join(report.grid)
        title = f"The grid's comparisons: rows one setting apart ({settings}), the rest held"
        out.print(comparisons_table(report.grid_comparisons, title))
        for line in comparison_lines(report.grid_comparisons):
            out.print(line, markup=False)
    scores = [s for row in rows for s in (*row.used, *(s for s, _ in row.left_out))]
    evaluated = [s for s in scores if s.per_body or s.others]
    if evaluated:
        out.print(breakdown_table(evaluated, protocol))
    else:
        out.print(
            f"no evaluations yet: run `{command('evaluate', 'RUN', **hint)}` for scores",
            markup=False,
        )
    out.print(report.lineage)
    for path in figures:
        out.print(f"wrote {path}", markup=False)


def write_report(
    report: Report, directory: Path | str, *, figures: bool = True, warn: Warn | None = None
) -> Path:
    """Into ``directory``: table1.txt (the report's text, TEXT_COLUMNS wide, ending with the
    figures written), report.json (the report's JSON, as `report --json` prints it without
    --plots: its figure list is empty) and, if ``figures``, figures/ (as `report --plots`).
    Each file is written whole or not at all. ``warn``: told why filmstrips are missing."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = write_figures(report, directory / "figures", warn=warn) if figures else []
    text = io.StringIO()
    render_text(report, Console(file=text, width=TEXT_COLUMNS, highlight=False), written)
    write_text(directory / "table1.txt", text.getvalue())
    write_text(directory / "report.json", json.dumps(report_json(report), indent=1) + "\n")
    return directory


# -- the comparisons ------------------------------------------------------------------------------


def paper_comparisons(
    rows: Sequence[ModelRow],
    keys,
    family: str | None = "paper",
    grid: Mapping[str, Sequence] | None = None,
) -> list[Comparison]:
    """Every reduced rule set against αABCD, and αABCD against the static network, where
    both rows exist: the comparisons the paper's conclusions rest on, as one family (Holm and
    BH over them; ``family`` None: unadjusted, for the caller to adjust), each seed by seed where
    the runs share a lineage (``keys``: :class:`~antmorph.report.pairing.LineageKeys`). With a
    ``grid``, within each grid point: its rule sets against its αABCD, never another point's."""
    from antmorph.report.pairing import compare_rows
    from antmorph.report.statistics import adjust

    if grid:
        points: dict[tuple, list[ModelRow]] = {}
        for row in rows:
            points.setdefault(_grid_point(row, grid), []).append(row)
        found = [c for point in points.values() for c in paper_comparisons(point, keys, None)]
        return found if family is None else adjust(found, family)

    def kind(row) -> str | None:
        config = row.identity.config
        if config.get("model") == "static" and not config.get("input_noise"):
            return "static"
        if config.get("model") == "hebbian":
            plain = config.get("n_rules") is None and not config.get("merge_at")
            return "abcd" if plain and row.identity.branch is None else "rules"
        return None

    def first(name: str):
        return next((r for r in rows if kind(r) == name and r.used), None)

    abcd, static = first("abcd"), first("static")
    pairs = [(r, abcd) for r in rows if abcd is not None and kind(r) == "rules" and r.used]
    if abcd is not None and static is not None:
        pairs.append((abcd, static))
    comparisons = [
        compare_rows(a, b, metric, keys, what=METRIC_WORDS[metric])
        for a, b in pairs
        for metric in ("novel", "worst_novel")
    ]
    return comparisons if family is None else adjust(comparisons, family)


GRID_METRICS = ("original", "novel")
"""What a sweep's rows are compared on: the training objective and the bodies it never saw."""


def grid_comparisons(
    rows: Sequence[ModelRow], grid: Mapping[str, Sequence], keys
) -> list[Comparison]:
    """Each pair of evaluated rows one grid setting apart (the same model, or branches from
    the same merge, with every other setting equal): that setting's effect with the others held,
    the later value of the grid's order against the earlier (A − B), on :data:`GRID_METRICS`,
    adjusted as one family ("grid")."""
    from antmorph.report.pairing import compare_rows
    from antmorph.report.statistics import adjust

    evaluated = [row for row in rows if row.used]
    pairs = []
    for i, first in enumerate(evaluated):
        for second in evaluated[i + 1 :]:
            setting = _one_apart(first, second, grid)
            if setting is None:
                continue
            order = [_key(v) for v in grid[setting]]
            places = [_key(row.identity.config.get(setting)) for row in (first, second)]
            earlier, later = (order.index(p) if p in order else len(order) for p in places)
            pairs.append((second, first) if later > earlier else (first, second))
    comparisons = [
        compare_rows(a, b, metric, keys, what=METRIC_WORDS[metric])
        for a, b in pairs
        for metric in GRID_METRICS
    ]
    return adjust(comparisons, "grid")


def _one_apart(a: ModelRow, b: ModelRow, grid: Mapping[str, Sequence]) -> str | None:
    """The one grid setting two rows differ in, where they are the same model (or branches of
    the same merge generation and rule count) otherwise; None for any other pair."""
    shape = [None if r.identity.branch is None else r.identity.branch[1:] for r in (a, b)]
    if shape[0] != shape[1]:
        return None
    x, y = a.identity.config, b.identity.config
    differ = {k for k in {*x, *y} if x.get(k) != y.get(k)}
    return differ.pop() if len(differ) == 1 and next(iter(differ)) in grid else None


def name_by_grid(rows: Sequence[ModelRow], grid: Mapping[str, Sequence]) -> None:
    """A sweep's rows named by their model and grid settings, in the grid's order (``abcd* ·
    sigma_init=0.05 · popsize=64``), also the point that is the preset's own (unstarred); rows
    that would read alike keep the labels :func:`~antmorph.report.identity.labels` gave."""
    if not grid:
        return
    named = {
        row.identity.key: " · ".join(
            [row.identity.label, *(f"{k}={_shown(row.identity.config.get(k))}" for k in grid)]
        )
        for row in rows
    }
    values = list(named.values())
    for row in rows:
        if values.count(named[row.identity.key]) == 1:
            row.label = named[row.identity.key]


def _grid_point(row: ModelRow, grid: Mapping[str, Sequence]) -> tuple[str, ...]:
    return tuple(_key(row.identity.config.get(setting)) for setting in grid)


def _key(value) -> str:
    """A setting's value to compare by: a stored grid's (JSON) and a config's alike."""
    return json.dumps(list(value) if isinstance(value, tuple) else value)


def _shown(value) -> str:
    """A setting's value as `--set` takes it: ``0.05``, ``64,32``, ``true``, ``none``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ",".join(map(_shown, value)) or "none"
    return "none" if value is None else str(value)


def body_means(row: ModelRow) -> dict[str, float]:
    """Each body's mean score across the row's runs (novel bodies only)."""
    import numpy as np

    bodies: dict[str, list[float]] = {}
    for scores in row.used:
        for body, mean in scores.per_body.items():
            if body in scores.novel_bodies:
                bodies.setdefault(body, []).append(mean)
    return {body: float(np.mean(values)) for body, values in bodies.items()}


# -- the figures ----------------------------------------------------------------------------------


def write_figures(
    report: Report,
    directory: Path,
    fmt: str = "png",
    strip_steps: int | None = None,
    *,
    warn: Warn | None = None,
    options: FigureOptions | None = None,
) -> list[Path]:
    """Every figure of the report, one style per model in all of them (built once from every
    row, in ``options.palette``), each model called what ``options.labels`` says (Table 1
    keeps its own labels). Filmstrips and rule strips show a model's first counted run: a model
    with no run counted under the protocol gets neither (training curves show every trained
    run), nor does a policy from elsewhere (antmorph keeps its scores, not its network). A label
    for a model the report does not hold is refused before any figure is written."""
    from antmorph.report import figures

    options = options or figures.FigureOptions()
    store, protocol = report.store, report.protocol
    rows = options.relabelled(report.rows)
    with store.reading():
        style = figures.styles(rows, options.palette)
        written = [
            figures.training_curves(
                store,
                rows,
                directory / f"training_curves.{fmt}",
                style,
                options.x,
                protocol.max_steps,
            )
        ]
        under = f"{protocol.name} ({protocol.describe()})"
        if any(row.used for row in rows):
            for draw, name in (
                (figures.score_boxes, "novel_score_boxes"),
                (figures.score_vs_reduction, "score_vs_reduction"),
            ):
                path = directory / f"{name}.{fmt}"
                written.append(draw(rows, path, style, under, protocol.max_steps))
        written += _filmstrips(report, rows, directory, warn)
        for row in rows:
            if not row.used or is_external(row.used[0].run.config):
                continue  # nothing counted; or a policy from elsewhere, whose network is not kept
            run = row.used[0].run
            strips = _rule_deltas(store, run, strip_steps)
            if strips is not None:
                deltas, counts, steps, seed = strips
                path = directory / f"rule_strips_run{run.id}.{fmt}"
                title = (
                    f"Top-10 rules of {run.name} ({row.label})\nΔw over one episode: "
                    f"standard body, episode seed {seed}, {steps} steps"
                )
                written.append(
                    figures.rule_strips(deltas, counts, title, path, style[row.identity.key].colour)
                )
    return written


def _filmstrips(
    report: Report, rows: Sequence[ModelRow], directory: Path, warn: Warn | None
) -> list[Path]:
    """Per model with a counted run, 8 frames of its first run's ES mean on the standard body
    and on that run's own worst body (its lowest per-body mean of the novel bodies, named in
    the title with its distance), episode 0 as `evaluate` plays it under the protocol, titled
    with the model (as ``rows`` call it) and the run. Without an OpenGL back end the report
    goes on without them and ``warn`` is told why."""
    from antmorph.render import filmstrip
    from antmorph.render.backend import BackendError

    protocol, written = report.protocol, []
    for index, row in enumerate(rows, start=1):
        if not row.used or is_external(row.used[0].run.config):
            continue  # no counted run: nothing to film; a policy from elsewhere: nothing kept

        scores = row.used[0]
        run = scores.run
        path = directory / f"filmstrip_{index}_run{run.id}.png"  # frames: PNG only
        bodies, shown = filmstrip_bodies(scores, protocol)
        title = (
            f"{row.label} · run {run.id} {run.name} · {shown} · evaluation episode 0 of protocol "
            f"{protocol.name}, {protocol.max_steps} steps"
        )
        try:
            written.append(
                filmstrip(report.store, run.id, bodies, path, steps=protocol.max_steps, title=title)
            )
        except BackendError as error:
            if warn is not None:
                warn(f"no filmstrips: {error}")
            break
    return written


def filmstrip_bodies(scores: RunScores, protocol: EvaluationProtocol) -> tuple[list, str]:
    """The bodies of a run's filmstrip, the standard body and the run's own worst body (its
    lowest per-body mean of the protocol's novel bodies, whichever leg and reduction that is),
    and the words of the title that name them with the worst body's distance."""
    worst = scores.worst_body
    if worst is None:  # no novel body scored: the standard body alone
        return ["standard"], "standard body"
    body = next(b for b in protocol.bodies if b.name == worst)  # the body itself, not its name
    return ["standard", body], (
        f"standard body and the run's worst body, {worst} ({scores.distance[worst]:+.2f} m per "
        "1,000 steps, its mean under the protocol)"
    )


def _rule_deltas(store: RunStore, run, steps: int | None):
    """Δw of the ten most-followed rules over evaluation episode 0 of the ES mean on the
    standard body (the episode `evaluate` scores first)."""
    from antmorph.env.morphology import standard
    from antmorph.evolution.checkpoints import decode
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.episode import Episode
    from antmorph.evolution.evaluation import episode_seed
    from antmorph.policies import DeltaRecorder, HebbianPolicy, rule_usage

    checkpoint = store.latest_checkpoint(run.id)
    config = RunConfig.from_dict(run.config)
    if checkpoint is None:
        return None
    spec, params = decode(config, run.seed, checkpoint)
    if spec.assignment is None:  # a static network: no rules
        return None
    steps = steps or config.episode_steps
    episode = Episode(spec, max_steps=steps, port_version=config.port_version)
    recorder = DeltaRecorder(spec, max_steps=steps)
    assert isinstance(episode.policy, HebbianPolicy)  # a network with rules: a Hebbian one
    episode.policy.recorder = recorder
    seed = episode_seed(run.seed, standard(), 0)
    outcome = episode.run(params, seed=seed, training=False)
    assert spec.n_rules is not None  # set with the assignment
    usage = rule_usage(spec.assignment, spec.n_rules)
    counts = {int(rule): int(usage[rule]) for rule in recorder.rules}
    return recorder.as_dict(), counts, outcome.steps, seed
