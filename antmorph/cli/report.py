"""`antmorph report` (Table 1, breakdowns, lineage, figures) and `antmorph compare` (is model A
more robust than model B, and how sure are we)."""

from __future__ import annotations

import json
from itertools import combinations
from pathlib import Path

import click
from rich.console import Console

from antmorph.cli import options
from antmorph.cli.options import count, db_option, open_store, run_ref
from antmorph.text import command, plural, shown

protocol_option = options.protocol_option(
    "paper", "Evaluation protocol whose episodes fill the score columns (paper: 31 bodies × 100 "
    "episodes × 1,000 steps; quick: × 10; or any protocol `antmorph evaluate` stored).",
)  # fmt: skip
unfinished_option = click.option(
    "--include-unfinished", is_flag=True,
    help="Count runs that are not FINISHED (scored at their last checkpoint).",
)  # fmt: skip
json_option = click.option("--json", "as_json", is_flag=True, help="Print the numbers as JSON.")


@click.command()
@click.argument("run_refs", metavar="[RUN]...", nargs=-1)
@db_option
@click.option("--preset", "presets", multiple=True, help="Include every run of this preset.")
@protocol_option
@unfinished_option
@click.option("--plots", type=click.Path(file_okay=False, path_type=Path),
              help="Write the figures into this directory.")  # fmt: skip
@click.option("--format", "fmt", type=click.Choice(["png", "pdf", "svg"]), default="png",
              show_default=True, help="Figure file format (PNG at 200 dpi).")  # fmt: skip
@click.option("--strip-steps", type=count(),
              help="Episode length of the rule strip plots [default: the run's].")  # fmt: skip
@json_option
def report(run_refs, db, presets, protocol, include_unfinished, plots, fmt, strip_steps, as_json):
    """Table 1 for RUNs (ids or names; default: every run), per-body scores, lineage, plots.

    A row is a model: runs that share every setting that decides results (the config without
    name, description and seed; a branch adds its parent and merge). Only FINISHED runs whose
    evaluation under --protocol is complete count; the others are listed with the reason.
    Evaluations outside the protocol (custom bodies, short checks) appear in the per-body
    breakdown only. Under the table: the paper's comparisons where the runs exist.
    """
    from antmorph.report.build import build_report, render_text, report_json, write_figures

    out = Console(highlight=False)
    with open_store(db) as store, store.reading():
        chosen = _protocol(store, protocol)
        runs = _select_runs(store, run_refs, presets)
        built = build_report(store, runs, chosen, include_unfinished=include_unfinished)
        written = [] if plots is None else write_figures(built, plots, fmt, strip_steps,
                                                         warn=_stderr)  # fmt: skip
        if as_json:
            click.echo(json.dumps(report_json(built, written), indent=1))
            return
        render_text(built, out, written)


def _stderr(message: str) -> None:
    Console(stderr=True).print(message, markup=False)


@click.command()
@click.argument("refs", metavar="A B [C]...", nargs=-1, required=True)
@db_option
@protocol_option
@unfinished_option
@json_option
def compare(refs, db, protocol, include_unfinished, as_json):
    """Compare models: is A more robust than B, and how sure are we?

    Each argument is a model (a row label of `antmorph report`, or its id), a preset (all its
    runs, if they are one model) or a single run. For every pair: per-run scores side by side,
    the difference of means with a 95% bootstrap interval, a two-sided Mann–Whitney U test over
    the per-run scores and over the per-body means, and Cliff's delta. With fewer than 3 runs
    a side there is no test: it says so instead of printing a p-value that would mislead.
    """
    from antmorph.report.build import METRIC_WORDS, body_means
    from antmorph.report.scores import METRICS
    from antmorph.report.statistics import compare as compare_metric
    from antmorph.report.statistics import compare_bodies
    from antmorph.report.tables import comparison_lines, comparisons_table, rows_json

    if len(refs) < 2:
        raise ValueError("compare needs at least two models, runs or presets")
    out = Console(highlight=False)
    with open_store(db) as store, store.reading():
        chosen = _protocol(store, protocol)
        from antmorph.report.scores import build_rows

        everything = [s.run for s in store.list_runs()]
        if not everything:
            raise ValueError(f"{store.location} has no runs yet: nothing to compare; start one "
                             f"with `{command('run', '--preset', 'demo')}`")  # fmt: skip
        every_row = build_rows(store, everything, chosen, include_unfinished=include_unfinished)
        rows = [_model(store, ref, every_row, chosen, include_unfinished) for ref in refs]
    for ref, row in zip(refs, rows):
        if not row.used:  # a comparison of nothing: say why, and what could be compared
            raise ValueError(_no_runs_under(ref, row, every_row, chosen))
    comparisons, bodies = [], []
    for a, b in combinations(rows, 2):
        for metric in METRICS:
            comparisons.append(
                compare_metric(metric, a.label, b.label, a.values(metric), b.values(metric),
                               what=METRIC_WORDS[metric])  # fmt: skip
            )
        bodies.append(compare_bodies(a.label, b.label, body_means(a), body_means(b)))
    if as_json:
        click.echo(json.dumps({
            "protocol": {"name": chosen.name, **chosen.definition},
            "models": rows_json(rows),
            "comparisons": [c.to_json() for c in comparisons],
            "per_body": [b.to_json() for b in bodies if b is not None],
        }, indent=1))  # fmt: skip
        return
    from antmorph.report.tables import runs_table, table_one

    out.print(table_one(rows, chosen))
    out.print(runs_table(rows))
    for row in rows:
        if not row.used:
            reasons = "; ".join(f"{s.run.name}: {r}" for s, r in row.left_out) or "no runs"
            out.print(f"{row.label}: no run counts ({reasons})", markup=False)
    out.print(comparisons_table(comparisons, f"Comparisons under protocol {chosen.name}"))
    for line in comparison_lines(comparisons, bodies):
        out.print(line, markup=False)


def _protocol(store, name: str):
    from antmorph.evolution.evaluation import resolve_protocol

    return resolve_protocol(store, name)


def _select_runs(store, run_refs, presets):
    runs = [store.get_run(_ref(r)) for r in run_refs]
    if presets or not runs:
        wanted = set(presets)
        runs += [s.run for s in store.list_runs() if not wanted or s.run.preset in wanted]
    runs = list({run.id: run for run in runs}.values())
    if not runs:
        raise ValueError(f"no runs to report in {store.location}")
    return runs


def _model(store, ref: str, rows, protocol, include_unfinished: bool):
    """A model row from a row label, a model id prefix, a preset or a run (``rows``: every
    model of the database, built once for all the arguments)."""
    from antmorph.report.scores import build_rows

    for row in rows:
        if ref in (row.label, row.identity.label) or (
            len(ref) >= 6 and row.identity.key.startswith(ref)
        ):
            return row
    of_preset = [row for row in rows if _preset_of(row) == ref]
    if len(of_preset) == 1:
        return of_preset[0]
    if len(of_preset) > 1:
        labels = "; ".join(row.label for row in of_preset)
        raise ValueError(
            f"preset {ref!r} has runs of {len(of_preset)} different models ({labels}): "
            "name one of them"
        )
    from antmorph.evolution.presets import PRESETS
    from antmorph.store import UnknownRunError

    try:
        run = store.get_run(_ref(ref))
    except UnknownRunError as error:
        if ref in PRESETS:
            raise ValueError(f"preset {ref} has no runs in {store.location}; "
                             f"{_candidates(rows, protocol)}") from None  # fmt: skip
        raise UnknownRunError(f"{error} (nor a model or preset of that name); "
                              f"{_candidates(rows, protocol)}") from None  # fmt: skip
    return build_rows(store, [run], protocol, include_unfinished=include_unfinished)[0]


def _no_runs_under(ref: str, row, rows, protocol) -> str:
    """A model with no run that counts under the protocol, why, and the models that have."""
    reasons = "; ".join(f"{s.run.name}: {r}" for s, r in row.left_out[:3])
    reasons += "; …" if len(row.left_out) > 3 else ""
    return (
        f"{shown(ref)} is model {row.identity.short} ({row.label}), with 0 runs that count under "
        f"protocol {protocol.name} ({reasons or 'no runs'}); {_candidates(rows, protocol)}"
    )


def _candidates(rows, protocol, limit: int = 8) -> str:
    """The models one could compare instead: id (as `compare` takes it), label, runs."""
    counted = [row for row in rows if row.used]
    if not counted:
        return (f"no model has runs evaluated under protocol {protocol.name} yet "
                f"(`{command('evaluate', 'RUN', '--protocol', protocol.name)}`)")  # fmt: skip
    listed = ", ".join(f"{row.identity.short} ({row.label}, {plural(len(row.used), 'run')})"
                       for row in counted[:limit])  # fmt: skip
    more = f" and {len(counted) - limit} more" if len(counted) > limit else ""
    return f"models with runs under protocol {protocol.name}: {listed}{more}"


def _preset_of(row) -> str | None:
    members = row.trained or [s.run for s in row.used] or [s.run for s, _ in row.left_out]
    presets = {run.preset for run in members}
    return presets.pop() if len(presets) == 1 and row.identity.branch is None else None














_ref = run_ref  # a run as typed: ASCII digits are an id, anything else a name
