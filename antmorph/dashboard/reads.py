"""What the dashboard shows, read from one database as plain values (dicts, lists, numbers).

Every function here reads through a read-only :class:`~antmorph.api.Client` and the library
functions the commands use (``run_summary_json``, ``IdentityResolver``, ``build_report``,
``build_comparison``, ``task_json``), so a page and the command it mirrors cannot disagree.
Each public function reads one snapshot (``store.reading()``): a run committing meanwhile never
shows half a generation. Nothing here writes; the store refuses it besides (``mode=ro``).

The live endpoints ask "what changed after generation N": :func:`curves` reads the summary
columns of the newer generations only (never the population's fitness blobs), so a poll costs
two index seeks, whatever the run's length.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from typing import Any

import numpy as np
import sqlalchemy as sa

from antmorph.api.client import Client
from antmorph.evolution import external
from antmorph.report.export import run_summary_json
from antmorph.report.identity import IdentityResolver
from antmorph.store.models import GenerationRow
from antmorph.store.records import RunSummary
from antmorph.store.studies import StudyStore
from antmorph.text import command

CURVE_COLUMNS = (
    "generation",
    "fitness_mean",
    "fitness_max",
    "fitness_min",
    "fitness_std",
    "sigma",
    "learning_rate",
    "rule_count",
    "env_steps",
    "wall_time_s",
)
"""The per-generation columns a curve poll sends: the summaries, never the fitness blob."""

INTEGRAL = frozenset({"generation", "rule_count", "env_steps"})


def _number(value: Any) -> float | None:
    """A float for JSON: NaN and infinities (no finite fitness) as None."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def database_name(client: Client) -> str:
    """What the pages call the database: the file path, or the URL without its password."""
    from antmorph.text import without_password

    return without_password(client.location)


# -- runs -----------------------------------------------------------------------------------------


def _latest_means(client: Client) -> dict[int, tuple[float | None, float | None]]:
    """Each run's last generation's (mean, max) fitness: one grouped query."""
    last = (
        sa.select(GenerationRow.run_id, sa.func.max(GenerationRow.generation).label("g"))
        .group_by(GenerationRow.run_id)
        .subquery()
    )
    query = sa.select(
        GenerationRow.run_id, GenerationRow.fitness_mean, GenerationRow.fitness_max
    ).join(last, (GenerationRow.run_id == last.c.run_id) & (GenerationRow.generation == last.c.g))
    with client.store.db.transaction(write=False) as session:
        return {run: (_number(m), _number(x)) for run, m, x in session.execute(query)}


def _shown_labels(identity: IdentityResolver, summaries) -> dict[int, str]:
    """Run id → its model's label as Table 1 and ``antmorph.open(...).runs()`` show it: told
    apart from the other models of the database (``demo* · 12 gen`` vs ``demo* · 50 gen``)."""
    from antmorph.report.identity import labels

    shown = labels([identity(s.run) for s in summaries])
    return {s.run.id: shown[identity(s.run).key] for s in summaries}


def study_of_runs(client: Client) -> dict[str, list[str]]:
    """Run name → the studies that plan it (a run of a study is named by its plan)."""
    from antmorph.study.specs import trained_names

    found: dict[str, list[str]] = defaultdict(list)
    studies = StudyStore(client.store)
    for name in studies.names():
        for run in trained_names(studies.get(name).tasks):
            found[run].append(name)
    return found


def runs(client: Client) -> list[dict[str, Any]]:
    """Every run as the runs page lists it: ``antmorph runs --json``'s fields, and the model's
    Table 1 label, the latest mean and max, the progress, the ETA of a running run and the
    studies that plan it."""
    with client.store.reading():
        summaries = client.store.list_runs(damaged=[])
        identity = IdentityResolver(client.store)
        latest = _latest_means(client)
        studies = study_of_runs(client)
        shown = _shown_labels(identity, summaries)
        rows = []
        for summary in summaries:
            row = run_summary_json(summary)
            run = summary.run
            row["label"] = shown[run.id]
            row["model_id"] = identity(run).key
            row["external"] = external.is_external(run.config)
            row["latest_mean"], row["latest_max"] = latest.get(run.id, (None, None))
            row["best_mean"] = _number(row["best_mean"])
            row["studies"] = studies.get(run.name, [])
            total, done = row["generations"], row["generations_done"]
            row["progress"] = done / total if total else None
            rows.append(row)
    return rows


SORTS = {
    "id": lambda r: r["id"],
    "name": lambda r: r["name"],
    "state": lambda r: (r["state"], r["id"]),
    "model": lambda r: (r["label"], r["seed"]),
    "started": lambda r: r["started_at"] or 0,
    "best": lambda r: -math.inf if r["best_mean"] is None else r["best_mean"],
    "latest": lambda r: -math.inf if r["latest_mean"] is None else r["latest_mean"],
    "progress": lambda r: r["progress"] or 0,
}
"""The runs page's sort keys; ``best``, ``latest``, ``progress`` and ``started`` sort highest
first, the rest lowest first."""
DESCENDING = {"best", "latest", "progress", "started"}


def filtered(
    rows: list[dict[str, Any]],
    *,
    state: str = "",
    model: str = "",
    tag: str = "",
    study: str = "",
    q: str = "",
    sort: str = "id",
) -> list[dict[str, Any]]:
    """The runs a page's filters keep (each empty filter keeps everything), sorted: ``q``
    matches the name, preset, label, tags or note, case-insensitively."""
    needle = q.strip().lower()

    def keep(row: dict[str, Any]) -> bool:
        if state and row["state"] != state:
            return False
        if model and row["label"] != model:
            return False
        if tag and tag not in row["tags"]:
            return False
        if study and study not in row["studies"]:
            return False
        if needle:
            text = " ".join(
                [row["name"], row["preset"] or "", row["label"], row["note"] or "", *row["tags"]]
            )
            return needle in text.lower()
        return True

    key = sort if sort in SORTS else "id"
    return sorted(filter(keep, rows), key=SORTS[key], reverse=key in DESCENDING)


def choices(rows: list[dict[str, Any]]) -> dict[str, list[str]]:
    """The values each filter of the runs page offers: those the runs have."""
    return {
        "state": sorted({r["state"] for r in rows}),
        "model": sorted({r["label"] for r in rows}),
        "tag": sorted({t for r in rows for t in r["tags"]}),
        "study": sorted({s for r in rows for s in r["studies"]}),
    }


# -- a run ----------------------------------------------------------------------------------------


def curves(client: Client, run: int | str, after: int = -1) -> dict[str, Any]:
    """The run's state and every generation after ``after`` (summaries, columns of
    :data:`CURVE_COLUMNS`), with all its merges: what the run page's poll appends. ``run`` is
    an id or a name, as in the page's address (a name once matched no generation)."""
    columns = [getattr(GenerationRow, name) for name in CURVE_COLUMNS]
    with client.store.reading():
        info = client.store.get_run(run)
        run_id = info.id
        query = (
            sa.select(*columns)
            .where(GenerationRow.run_id == run_id, GenerationRow.generation > after)
            .order_by(GenerationRow.generation)
        )
        with client.store.db.transaction(write=False) as session:
            found = list(session.execute(query))
        merges = client.store.merge_events(run_id)
        last = after if not found else int(found[-1][0])
        total = info.config.get("generations") if isinstance(info.config, dict) else None
        per = client.store.pace(run_id) if info.state == "RUNNING" else None
    done = last + 1
    return {
        "id": info.id,
        "state": info.state,
        "heartbeat_at": info.heartbeat_at,
        "last": last,
        "generations_done": done,
        "generations": total,
        "eta_s": RunSummary(info, last, None, per).eta_s,
        "columns": {
            name: [int(row[i]) if name in INTEGRAL else _number(row[i]) for row in found]
            for i, name in enumerate(CURVE_COLUMNS)
        },
        "merges": [
            {
                "id": e.id,
                "generation": e.generation,
                "rules_before": e.rules_before,
                "rules_after": e.rules_after,
                "inertia": _number(e.inertia),
            }
            for e in merges
        ],
    }


def _flat(value: Any, prefix: str = "") -> list[tuple[str, str]]:
    """A nested dict as (dotted key, text) pairs, for a settings or provenance table."""
    if isinstance(value, dict):
        pairs = []
        for key, inner in value.items():
            pairs += _flat(inner, f"{prefix}{key}.")
        return pairs
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        pairs = []
        for i, inner in enumerate(value):
            pairs += _flat(inner, f"{prefix}{i}.")
        return pairs
    text = ", ".join(map(str, value)) if isinstance(value, list | tuple) else str(value)
    return [(prefix.rstrip("."), text)]


def run(client: Client, ref: int | str, database: str | None) -> dict[str, Any]:
    """Everything the run page shows: the run, its model, lineage, settings, each stint's
    provenance, its merges with the branch command for each, its evaluations per protocol and
    body, and the commands that branch, render and plot it. ``database``: what the commands
    name with ``--db`` (its password masked), None for the default one."""
    details = client.run(ref)
    evaluations = client.evaluations(details.id)
    merges = client.merges(details.id)
    with client.store.reading():
        summary = next(
            (s for s in client.store.list_runs(damaged=[]) if s.run.id == details.id), None
        )
    done = 0 if summary is None or summary.last_generation is None else summary.last_generation + 1
    config = details.config if isinstance(details.config, dict) else details.config.to_dict()

    def cmd(*words: object) -> str:
        return command(*words, database=database)

    by_body: list[dict[str, Any]] = []
    if not evaluations.empty:
        grouped = evaluations.groupby(["protocol", "max_steps", "morphology"], dropna=False)
        for (protocol, steps, body), part in grouped:
            by_body.append(
                {
                    "protocol": protocol,
                    "max_steps": None if steps is None or np.isnan(steps) else int(steps),
                    "body": body,
                    "episodes": len(part),
                    "mean": _number(part["score"].mean()),
                    "std": _number(part["score"].std(ddof=1)) if len(part) > 1 else None,
                    "progress": _number(part["progress"].mean()),
                    "generation": int(part["generation"].max()),
                }
            )
    return {
        "id": details.id,
        "name": details.name,
        "preset": details.preset,
        "seed": details.seed,
        "state": details.state,
        "label": details.label,
        "model_id": details.model_id,
        "tags": list(details.tags),
        "note": details.note,
        "external": details.external,
        "generations_done": done,
        "generations": config.get("generations"),
        "best_mean": None if summary is None else _number(summary.best_mean_fitness),
        "settings": _flat(config),
        "parent": None if details.parent is None else _run_link(details.parent),
        "ancestors": [_run_link(r) for r in details.lineage.ancestors],
        "children": [_run_link(r) for r in details.lineage.children],
        "branched_after": details.lineage.branched_after,
        "branched_from_merge": details.lineage.run.branched_from_merge_id,
        "provenance": [
            {
                "kind": p.kind,
                "at": p.at,
                "generation": p.generation,
                "version": (p.provenance.get("versions") or {}).get("antmorph"),
                "host": p.provenance.get("hostname"),
                "details": _flat(p.provenance),
            }
            for p in details.provenance
        ],
        "merges": [
            {
                "id": int(m.merge_id),
                "generation": int(m.generation),
                "rules_before": int(m.rules_before),
                "rules_after": int(m.rules_after),
                "inertia": _number(m.inertia),
                "branch": cmd("branch", "--from-merge", int(m.merge_id)),
            }
            for m in merges.itertuples()
        ],
        "evaluations": by_body,
        "commands": {
            "branch": cmd("branch", details.id, "--from-generation", max(0, done - 1)),
            "render": cmd("render", details.id),
            "plots": cmd("report", details.id, "--plots", "figures"),
            "evaluate": cmd("evaluate", details.id, "--protocol", "paper"),
            "show": cmd("show", details.id),
            "resume": cmd("resume", details.id),
        },
    }


def _run_link(info) -> dict[str, Any]:
    return {"id": info.id, "name": info.name, "state": info.state}


# -- studies --------------------------------------------------------------------------------------


def studies(client: Client) -> list[dict[str, Any]]:
    """Every study with its task counts by state (``antmorph study list``)."""
    with client.store.reading():
        store = StudyStore(client.store)
        infos = [store.get(name) for name in store.names()]
    return [
        {
            "name": info.name,
            "scale": info.settings.get("scale"),
            "protocol": info.settings.get("protocol"),
            "models": list(info.settings.get("models") or []),
            "seeds": list(info.settings.get("seeds") or []),
            "tasks": len(info.tasks),
            "counts": info.counts(),
            "done": info.done,
        }
        for info in infos
    ]


def study(client: Client, name: str, now: float | None = None) -> dict[str, Any]:
    """A study's tasks (``study show --json``) with its planned work done so far, wall time,
    the plan's core-hour estimate where ``study plan`` or ``study run`` measured this machine,
    and an ETA: the work left at the pace of the running training tasks' last ten generations
    (a slow start, a merge or numba's compile, then fades from it), else at the average rate
    so far."""
    from antmorph.study.specs import task_json

    now = time.time() if now is None else now
    with client.store.reading():
        info = StudyStore(client.store).get(name)
        summaries = {s.run.name: s for s in client.store.list_runs(damaged=[])}
    tasks = []
    done_steps = 0.0
    rate = 0.0  # planned env steps per second, at the running tasks' recent pace
    for task in info.tasks:
        row = task_json(task, summaries)
        row["state"] = getattr(row["state"], "value", row["state"])
        fraction = 1.0 if row["state"] == "DONE" else 0.0
        summary = summaries.get(row["run"]) if row["run"] else None
        if row["state"] == "RUNNING" and task.kind in ("run", "branch") and summary is not None:
            total = summary.run.config.get("generations") or 0
            done = 0 if summary.last_generation is None else summary.last_generation + 1
            fraction = done / total if total else 0.0
            per = summary.seconds_per_generation if total else None
            if per:  # this task's share of the plan, a generation's worth every `per` seconds
                rate += task.cost_steps / total / per
        row["fraction"] = fraction
        row["run_id"] = None if summary is None else summary.run.id
        row["started_at"], row["finished_at"] = task.started_at, task.finished_at
        done_steps += fraction * task.cost_steps
        tasks.append(row)
    total_steps = sum(t.cost_steps for t in info.tasks)
    started = [t.started_at for t in info.tasks if t.started_at]
    ended = [t.finished_at for t in info.tasks if t.finished_at]
    begun = min(started) if started else None
    wall_s = None
    if begun is not None:
        wall_s = (max(ended) if info.done and ended else now) - begun
    fraction = done_steps / total_steps if total_steps else 0.0
    eta_s = None
    if rate > 0 and fraction < 1:  # as `study show --watch`: the present pace, not the average
        eta_s = (total_steps - done_steps) / rate
    elif wall_s and 0 < fraction < 1:  # no training task running: the average since the start
        eta_s = wall_s * (1 - fraction) / fraction
    plan = None
    if info.throughput is not None:
        from antmorph.exec.base import available_cores
        from antmorph.study.cost import estimate

        try:
            cores = available_cores()
            found = estimate(info, info.throughput, [cores])
            plan = {
                "core_hours": found.core_hours,
                "wall_hours": found.wall_hours[cores],
                "cores": cores,
                "core_hours_done": found.core_hours * fraction,
            }
        except (KeyError, TypeError, ValueError, ZeroDivisionError):
            plan = None  # a measurement of an older release: the plan command says more
    task_hours = sum(
        ((t.finished_at or now) - t.started_at) / 3600
        for t in info.tasks
        if t.started_at and (t.finished_at or t.state.value == "RUNNING")
    )
    return {
        "name": info.name,
        "settings": info.settings,
        "scale": info.settings.get("scale"),
        "protocol": info.settings.get("protocol"),
        "counts": info.counts(),
        "done": info.done,
        "tasks": tasks,
        "total_steps": total_steps,
        "done_steps": done_steps,
        "fraction": fraction,
        "wall_s": wall_s,
        "task_hours": task_hours,
        "eta_s": eta_s,
        "plan": plan,
        "report_dir": info.settings.get("report_dir"),
        "run_names": sorted(
            {t["run"] for t in tasks if t["run"] and t["kind"] in ("run", "branch")}
        ),
    }


# -- Table 1 and compare --------------------------------------------------------------------------


def protocols(client: Client) -> list[str]:
    """The protocols some run was scored under, with the paper's first where it is stored."""
    with client.store.reading():
        names = [p.name for p in client.store.protocols()]
    return sorted(names, key=lambda n: (n != "paper", n))


def table1(client: Client, protocol: str, runs: list[str] | None = None) -> dict[str, Any]:
    """Table 1 under ``protocol`` as ``antmorph report`` builds it (of ``runs``, names, or every
    run): its rows with counted and left-out runs (and why), and the comparisons with the
    statistics ``compare`` gives, the declared primary ones first."""
    from antmorph.report.build import build_report
    from antmorph.report.tables import rows_json

    with client.store.reading():
        chosen = (
            [s.run for s in client.store.list_runs(damaged=[])]
            if runs is None
            else [client.store.get_run(name) for name in runs]
        )
        report = build_report(client.store, chosen, protocol)
    rows = rows_json(report.rows)
    for row in rows:
        row["external"] = external.is_external(row["config"])
        row["baseline"] = external.is_baseline(row["config"])
        del row["config"]
    return {
        "protocol": report.protocol.name,
        "rows": rows,
        "bodies": _bodies(rows),
        "strips": {metric: strips(rows, metric) for metric in METRICS},
        "comparisons": [c.to_row() for c in [*report.primary, *report.comparisons]],
        "primary": len(report.primary),
    }


def compare(client: Client, models: list[str], protocol: str) -> dict[str, Any]:
    """``antmorph compare A B ...`` under ``protocol``: every pair's comparisons (the rows
    :meth:`Client.compare` gives), per-body tests and the runs each side counts."""
    from antmorph.evolution.evaluation import resolve_protocol
    from antmorph.report.compare import build_comparison
    from antmorph.report.tables import rows_json

    with client.store.reading():
        chosen = resolve_protocol(client.store, protocol)
        found = build_comparison(client.store, models, chosen)
    rows = rows_json(found.rows)
    for row in rows:
        row["external"] = external.is_external(row.pop("config", None))
        row["baseline"] = False
    return {
        "protocol": chosen.name,
        "rows": rows,
        "bodies": _bodies(rows),
        "strips": {metric: strips(rows, metric) for metric in METRICS},
        "comparisons": [c.to_row() for c in found.comparisons],
        "per_body": [b.to_json() for b in found.per_body if b is not None],
    }


METRICS = ("original", "novel", "worst_novel")
"""Table 1's scores, as ``rows_json`` names them."""

STRIP_WIDTH, STRIP_ROW = 560, 22
"""The per-run score strips' drawing: its width and each model's row height (SVG units)."""


def strips(rows: list[dict[str, Any]], metric: str) -> dict[str, Any]:
    """A box plot per model of its counted runs' ``metric`` (each run a dot, the box from the
    first to the third quartile, the median a line), on one axis for every row: the geometry
    of an SVG the page draws as it is (no script)."""
    values = [[r[metric] for r in row["runs"] if r.get(metric) is not None] for row in rows]
    every = [v for vs in values for v in vs]
    if not every:
        return {"rows": [], "height": 0}
    low, high = min(every), max(every)
    pad = (high - low) * 0.05 or 1.0
    low, high = low - pad, high + pad
    left, width = 200, STRIP_WIDTH - 210

    def x(value: float) -> float:
        return round(left + (value - low) / (high - low) * width, 1)

    drawn = []
    for i, (row, vs) in enumerate(zip(rows, values)):
        y = 14 + i * STRIP_ROW
        box = None
        if vs:
            q1, median, q3 = np.percentile(vs, [25, 50, 75])
            box = {"x1": x(q1), "x2": x(q3), "median": x(median)}
        drawn.append(
            {
                "label": row["label"],
                "y": y,
                "dots": [{"x": x(v), "value": v} for v in vs],
                "box": box,
                "marked": row.get("external") or row.get("baseline"),
            }
        )
    ticks = [{"x": x(v), "value": v} for v in np.linspace(low + pad, high - pad, 5)]
    return {
        "rows": drawn,
        "height": 14 + len(rows) * STRIP_ROW + 14,
        "width": STRIP_WIDTH,
        "left": left,
        "ticks": ticks,
        "axis_y": 14 + len(rows) * STRIP_ROW - 6,
        "digits": 0 if high - low > 20 else 1,
    }


def _bodies(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Scores by body: each model's mean over its counted runs of their per-body means."""
    names: list[str] = []
    table = []
    for row in rows:
        sums: dict[str, list[float]] = defaultdict(list)
        for r in row["runs"]:
            for body, mean in (r.get("per_body") or {}).items():
                if body not in names:
                    names.append(body)
                if mean is not None:
                    sums[body].append(mean)
        table.append(
            {"label": row["label"], "means": {b: float(np.mean(v)) for b, v in sums.items() if v}}
        )
    return {"names": names, "rows": table}


# -- several models' curves -----------------------------------------------------------------------


def model_curves(client: Client, labels: list[str] | None = None) -> dict[str, Any]:
    """Each model's (Table 1 label's) mean population fitness by generation: the mean and
    standard deviation across its runs (seeds) at each generation, and every run's own curve.
    ``labels``: only these models."""
    by_model: dict[str, list[tuple[int, str, np.ndarray, np.ndarray]]] = defaultdict(list)
    query = sa.select(
        GenerationRow.run_id, GenerationRow.generation, GenerationRow.fitness_mean
    ).order_by(GenerationRow.run_id, GenerationRow.generation)
    with client.store.reading():
        summaries = client.store.list_runs(damaged=[])
        identity = IdentityResolver(client.store)
        with client.store.db.transaction(write=False) as session:
            points: dict[int, list[tuple[int, float]]] = defaultdict(list)
            for run_id, generation, mean in session.execute(query):
                points[run_id].append((generation, math.nan if mean is None else mean))
        shown = _shown_labels(identity, summaries)
        for summary in summaries:
            run = summary.run
            if external.is_external(run.config) or not points.get(run.id):
                continue
            label = shown[run.id]
            if labels and label not in labels:
                continue
            generations, means = zip(*points[run.id])
            by_model[label].append(
                (run.id, run.name, np.array(generations), np.array(means, dtype=float))
            )
    models = []
    for label, members in by_model.items():
        length = max(int(g.max()) + 1 for _, _, g, _ in members)
        grid = np.full((len(members), length), np.nan)
        for i, (_, _, g, m) in enumerate(members):
            grid[i, g] = m
        counts = np.sum(~np.isnan(grid), axis=0)
        across, spread = np.full(length, np.nan), np.full(length, np.nan)
        for j in range(length):
            column = grid[:, j][~np.isnan(grid[:, j])]
            if column.size:
                across[j] = column.mean()
            if column.size > 1:
                spread[j] = column.std(ddof=1)
        models.append(
            {
                "label": label,
                "runs": [{"id": r, "name": n} for r, n, _, _ in members],
                "generation": list(range(length)),
                "mean": [_number(v) for v in across],
                "std": [_number(v) for v in spread],
                "count": [int(c) for c in counts],
                "each": [[_number(v) for v in row] for row in grid],
            }
        )
    return {"models": sorted(models, key=lambda m: m["label"])}
