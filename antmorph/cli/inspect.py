"""Commands that read: runs, show, export, presets, db upgrade/check/backup.

Each read command reads one snapshot (``RunStore.reading``), and everything a user typed (run
names, tags, notes, presets) is printed as text, never parsed as rich markup, and through
``text.printable``: a note's escape sequences show as what they are, never reach the terminal.
"""

from __future__ import annotations

import json
import math
import textwrap
import time

import click
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from antmorph.cli import columns
from antmorph.cli.columns import NARROW
from antmorph.cli.options import (
    Integer,
    count,
    db_option,
    echo_json,
    json_option,
    open_store,
    read_only,
)
from antmorph.cli.watch import refuse_interval, watch_options
from antmorph.cli.watch import watch as watch_view
from antmorph.report.tables import IDENTIFIER
from antmorph.text import command, plural, printable, run_ref

STATES = ("RUNNING", "STALE", "FINISHED", "FAILED", "INTERRUPTED")
SORTS = {
    "id": lambda s: s.run.id,
    "name": lambda s: s.run.name,
    "started": lambda s: s.run.started_at,
    "state": lambda s: s.run.state,
    "generations": lambda s: -1 if s.last_generation is None else s.last_generation,
    "best": lambda s: -math.inf if s.best_mean_fitness is None else s.best_mean_fitness,
}


ref_of = run_ref  # a run as typed (the commands name their argument run_ref)


def _when(timestamp: float | None) -> str:
    return "-" if timestamp is None else time.strftime("%Y-%m-%d %H:%M", time.localtime(timestamp))


@click.command()
@db_option
@click.option(
    "--state",
    "states",
    multiple=True,
    type=click.Choice(STATES, case_sensitive=False),
    help="Only runs in this state (repeatable). STALE: its process died; resume it.",
)
@click.option("--preset", "presets", multiple=True, help="Only runs of this preset (repeatable).")
@click.option("--tag", "tags", multiple=True, help="Only runs with this tag (repeatable: all).")
@click.option("--name", "name", metavar="GLOB", help="Only names matching, e.g. 'paper-*'.")
@click.option(
    "--model",
    metavar="MODEL",
    help="Only the runs of this model: a label as `report` prints it (demo*), or its id (6 or "
    "more of its first characters).",
)
@click.option("--study", metavar="NAME", help="Only the runs and branches study NAME trains.")
@click.option(
    "--sort",
    type=click.Choice(sorted(SORTS)),
    default="id",
    show_default=True,
    help="Order of the listing (best and generations: highest first).",
)
@click.option("--limit", type=Integer(1, 2**63 - 1), help="At most this many runs.")
@json_option("One JSON array, for scripts.")
@watch_options
def runs(db, states, presets, tags, name, model, study, sort, limit, as_json, watch, interval):
    """List runs: state (STALE = its process died; resumable), progress, best mean, tags.

    Below 120 columns one line a run, its name last and whole. A run whose stored record is
    damaged is left out of the listing and named on stderr after it, one `error:` line each
    (exit status 1). `--watch` redraws the listing as the runs train, until q or Ctrl-C.
    """
    from antmorph.report.export import run_summary_json

    if watch and as_json:
        raise click.UsageError("--watch redraws the listing for a person; --json prints it once")
    filters = dict(states=states, presets=presets, tags=tags, name=name, model=model, study=study)
    filters.update(sort=sort, limit=limit)
    refuse_interval(interval, watch)
    if watch:
        watch_view(
            lambda width, height: _runs_view(*_read_runs(db, **filters), width, height), interval
        )
        return
    summaries, stored, damaged, location = _read_runs(db, **filters)
    click.get_current_context().call_on_close(lambda: _refuse_damaged(damaged))
    if as_json:
        click.echo(json.dumps([run_summary_json(s) for s in summaries], indent=1))
        return
    console = Console()
    for part in _runs_view(summaries, stored, [], location, console.width, None):
        console.print(part, soft_wrap=isinstance(part, Text), crop=not isinstance(part, Text))


def _read_runs(db, *, states, presets, tags, name, model, study, sort, limit):
    """The runs the filters select, in the order asked; how many the database holds; the damaged
    ones' lines; the database's location. One snapshot."""
    damaged: list[str] = []
    with open_store(db) as store, store.reading():
        summaries = store.find_runs(
            states=states, presets=presets, tags=tags, name=name, damaged=damaged
        )
        if model is not None or study is not None:  # as the notebooks' db.runs() selects them
            from antmorph.api.client import Client

            chosen = set(Client(store).runs(model=model, study=study)["id"])
            summaries = [s for s in summaries if s.run.id in chosen]
        stored = len(summaries) if summaries else len(store.list_runs(damaged=[])) + len(damaged)
    summaries.sort(key=SORTS[sort], reverse=sort in ("best", "generations"))
    summaries = summaries[:limit] if limit else summaries
    return summaries, stored, damaged, store.location


def _runs_view(summaries, stored, damaged, location, width, height) -> list:
    """What `runs` prints at ``width`` columns: the compact lines below 120, the boxed table
    from there; at most ``height`` lines (a watch's screen; None: every run)."""
    errors = [Text(f"error: {printable(line)}", style="red") for line in damaged]
    if not summaries:
        return [Text(_no_runs(location, stored)), *errors]
    if width < NARROW:
        return [*_compact_runs(summaries, location, width, height), *errors]
    room = None if height is None else max(1, height - 7 - len(errors))
    return [*_runs_table(summaries[:room], location), *_more(summaries, room), *errors]


def _more(summaries, room) -> list[Text]:
    """The line under a listing cut to a screen: how many runs it leaves out."""
    if room is None or len(summaries) <= room:
        return []
    return [
        Text(
            f"… {plural(len(summaries) - room, 'more run')} (--state, --limit or a taller terminal)"
        )
    ]


def _runs_table(summaries, location: str) -> list:
    headers: tuple[str, ...] = (
        "id",
        "name",
        "preset",
        "state",
        "generations",
        "best mean",
        "eta",
        "started",
    )
    headers += ("parent", "tags")
    rows = []
    for summary in summaries:
        run = summary.run
        done = 0 if summary.last_generation is None else summary.last_generation + 1
        best = "-" if summary.best_mean_fitness is None else f"{summary.best_mean_fitness:,.1f}"
        rows.append(
            (
                str(run.id),
                run.name,
                run.preset or "-",
                run.state,
                _progress(run, done),
                best,
                _eta(summary),
                _when(run.started_at),
                str(run.parent_run_id or "-"),
                ", ".join(run.tags) or "-",
            )
        )
    # eta, parent and tags only where some run has one: the table fits narrower terminals
    optional = {headers.index("eta"), headers.index("parent"), headers.index("tags")}
    shown = [i for i in range(len(headers)) if i not in optional or any(r[i] != "-" for r in rows)]
    table = Table(title=Text(printable(f"runs in {location}")))
    for i in shown:  # a name is what users type next: folded if need be, never cut short
        table.add_column(headers[i], **IDENTIFIER if headers[i] in ("name", "preset") else {})
    for row in rows:
        table.add_row(*(Text(printable(row[i])) for i in shown))
    return [table]


RUN_COLUMNS = (
    columns.Column("id", right=True),
    columns.Column("state"),
    columns.Column("gens", right=True),
    columns.Column("eta", keep=5, right=True),
    columns.Column("best", keep=4, right=True),
    columns.Column("started", keep=0),
    columns.Column("preset", keep=3),
    columns.Column("parent", keep=2, right=True),
    columns.Column("name"),
    columns.Column("tags", keep=1),
)
"""`runs` below 120 columns: the name whole, after every fixed-width column; where the line is
too narrow, started goes first, then tags, parent, preset, best and eta (`runs --json` has
all). eta, parent and tags only where some run has one."""
OPTIONAL_RUN_COLUMNS = ("eta", "parent", "tags")
STATE_STYLES = {"RUNNING": "green", "STALE": "bold red", "FAILED": "red", "INTERRUPTED": "yellow"}


def _compact_runs(summaries, location: str, width: int, height: int | None) -> list[Text]:
    """One line a run that 80 columns hold: no name folded, no state or number cut; parent and
    tags only where some run has one; what the width left out said under it."""
    room = None if height is None else max(1, height - 4)
    rows = []
    for summary in summaries[:room]:
        run = summary.run
        done = 0 if summary.last_generation is None else summary.last_generation + 1
        best = "-" if summary.best_mean_fitness is None else f"{summary.best_mean_fitness:,.1f}"
        rows.append(
            (
                str(run.id),
                Text(run.state, style=STATE_STYLES.get(run.state, "")),
                _progress(run, done),
                _eta(summary),
                best,
                _short_when(run.started_at),
                printable(run.preset or "-"),
                str(run.parent_run_id or "-"),
                printable(run.name),
                printable(", ".join(run.tags) or "-"),
            )
        )
    optional = [i for i, c in enumerate(RUN_COLUMNS) if c.header in OPTIONAL_RUN_COLUMNS]
    unused = {i for i in optional if all(row[i] == "-" for row in rows)}
    wanted = [i for i in range(len(RUN_COLUMNS)) if i not in unused]
    kept = [RUN_COLUMNS[i] for i in wanted]
    cut = [[row[i] for i in wanted] for row in rows]
    shown = columns.fit(kept, cut, width)
    note = columns.dropped_note(kept, shown, width, "`runs --json` has them")
    return [
        Text(printable(f"runs in {location}")),
        *columns.lines(kept, cut, shown),
        *_more(summaries, room),
        *([Text(note)] if note else []),
    ]


def _eta(summary) -> str:
    """About how long a training run has left at its pace (``-``: it is not training)."""
    from antmorph.text import duration

    return duration(summary.eta_s)


def _short_when(timestamp: float | None) -> str:
    """A start time in 11 characters, this year's without its year: ``12-24 03:38``."""
    if timestamp is None:
        return "-"
    when = time.localtime(timestamp)
    form = "%m-%d %H:%M" if when.tm_year == time.localtime().tm_year else "%Y-%m-%d"
    return time.strftime(form, when)


def _progress(run, done: int) -> str:
    """Generations done of the run's total; a policy from elsewhere has no training."""
    from antmorph.evolution.external import is_external

    return "external" if is_external(run.config) else f"{done}/{run.config.get('generations', '?')}"


def _refuse_damaged(damaged: list[str]) -> None:
    """Once the readable runs are listed: one `error:` line per damaged run, exit status 1."""
    for line in damaged:
        click.echo(f"error: {printable(line)}", err=True)
    if damaged:
        raise SystemExit(1)


def _no_runs(location: str, stored: int) -> str:
    """What an empty listing means: a database with no runs yet (and how to start one), or
    filters that match none of its runs."""
    if not stored:
        return f"no runs yet in {location}; start one with {command('run', '--preset', 'demo')}"
    return f"no run matches these filters ({plural(stored, 'run')} in {location})"


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@json_option(
    "The same as one JSON object, for scripts (`export` adds every generation and episode)."
)
def show(run_ref, db, as_json):
    """Everything about one run: config, provenance, merges, evaluations, lineage."""
    from antmorph.report.export import show_run

    with open_store(db) as store:
        data = show_run(store, ref_of(run_ref))
    if as_json:
        click.echo(json.dumps(data, indent=1))
    else:
        _print_shown(data)


def _pace(last: dict, config: dict) -> list[str]:
    """Training time so far and its pace; while its process runs it, a line of its own for when
    it should end (each line fits 80 columns, so that no terminal parts a number from its
    name)."""
    from antmorph.store.records import PACE_GENERATIONS
    from antmorph.text import duration

    line = f"training time {duration(last['wall_time_s'])}"
    if last["seconds_per_generation"] is not None:
        pace = f"{last['seconds_per_generation']:,.1f} s a generation"
        line += f"; {pace} (median of the last {PACE_GENERATIONS})"
    if last["eta_s"] is None:
        return [line]
    left = config["generations"] - last["last"] - 1
    return [line, f"about {duration(last['eta_s'])} for the {plural(left, 'generation')} left"]


def _folded(line: str, width: int, indent: str | None = None) -> Text:
    """One of ``show``'s lines folded between words to the terminal's width, its continuation
    indented two spaces past the line's own indent: a folded line still reads as one entry
    (left to the terminal, "generations 599, 699," would end one line and "799" start the next,
    flush left, like an entry of its own)."""
    if indent is None:
        indent = " " * (len(line) - len(line.lstrip(" "))) + "  "
    folded = textwrap.wrap(
        line,
        width=max(width, 20),
        subsequent_indent=indent,
        break_long_words=False,  # a name or a number is never cut; the terminal folds it
        break_on_hyphens=False,
    )
    return Text("\n".join(folded) if folded else line)


def _print_shown(run: dict) -> None:
    """``show``'s text: the same data as ``show --json`` (:func:`antmorph.report.export.show_run`),
    for a person."""
    from antmorph.env.morphology import PORT_VERSIONS
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.optimizers import OPTIMIZERS
    from antmorph.store.records import ProvenanceRecord

    out = Console()

    def say(line: str, indent: str | None = None) -> None:
        out.print(_folded(line, out.width, indent))

    out.print(
        f"[bold]run {run['id']}[/] {escape(printable(run['name']))}  "
        f"preset={escape(printable(run['preset']))}  "
        f"seed={run['seed']}  state={run['state']}  config={run['config_hash'][:12]}"
    )
    model = run["model"]
    say(
        f"model {model['id'][:8]} ({printable(model['label'])}): the Table 1 row of every run "
        "with the same result-deciding settings"
    )
    try:
        config = RunConfig.from_dict(run["config"])
        say(f"port version {config.port_version}: {PORT_VERSIONS[config.port_version]}")
        described = OPTIMIZERS[config.optimizer].description
        say(f"optimizer {config.optimizer}: {described}")
    except (TypeError, ValueError):  # a run stored through the API with a config of its own
        out.print("port version: - (its config is not a RunConfig)")
    held = "holder" if run["state"] == "RUNNING" else "last held by"  # a stopped run keeps it
    holder = f"  {held} {printable(run['holder'])}" if run["holder"] else ""
    say(f"started {_when(run['started_at'])}  ended {_when(run['ended_at'])}{holder}")
    if run["tags"]:
        say("tags: " + printable(", ".join(run["tags"])))
    for i, line in enumerate(run["note"].split("\n") if run["note"] else ()):  # lines as lines
        say(("note: " if i == 0 else "      ") + printable(line), indent="      ")
    lineage = run["lineage"]
    origin = (
        f"merge event {lineage['branched_from_merge_id']}"
        if lineage["branched_from_merge_id"] is not None
        else f"generation {lineage['branched_after_generation']}"  # branch --from-generation
    )
    if lineage["ancestors"]:
        chain = " ← ".join(f"{r['id']} {printable(r['name'])}" for r in lineage["ancestors"])
        say(f"branched from {origin} of: {chain}")
    elif lineage["branched_from_merge_id"] is not None or lineage["parent_run_id"] is not None:
        say(f"branched from {origin} of a deleted run")
    if lineage["children"]:
        names = ", ".join(f"{r['id']} {printable(r['name'])}" for r in lineage["children"])
        say(f"branches: {names}")
    out.print_json(data=_printable_json(run["config"]))
    last = run["generations"]
    if last:
        say(
            f"{plural(last['stored'], 'generation')} ({last['first']} to {last['last']}; "
            "generations are numbered from 0)"
        )
        say(
            f"last: mean {float(last['fitness_mean']):,.1f}  max {float(last['fitness_max']):,.1f}"
            f"  σ {last['sigma']:.4f}  rules {last['rule_count']}  env steps {last['env_steps']:,}"
        )
        for line in _pace(last, run["config"]):
            say(line)
        kept = ", ".join(map(str, run["kept_generations"])) or "none"
        say(f"kept checkpoints (render/view/evaluate --generation G): generations {kept}")
    table = Table(title="merge events (branch with: antmorph branch --from-merge ID)")
    for column in ("id", "after generation", "rules", "inertia", "a branch starts at"):
        table.add_column(column)
    for event in run["merge_events"]:  # stored numbers, from 0: `render --generation` takes them
        table.add_row(
            str(event["id"]),
            str(event["generation"]),
            f"{event['rules_before']} → {event['rules_after']}",
            f"{float(event['inertia']):.4g}",
            f"generation {event['generation'] + 1}",
        )
    if run["merge_events"]:
        out.print(table)
    if not last:
        out.print("no generation stored yet")
    for batch in run["evaluation_batches"]:
        steps = (
            "length not recorded"
            if batch["max_steps"] is None
            else plural(batch["max_steps"], "step")
        )
        say(
            f"evaluation {batch['id']}: ES mean of generation {batch['generation']}, "
            f"{plural(batch['episodes'], 'episode')} of {steps}, protocol "
            f"{printable(batch['protocol'] or '-')}"
        )
    history = [ProvenanceRecord(**record) for record in run["provenance"]]
    for line in _provenance_lines(history):
        say(printable(line))


def _printable_json(value):
    """A stored config's every string through ``printable``: JSON escapes C0 controls itself,
    not a C1 control or a format character (an external policy's name is what a user typed)."""
    if isinstance(value, str):
        return printable(value)
    if isinstance(value, dict):
        return {printable(k): _printable_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_printable_json(v) for v in value]
    return value


def _provenance_lines(history) -> list[str]:
    """Each start, branch and resume of a run: what it ran with, then what changed since the
    record before it (``show``)."""
    from antmorph.store.provenance import provenance_differences, source_commit

    lines = ["provenance (each start, branch and resume, oldest first):"]
    previous = None
    for record in history:
        head = f"  {record.kind} {_when(record.at)} at generation {record.generation}: "
        if previous is None:
            p = record.provenance
            versions = ", ".join(f"{k} {v}" for k, v in (p.get("versions") or {}).items())
            lines.append(
                head + f"{versions}; host {p.get('hostname')} ({p.get('platform')}), "
                f"{p.get('cpu_count')} CPUs, source {source_commit(p)}"
            )
        else:
            changed = provenance_differences(previous.provenance, record.provenance)
            lines.append(head + ("changed: " + "; ".join(changed) if changed else "no change"))
        previous = record
    return lines


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["json", "csv"]),
    default="json",
    show_default=True,
    help="json: everything; csv: the per-generation table.",
)
@click.option(
    "--content-only",
    is_flag=True,
    help="Leave out ids, names, times and provenance (compare two runs' content).",
)
@click.option("--output", "-o", type=click.Path(dir_okay=False), help="File [default: stdout].")
@click.option(
    "--policy",
    "policy_file",
    metavar="FILE.npz",
    type=click.Path(dir_okay=False),
    help="Instead: write RUN's policy (the ES mean `evaluate` scores) as a self-contained file "
    "that antmorph.load_policy and `evaluate --policy` read without the database.",
)
@click.option(
    "--generation",
    type=count(0),
    help="With --policy: the kept checkpoint of this generation [default: the last].",
)
def export(run_ref, db, fmt, content_only, output, policy_file, generation):
    """Everything stored for RUN, stably ordered, as JSON (or CSV for pandas).

    -o FILE is written whole or not at all: a full disk or Ctrl-C halfway leaves FILE as it was.
    `--policy FILE.npz` writes the run's policy instead (parameters, network, rules, versions).
    """
    from antmorph.atomic import replacing, write_text
    from antmorph.report.export import export_run, generations_csv

    if policy_file is not None:
        from antmorph.api.client import Client

        if not policy_file.endswith(".npz"):
            raise click.BadParameter(
                "the policy file's name must end in .npz", param_hint="--policy"
            )
        with open_store(read_only(db)) as store:
            policy = Client(store).policy(ref_of(run_ref), generation)
        with replacing(policy_file) as partial, open(partial, "wb") as file:
            policy.save(file)
        click.echo(f"{policy!r} → {policy_file}")
        return
    if generation is not None:
        raise click.UsageError("--generation picks the checkpoint of --policy")
    with open_store(read_only(db)) as store:
        data = export_run(store, ref_of(run_ref), content_only=content_only)
    text = json.dumps(data, indent=1, sort_keys=True) if fmt == "json" else generations_csv(data)
    if output:
        write_text(output, text)
    else:
        click.echo(text)


@click.command()
@json_option(
    "One JSON array, for scripts: each preset's name, model, optimizer, parameter counts "
    "and its config as a run stores it (settings by their flat names, as `--set` spells them)."
)
def presets(as_json):
    """The named models of `antmorph run --preset`; parameters: the genome's length at the
    start and, where merges reduce it, after the last merge."""
    from antmorph.evolution.presets import PRESETS, parameter_counts, summaries

    if as_json:
        rows = summaries()
        click.echo(json.dumps(rows, indent=2))
        return
    console = Console()
    if console.width < WIDE_PRESETS:
        console.print(_compact_presets(PRESETS, parameter_counts))
        console.print(
            f"(at {WIDE_PRESETS} columns or more each preset's description too; the paper's "
            "models come first)",
            markup=False,
        )
        return
    table = Table(title="presets")
    for column in (
        "preset",
        "model",
        "training",
        "generations",
        "popsize",
        "optimizer",
        "merges",
        "parameters",
        "description",
    ):
        table.add_column(column, **IDENTIFIER if column == "preset" else {})
    for name, config in PRESETS.items():
        start, end = parameter_counts(config)
        table.add_row(
            name,
            config.model,
            config.training_protocol,
            str(config.generations),
            str(config.es.popsize),
            config.optimizer,
            ",".join(map(str, config.merge_at)) or "-",
            f"{start:,}" if start == end else f"{start:,} → {end:,}",
            config.description,
        )
    console.print(table)


def _merges(merges: tuple[int, ...]) -> str:
    """A merge schedule in at most 14 characters: ``10,20``; ``600…1400 (5)``; ``-``."""
    if len(merges) < 3:
        return ",".join(map(str, merges)) or "-"
    return f"{merges[0]}…{merges[-1]} ({len(merges)})"


WIDE_PRESETS = 120
"""Below this many columns `presets` prints its compact form: one line a preset, no number cut."""


def _compact_presets(presets, parameter_counts) -> Table:
    """One line a preset (80 columns hold it): its name (an ``-hml`` one trains under
    HebbianMetaLearning's protocol), model (and optimizer, where not OpenES), generations ×
    population, merges, parameters; no number wraps or is cut short."""
    table = Table(title="presets", box=None, pad_edge=False)
    table.add_column("preset", no_wrap=True)
    table.add_column("model", no_wrap=True)
    table.add_column("gen × pop", justify="right", no_wrap=True)
    table.add_column("merges after", no_wrap=True)
    table.add_column("parameters", justify="right", no_wrap=True)
    for name, config in presets.items():
        start, end = parameter_counts(config)
        merges = config.merge_at
        table.add_row(
            name,
            config.model + ("" if config.optimizer == "openes" else f" {config.optimizer}"),
            f"{config.generations:,} × {config.es.popsize}",
            _merges(merges),
            f"{start:,}" if start == end else f"{start:,} → {end:,}",
        )
    return table


@click.group()
def db():
    """Database maintenance."""


@db.command()
@db_option
@json_option('One JSON object, for scripts: {"database", "from_schema", "schema", "upgraded"}.')
def upgrade(db, as_json):
    """Bring a database written by an older antmorph to the current schema."""
    from antmorph.store import database_url
    from antmorph.store import upgrade as upgrade_database
    from antmorph.store.engine import describe

    old, new = upgrade_database(db)
    if as_json:
        done = {"database": describe(database_url(db)), "from_schema": old, "schema": new}
        echo_json({**done, "upgraded": old != new})
        return
    click.echo(f"schema {old} → {new}" if old != new else f"already at schema {new}")


@db.command()
@db_option
@json_option('One JSON object, for scripts: {"database", "ok", "problems"}.')
def check(db, as_json):
    """Check every stored blob against its checksum, and what every reader relies on: JSON
    that parses, configs that are RunConfigs, blob shapes that fit them (and SQLite's own
    structure).

    Exit status 1 and one line per problem when anything is damaged (with --json: the
    problems as a list, and the same exit status).
    """
    from antmorph.evolution.checkpoints import initial_network

    with open_store(db) as store:
        problems = store.check(network_of=initial_network)
    if as_json:
        found = {"database": store.location, "ok": not problems, "problems": problems}
        echo_json(found)
        if problems:
            raise SystemExit(1)
        return
    for problem in problems:
        click.echo(problem)
    if problems:
        click.echo(f"{plural(len(problems), 'problem')} in {store.location}", err=True)
        raise SystemExit(1)
    click.echo(
        f"{store.location}: every blob matches its checksum and fits its run; no problem found"
    )


@db.command()
@click.argument("destination", metavar="DEST", type=click.Path(dir_okay=False))
@db_option
@json_option('One JSON object, for scripts: {"database", "destination", "bytes"} (once checked).')
def backup(destination, db, as_json):
    """Copy a SQLite database, live runs and all, into one consistent file DEST.

    A WAL database is the .db file plus its -wal file (committed data not yet folded in): never
    copy the .db alone. DEST is a single file (no -wal) that antmorph or sqlite3 open directly.
    """
    from antmorph.store import StoreError, database_url
    from antmorph.store.engine import describe, sqlite_file

    url = database_url(db)
    if sqlite_file(url) is None:  # before connecting: a server's database may be empty or away
        raise StoreError(
            f"antmorph db backup copies SQLite files; back up {describe(url)} with the "
            "server's tools (pg_dump)"
        )
    with open_store(db) as store:
        size = store.backup(destination)
    if as_json:
        done = {"database": store.location, "destination": destination, "bytes": size}
        echo_json(done)
        return
    click.echo(f"{store.location} → {destination} ({size / 1e6:.1f} MB, checked)")
