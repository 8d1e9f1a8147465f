"""Commands that read: runs, show, export, presets, db upgrade."""

from __future__ import annotations

import json
import time

import click
from rich.console import Console
from rich.table import Table

from antmorph.cli.options import db_option, open_store


def _ref(text: str) -> int | str:
    return int(text) if text.isdigit() else text


def _when(timestamp: float | None) -> str:
    return "-" if timestamp is None else time.strftime("%Y-%m-%d %H:%M", time.localtime(timestamp))


@click.command()
@db_option
def runs(db):
    """List every run: state (STALE = its process died; resumable), progress, best mean."""
    with open_store(db) as store:
        summaries = store.list_runs()
    table = Table(title=f"runs in {store.location}")
    for column in (
        "id",
        "name",
        "preset",
        "state",
        "generations",
        "best mean",
        "started",
        "parent",
    ):
        table.add_column(column)
    for summary in summaries:
        run = summary.run
        done = 0 if summary.last_generation is None else summary.last_generation + 1
        best = "-" if summary.best_mean_fitness is None else f"{summary.best_mean_fitness:,.1f}"
        table.add_row(
            str(run.id), run.name, run.preset or "-", run.state,
            f"{done}/{run.config.get('generations', '?')}", best, _when(run.started_at),
            str(run.parent_run_id or "-"),
        )  # fmt: skip
    Console().print(table)


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
def show(run_ref, db):
    """Everything about one run: config, provenance, merges, evaluations, lineage."""
    out = Console()
    with open_store(db) as store:
        run = store.get_run(_ref(run_ref))
        curves = store.generations(run.id)
        events = store.merge_events(run.id)
        batches = store.evaluations(run.id)
        lineage = store.lineage(run.id)
    out.print(f"[bold]run {run.id}[/] {run.name}  preset={run.preset}  seed={run.seed}  "
              f"state={run.state}  config={run.config_hash[:12]}")  # fmt: skip
    out.print(f"started {_when(run.started_at)}  ended {_when(run.ended_at)}")
    if lineage.ancestors:
        chain = " ← ".join(f"{r.id} {r.name}" for r in lineage.ancestors)
        out.print(f"branched from merge event {run.branched_from_merge_id} of: {chain}")
    if lineage.children:
        out.print("branches: " + ", ".join(f"{r.id} {r.name}" for r in lineage.children))
    out.print_json(data=run.config)
    if curves.generation.size:
        last = curves.generation.size - 1
        out.print(
            f"{curves.generation.size} generations; last: mean {curves.fitness_mean[last]:,.1f} "
            f"max {curves.fitness_max[last]:,.1f}  σ {curves.sigma[last]:.4f}  "
            f"rules {curves.rule_count[last]}  env steps {int(curves.env_steps.sum()):,}"
        )
    table = Table(title="merge events (branch with: antmorph branch --from-merge ID)")
    for column in ("id", "after generation", "rules", "inertia"):
        table.add_column(column)
    for event in events:
        rules = f"{event.rules_before} → {event.rules_after}"
        table.add_row(str(event.id), str(event.generation + 1), rules, f"{event.inertia:.4g}")
    if events:
        out.print(table)
    for batch in batches:
        out.print(f"evaluation {batch.id}: ES mean of generation {batch.generation}, "
                  f"{len(batch.episodes)} episodes")  # fmt: skip
    out.print("provenance: " + ", ".join(
        f"{k}={v}" for k, v in run.provenance.items() if not isinstance(v, (dict, list))
    ))  # fmt: skip


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@click.option(
    "--format", "fmt", type=click.Choice(["json", "csv"]), default="json", show_default=True,
    help="json: everything; csv: the per-generation table.",
)  # fmt: skip
@click.option(
    "--content-only",
    is_flag=True,
    help="Leave out ids, names, times and provenance (compare two runs' content).",
)
@click.option("--output", "-o", type=click.Path(dir_okay=False), help="File [default: stdout].")
def export(run_ref, db, fmt, content_only, output):
    """Everything stored for RUN, stably ordered, as JSON (or CSV for pandas)."""
    from antmorph.report.export import export_run, generations_csv

    with open_store(db) as store:
        data = export_run(store, _ref(run_ref), content_only=content_only)
    text = json.dumps(data, indent=1, sort_keys=True) if fmt == "json" else generations_csv(data)
    if output:
        with open(output, "w") as handle:
            handle.write(text)
    else:
        click.echo(text)


@click.command()
def presets():
    """The named models of `antmorph run --preset`."""
    from antmorph.presets import PRESETS

    table = Table(title="presets")
    for column in ("preset", "model", "generations", "popsize", "merges", "description"):
        table.add_column(column)
    for name, config in PRESETS.items():
        table.add_row(name, config.model, str(config.generations), str(config.popsize),
                      ",".join(map(str, config.merge_at)) or "-", config.description)  # fmt: skip
    Console().print(table)


@click.group()
def db():
    """Database maintenance."""


@db.command()
@db_option
def upgrade(db):
    """Bring a database written by an older antmorph to the current schema."""
    from antmorph.store import upgrade as upgrade_database

    old, new = upgrade_database(db)
    click.echo(f"schema {old} → {new}" if old != new else f"already at schema {new}")
