"""The paper's Table 1, the per-body breakdown, comparisons and lineage as rich tables, and the
same numbers as JSON. User text (run names, labels) is never read as rich markup, nor sent to the
terminal with its escape sequences."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from rich.markup import escape as markup_escape
from rich.table import Table

from antmorph.evolution import external
from antmorph.evolution.evaluation import EvaluationProtocol, EvaluationResult
from antmorph.report.scores import METRICS, ModelRow, RunScores
from antmorph.report.statistics import BodyComparison, Comparison
from antmorph.store import RunInfo, RunStore
from antmorph.text import command, plural, printable


def _text(value: object) -> str:
    """User text (a name, a label, a protocol) as markup that reads as itself: no markup, and
    no control or format character (``text.printable``)."""
    return markup_escape(printable(value))


def mean_std(values: Sequence[float]) -> str:
    """'mean ± std' across runs (sample std, ddof 1); one value alone; '-' for none."""
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return "-"
    digits = 0 if abs(np.mean(values)) >= 100 else 1  # the paper's thousands, a demo's units
    if len(values) == 1:
        return f"{values[0]:,.{digits}f}"
    return f"{np.mean(values):,.{digits}f} ± {np.std(values, ddof=1):,.{digits}f}"


IDENTIFIER: dict[str, Any] = {"overflow": "fold"}  # add_column keywords
"""A column of names users type next (runs, presets, models, tasks): in a narrow terminal such a
name is folded onto more lines, never cut to "medi…" (the other columns keep their share)."""


def table_one(rows: Sequence[ModelRow], protocol: EvaluationProtocol) -> Table:
    """Parameters and scores per model, mean ± std across the runs that count, with the distance
    walked on the standard body (metres per 1,000 steps) and how many runs walk (at least
    :data:`~antmorph.report.scores.WALKS_M` m): a row of walkers and standers is read by that
    count, which its mean and std hide."""
    table = Table(
        title=f"Table 1: scores under protocol {_text(protocol.name)!s} ({protocol.describe()}); "
        "mean ± std across runs",
        title_justify="left",
    )
    for column in (
        "model",
        "id",
        "runs",
        "left out",
        "parameters",
        "orig. score",
        "novel score",
        "worst novel",
        "m / 1k steps",
        "walk",
    ):
        identifier = IDENTIFIER if column in ("model", "id") else {}
        table.add_column(column, justify="left" if identifier else "right", **identifier)
    for row in rows:
        table.add_row(
            _text(row.label),
            row.identity.short,
            str(len(row.used)),
            str(len(row.left_out)) if row.left_out else "-",
            f"{row.parameters:,}" if row.parameters else "-",
            *(mean_std(row.values(metric).tolist()) for metric in METRICS),
            mean_std(row.values("walked").tolist()),
            f"{row.walkers} of {len(row.used)}" if row.used else "-",
        )
    return table


def novel_note(protocol: EvaluationProtocol) -> str | None:
    """What the novel columns average under a protocol that is not the paper's (None under
    ``paper``, ``quick`` or any protocol of their bodies): its novel bodies, by name."""
    if protocol.is_paper_shaped():
        return None
    novel = [body.name for body in protocol.novel_bodies()]
    if not novel:
        return f"novel columns: protocol {protocol.name} has no novel body (none is changed)"
    return (
        f"novel columns: protocol {protocol.name}'s {plural(len(novel), 'novel body')} "
        f"(every body with a shorter ankle or another change), not the paper's 30: "
        + ", ".join(novel)
    )


def worst_note(rows: Sequence[ModelRow]) -> str | None:
    """A line under Table 1 when its worst-body column is noise: no counted run's novel bodies
    score differently at all (one-way F, p ≥ 0.05 in every run)."""
    ps = [s.body_effect_p for row in rows for s in row.used if s.body_effect_p is not None]
    if not ps or min(ps) < 0.05:
        return None
    return (
        f"worst novel: in none of {plural(len(ps), 'run')} do the novel bodies score differently "
        f"(one-way F over each run's episodes, smallest p = {min(ps):.2f}): the column is the "
        "lowest of noisy means, not a body the policy handles worst; `report --json` gives each "
        "run's 10 % quantile over bodies (novel_q10) and its body_effect_p"
    )


def left_out_lines(rows: Sequence[ModelRow], *, database: object = None) -> list[str]:
    """Why each run that is not counted was left out, one line each; what a star means
    (``database``: as :func:`antmorph.text.command` takes it; None: this process's)."""
    hint = {} if database is None else {"database": database}
    lines = [
        printable(f"left out of {row.label}: run {scores.run.id} {scores.run.name}: {reason}")
        for row in rows
        for scores, reason in row.left_out
    ]
    if any("*" in row.label for row in rows):
        shown_command = command("show", "RUN", **hint)
        lines.append(f"* settings differ from the preset's own: `{shown_command}` lists them")
    return lines


def runs_table(rows: Sequence[ModelRow]) -> Table:
    """Every run that counts, with its own scores: what the row's mean ± std is made of."""
    table = Table(title="Runs in Table 1", title_justify="left")
    for column in (
        "model",
        "run",
        "seed",
        "generation",
        "orig.",
        "novel",
        "worst novel",
        "worst body",
        "best body",
    ):
        identifier = IDENTIFIER if column in ("model", "run") else {}
        table.add_column(column, justify="left" if identifier else "right", **identifier)
    for row in rows:
        for s in row.used:
            table.add_row(
                _text(row.label),
                _text(f"{s.run.id} {s.run.name}"),
                str(s.run.seed),
                str(s.generation),
                *(_number(s.metric(m), _digits(s.metric(m))) for m in METRICS),
                s.worst_body or "-",
                s.best_body or "-",
            )
    return table


def breakdown_table(scores: Sequence[RunScores], protocol: EvaluationProtocol) -> Table:
    """Mean score of every run on every body: the protocol's bodies first, then every other
    evaluation (custom bodies, short checks), labelled with how it was asked for."""
    table = Table(title="Per-body mean scores", title_justify="left")
    table.add_column("body")
    table.add_column("evaluation")
    for s in scores:
        table.add_column(_text(f"{s.run.id} {s.run.name}"), justify="right")
    for body in protocol.bodies:
        if any(body.name in s.per_body for s in scores):
            cells = [_number(s.per_body.get(body.name), 1) for s in scores]
            table.add_row(body.name, _text(protocol.name), *cells)
    extra = sorted({(o.label, b) for s in scores for o in s.others for b in o.per_body})
    for label, name in extra:
        cells = []
        for s in scores:
            values = [o.per_body[name] for o in s.others if o.label == label and name in o.per_body]
            cells.append(_number(values[0] if values else None, 1))
        table.add_row(_text(name), _text(label), *cells)
    return table


def comparisons_table(comparisons: Sequence[Comparison], title: str) -> Table:
    """One row per comparison: the runs (``5 paired`` where the design pairs them by seed), the
    mean difference with its 95 % interval (Welch's, or the paired t), the Hodges–Lehmann shift
    with its exact interval and the confidence it holds, the test's raw p, and the Holm p and BH
    q within the comparisons' family; the methods are named in ``compare --json``."""
    table = Table(title=title, title_justify="left")
    columns = ("A", "B", "metric", "runs", "A − B [95% CI]", "H–L [CI, level]", "test", "p")
    for column in (*columns, "Holm p", "BH q", "δ"):
        table.add_column(column, justify="left" if column in ("A", "B", "metric") else "right")
    for c in comparisons:
        d = _digits(c.difference)
        difference = _number(c.difference, d, signed=True)
        if c.ci_low is not None:
            difference += f" [{c.ci_low:+,.{d}f}, {c.ci_high:+,.{d}f}]"
        shift = "-"
        if c.shift is not None:
            shift = (
                f"{c.shift.estimate:+,.{d}f} [{c.shift.low:+,.{d}f}, {c.shift.high:+,.{d}f}, "
                f"{c.shift.confidence:.0%}]"
            )
        table.add_row(
            _text(c.a),
            _text(c.b),
            c.metric,
            f"{c.pairs} paired" if c.paired else f"{len(c.a_values)} vs {len(c.b_values)}",
            difference,
            shift,
            "-" if c.test_method is None else ("signed-rank" if c.paired else "Mann–Whitney"),
            _p_cell(c.p_value),
            _p_cell(c.p_holm),
            _p_cell(c.q_bh),
            "-" if c.cliffs_delta is None else f"{c.cliffs_delta:+.2f}",
        )
    return table


def _p_cell(p: float | None) -> str:
    return "-" if p is None else f"{p:.3g}"


def comparison_lines(
    comparisons: Sequence[Comparison],
    bodies: Sequence[BodyComparison | None] = (),
    walkers: Sequence = (),
) -> list[str]:
    lines = [f"{c.metric}: {c.sentence}" for c in comparisons]
    lines += [f"per body: {b.sentence}" for b in bodies if b is not None]
    lines += [f"walkers: {w.sentence}" for w in walkers]
    return [printable(line) for line in lines]  # sentences name the models


def evaluation_summary(name: str, result: EvaluationResult, scores: RunScores) -> Table:
    """One screen after `evaluate`: what is stored, and the scores once it is complete."""
    protocol = result.protocol
    table = Table(title=f"Evaluation of {_text(name)}", title_justify="left", show_header=False)
    table.add_column(style="bold")
    table.add_column(justify="right")
    table.add_row("protocol", f"{_text(protocol.name)}: {protocol.describe()}")
    if external.is_external(scores.run.config):
        table.add_row("policy", f"external: {_text(scores.run.config.get('description') or '-')}")
    else:
        table.add_row("ES mean of generation", str(result.generation))
    table.add_row(
        "episodes stored",
        f"{len(result.episodes):,} of {protocol.size:,} ({result.added:,} computed now)",
    )
    by_body = scores.per_body
    if scores.complete:
        if scores.original is not None:
            table.add_row("original score", _number(scores.original, 1))
        if scores.novel is not None:
            worst, best = scores.worst_body, scores.best_body
            assert worst is not None and best is not None  # a novel mean: bodies to rank
            table.add_row("novel mean", _number(scores.novel, 1))
            table.add_row("worst body", f"{worst}  {by_body[worst]:,.1f}")
            table.add_row("best body", f"{best}  {by_body[best]:,.1f}")
        if scores.novel is None and scores.original is None:
            for body, mean in by_body.items():
                table.add_row(body, _number(mean, 1))
    else:
        table.add_row("scores", "incomplete: run `antmorph evaluate` again to continue")
    return table


def lineage_table(store: RunStore, runs: Sequence[RunInfo]) -> Table:
    """Where each run came from: parent and the merge event it branched from."""
    table = Table(title="Lineage", title_justify="left")
    for column in ("run", "state", "parent", "from merge", "children"):
        table.add_column(column)
    for run in runs:
        lineage = store.lineage(run.id)
        parent = lineage.ancestors[0].name if lineage.ancestors else "-"
        table.add_row(
            _text(f"{run.id} {run.name}"),
            run.state,
            _text(parent),
            str(run.branched_from_merge_id or "-"),
            ", ".join(str(child.id) for child in lineage.children) or "-",
        )
    return table


def _digits(value: float | None) -> int:
    return 0 if value is not None and math.isfinite(value) and abs(value) >= 100 else 1


def _number(value: float | None, digits: int = 0, signed: bool = False) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:{'+' if signed else ''},.{digits}f}"


# -- JSON --------------------------------------------------------------------------------------


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def run_json(s: RunScores) -> dict:
    return {
        "id": s.run.id,
        "name": s.run.name,
        "seed": s.run.seed,
        "state": s.run.state,
        "generation": s.generation,
        "complete": s.complete,
        "episodes_stored": s.episodes_stored,
        "episodes_needed": s.episodes_needed,
        **{metric: _finite(s.metric(metric)) for metric in METRICS},
        "walked_m_per_1000_steps": _finite(s.walked),
        "walks": s.walks,
        "novel_q10": _finite(s.novel_q10),
        "body_effect_p": _finite(s.body_effect_p),
        "worst_body": s.worst_body,
        "best_body": s.best_body,
        "per_body": {body: _finite(mean) for body, mean in s.per_body.items()},
        "other_evaluations": {o.label: o.per_body for o in s.others},
    }


def rows_json(rows: Sequence[ModelRow]) -> list[dict]:
    out = []
    for row in rows:
        summary = {}
        for metric in METRICS:
            values = row.values(metric)
            summary[metric] = {
                "mean": _finite(float(values.mean())) if values.size else None,
                "std": _finite(float(values.std(ddof=1))) if values.size > 1 else None,
                "n": int(values.size),
            }
        out.append(
            {
                "label": row.label,
                "model_id": row.identity.key,
                "parameters": row.parameters,
                "config": row.identity.config,
                "branch": row.identity.branch,
                **summary,
                "walkers": row.walkers,
                "runs": [run_json(s) for s in row.used],
                "left_out": [{"run": run_json(s), "reason": reason} for s, reason in row.left_out],
            }
        )
    return out
