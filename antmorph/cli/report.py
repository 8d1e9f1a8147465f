"""`antmorph report` (Table 1, breakdowns, lineage, figures) and `antmorph compare` (is model A
more robust than model B, and how sure are we)."""

from __future__ import annotations

import json
from pathlib import Path

import click
from rich.console import Console

from antmorph.cli import options
from antmorph.cli.options import count, db_option, json_option, open_store
from antmorph.errors import ConfigError
from antmorph.evolution.evaluation import resolve_protocol
from antmorph.text import command, printable, run_ref

protocol_option = options.protocol_option(
    "paper",
    "Evaluation protocol whose episodes fill the score columns (paper: 31 bodies × 100 "
    "episodes × 1,000 steps; quick: × 10; harsh: 15 bodies × 100 × 1,000, its novel columns "
    "over its 14 harsher bodies; harsh-quick: × 10; or any protocol `antmorph evaluate` "
    "stored).",
)
unfinished_option = click.option(
    "--include-unfinished",
    is_flag=True,
    help="Count runs that are not FINISHED (scored at their last checkpoint).",
)


@click.command()
@click.argument("run_refs", metavar="[RUN]...", nargs=-1)
@db_option
@click.option("--preset", "presets", multiple=True, help="Include every run of this preset.")
@protocol_option
@unfinished_option
@click.option(
    "--plots",
    type=click.Path(file_okay=False, path_type=Path),
    help="Write the figures into this directory.",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["png", "pdf", "svg"]),
    default="png",
    show_default=True,
    help="Figure file format (PNG at 200 dpi).",
)
@click.option(
    "--strip-steps",
    type=count(),
    help="Episode length of the rule strip plots [default: the run's].",
)
@click.option(
    "--label",
    "labels",
    multiple=True,
    metavar="MODEL=TEXT",
    callback=lambda ctx, param, value: _labels(value),
    help="Call a model TEXT in the figures (MODEL: its label as the report prints it, or its "
    "id); repeatable. Table 1 keeps its labels.",
)
@click.option(
    "--palette",
    metavar="NAME",
    help="Colours of the figures' models: a matplotlib colormap (qualitative: tab10, tab20, "
    "Set2, Dark2, okabe_ito, ...; or a ramp: viridis, cividis, ...) [default: tab10].",
)
@click.option(
    "--x",
    "x_axis",
    type=click.Choice(["generations", "env-steps"]),
    help="What the training curves' x axis counts: generations, or the env steps spent "
    "[default: generations].",
)
@click.option(
    "--primary",
    metavar="A>B:METRIC,...",
    help="Comparisons declared in advance, adjusted as one family apart from the paper's "
    "others, e.g. abcd>static:novel,384rules>abcd:novel [default: a study's own, for its report].",
)
@click.option(
    "--baselines/--no-baselines",
    default=True,
    show_default=True,
    help="Show the floors (`antmorph evaluate --baseline zero,random`) as rows of Table 1.",
)
@json_option("Print the numbers as JSON.")
def report(
    run_refs,
    db,
    presets,
    protocol,
    include_unfinished,
    plots,
    fmt,
    strip_steps,
    labels,
    palette,
    x_axis,
    primary,
    baselines,
    as_json,
):
    """Table 1 for RUNs (ids or names; default: every run), per-body scores, lineage, plots.

    A row is a model: runs that share every setting that decides results (the config without
    name, description and seed; a branch adds its parent and merge). Only FINISHED runs whose
    evaluation under --protocol is complete count; the others are listed with the reason.
    Evaluations outside the protocol (custom bodies, short checks) appear in the per-body
    breakdown only. Under the table: the paper's comparisons where the runs exist. The floors
    (a policy of zero torques, one of uniform random torques) are rows of their own where they
    were scored under the protocol, and a line says how to score them where not.
    """
    from antmorph.evolution.external import is_baseline
    from antmorph.report.build import build_report, render_text, report_json, write_figures
    from antmorph.report.primary import parse_primaries

    declared = () if primary is None else parse_primaries(primary)
    drawing = _figure_options(plots, labels, palette, x_axis)
    out = Console(highlight=False)
    with open_store(db) as store, store.reading():
        chosen = resolve_protocol(store, protocol)
        runs = _select_runs(store, run_refs, presets)
        runs = [run for run in runs if baselines or not is_baseline(run.config)]
        built = build_report(
            store, runs, chosen, include_unfinished=include_unfinished, primary=declared
        )
        written = (
            []
            if plots is None
            else write_figures(built, plots, fmt, strip_steps, warn=_stderr, options=drawing)
        )
        if as_json:
            click.echo(json.dumps(report_json(built, written), indent=1))
            return
        render_text(built, out, written)
        if not any(row.used for row in built.rows):
            elsewhere = _scored_elsewhere(store, runs, chosen.name, run_refs, presets)
            if elsewhere:
                out.print(elsewhere, markup=False, soft_wrap=True)  # a command: never folded
    floors = [row for row in built.rows if row.used and is_baseline(row.used[0].run.config)]
    if baselines and not floors and any(row.used for row in built.rows):
        hint = command("evaluate", "--baseline", "zero,random", "--protocol", chosen.name)
        out.print(
            f"no floor under protocol {chosen.name} yet: `{hint}` scores it",
            markup=False,
            soft_wrap=True,  # a command a user copies: never folded into pieces
        )


def _scored_elsewhere(store, runs, protocol: str, run_refs, presets) -> str | None:
    """A report under ``protocol`` that counts no run, where the runs were scored under another
    (the demo's `evaluate --protocol quick`, then a plain `report`): the line that says so and
    the command to type."""
    from antmorph.cli.hints import other_protocols

    evaluated = store.protocols_scored(run.id for run in runs)
    arguments = [*run_refs, *(word for preset in presets for word in ("--preset", preset))]
    return other_protocols(protocol, evaluated, arguments)


def _stderr(message: str) -> None:
    Console(stderr=True).print(message, markup=False)


def _labels(values: tuple[str, ...]) -> dict[str, str]:
    """``--label MODEL=TEXT`` values as model → text (split at the first ``=``)."""
    labels: dict[str, str] = {}
    for value in values:
        model, equals, text = value.partition("=")
        if not equals or not model:
            raise click.BadParameter(f"{value!r} is not MODEL=TEXT", param_hint="--label")
        if model in labels:
            raise click.BadParameter(f"model {model!r} given twice", param_hint="--label")
        labels[model] = text
    return labels


def _figure_options(plots, labels, palette, x_axis):
    """The figures' options, checked before the database is opened; without --plots there are
    no figures for them to change, which is said rather than ignored."""
    given = {
        (name, option): value
        for name, option, value in (
            ("labels", "--label", labels),
            ("palette", "--palette", palette),
            ("x", "--x", x_axis),
        )
        if value
    }
    if plots is None:
        if given:
            named = ", ".join(option for _, option in given)
            raise click.UsageError(f"{named}: only for figures; give --plots DIR as well")
        return None
    from antmorph.report.figures import FigureOptions

    return FigureOptions(**{name: value for (name, _), value in given.items()})


@click.command()
@click.argument("refs", metavar="A B [C]...", nargs=-1, required=True)
@db_option
@protocol_option
@unfinished_option
@json_option("Print the numbers as JSON.")
def compare(refs, db, protocol, include_unfinished, as_json):
    """Compare models: is A more robust than B, and how sure are we?

    Each argument is a model (a row label of `antmorph report`, or its id), a preset (all its
    runs, if they are one model) or a single run. For every pair: per-run scores side by side,
    seed by seed where the runs share a lineage (a branch and its parent, Evolve & Merge and
    αABCD); the difference of means with Welch's (or the paired t) 95% interval, the
    Hodges–Lehmann shift with its exact interval, an exact Mann–Whitney U (or Wilcoxon
    signed-rank) test with its Holm p and BH q over every comparison made, the test over the
    per-body means, and Cliff's delta. With fewer than 3 runs a side there is no test: it says
    so instead of printing a p-value that would mislead.
    """
    from antmorph.report.compare import build_comparison, comparison_json
    from antmorph.report.tables import comparison_lines, comparisons_table, runs_table, table_one

    with open_store(db) as store, store.reading():
        chosen = resolve_protocol(store, protocol)
        found = build_comparison(store, refs, chosen, include_unfinished=include_unfinished)
    if as_json:
        click.echo(json.dumps(comparison_json(found), indent=1))
        return
    out = Console(highlight=False)
    out.print(table_one(found.rows, chosen))
    out.print(runs_table(found.rows))
    for row in found.rows:
        if not row.used:
            reasons = "; ".join(f"{s.run.name}: {r}" for s, r in row.left_out) or "no runs"
            out.print(printable(f"{row.label}: no run counts ({reasons})"), markup=False)
    out.print(comparisons_table(found.comparisons, f"Comparisons under protocol {chosen.name}"))
    for line in comparison_lines(found.comparisons, found.per_body, found.walkers):
        out.print(line, markup=False)


def _select_runs(store, run_refs, presets):
    runs = [store.get_run(_ref(r)) for r in run_refs]
    if presets or not runs:
        wanted = set(presets)
        runs += [s.run for s in store.list_runs() if not wanted or s.run.preset in wanted]
    runs = list({run.id: run for run in runs}.values())
    if not runs:
        raise ConfigError(f"no runs to report in {store.location}")
    return runs


_ref = run_ref  # a run as typed: ASCII digits are an id, anything else a name
