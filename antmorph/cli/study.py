"""`antmorph study`: the paper's whole experiment (or a smaller one) as one stored plan.

create → plan → run → report; show and list say where a study stands. See docs/study.md.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from pathlib import Path

import click
from rich.console import Console
from rich.table import Table
from rich.text import Text

from antmorph.cli import signals
from antmorph.cli.options import (
    MERGE_AT,
    Integer,
    Number,
    check_workers,
    count,
    db_option,
    json_option,
    open_store,
    parse_bodies,
    plain_warning,
    protocol_option,
    read_only,
    with_executor_options,
    with_progress_options,
)
from antmorph.cli.progress import Field, progress_reporter
from antmorph.cli.study_view import TASK_STATES, show_study
from antmorph.cli.watch import watch_options
from antmorph.errors import ConfigError
from antmorph.report.tables import IDENTIFIER
from antmorph.study.scales import SCALES
from antmorph.text import command, parse_int, plural, printable, shown

STUDY_FIELDS = (
    Field("running", "running", keep=2),
    Field("current", "task", keep=3),  # where the (first) running task is: 12/80 generations
    Field("steps_per_s", "steps/s", "{:.0f}", suffix=True, keep=1),
)
TICK_S = 30.0
"""`study run` logs a progress line at least this often, even while no generation ends (a
merge's K-Means once left 104 s between lines)."""


@click.group()
def study() -> None:
    """A stored plan of runs, branches, evaluations and the report, run by `study run`.

    `antmorph study create NAME --scale quick` stores every task with its exact config;
    `study plan NAME` estimates the cost; `study run NAME` (any number of processes, on any
    machines sharing the database) executes what is ready until the study is done; kill it
    at any moment and run it again: it continues, with results identical to an uninterrupted
    study. Scales: paper (the paper exactly), medium (all 12 models at a fraction of the budget),
    quick (the pipeline end to end); `antmorph study create --help` says what each costs and can
    and cannot show.
    """


@study.command()
@click.argument("name")
@db_option
@click.option(
    "--scale",
    "scale_name",
    default="paper",
    show_default=True,
    type=click.Choice(list(SCALES)),
    help=" ".join(f"{scale.name}: {scale.shows}." for scale in SCALES.values()),
)
@click.option(
    "--seeds",
    default=None,
    help="A count (5: seeds 0-4), a comma list (0,1,2), or `auto`: as many as the --pilot "
    "says the study's comparisons (its --primary ones, if declared) need for 80% power "
    "[default: the scale's].",
)
@click.option(
    "--pilot",
    metavar="PATH|URL",
    default=None,
    help="With --seeds auto: a database of evaluated runs (a finished smaller study) whose "
    "between-seed spread sizes the study (`study plan --pilot` shows the reading).",
)
@click.option(
    "--models",
    default=None,
    help="Comma list of presets [paper, medium: Table 1's eight; quick: static,abcd,"
    "evolve-merge]; a model that merges also gets branches from its first merges.",
)
@protocol_option(
    None,
    "Evaluation protocol [default: the scale's]: paper, quick, study-quick, "
    "one stored before, or a NEW name for what --morphologies/--episodes/"
    "--episode-steps define.",
)
@click.option("--morphologies", help="Bodies of a new protocol (as `antmorph evaluate`).")
@click.option("--episodes", type=count(), help="Episodes per body of a new protocol.")
@click.option(
    "--episode-steps", "eval_steps", type=count(), help="Steps per episode of a new protocol."
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="NAME=VALUE",
    help="A setting of every run, over the scale's (repeatable): --set popsize=8.",
)
@click.option(
    "--grid",
    "grid",
    multiple=True,
    metavar="NAME=V1,V2,...",
    help="A sweep (repeatable): every combination of the values is a model of its own for each "
    "of --models, with its runs, branches, evaluations and report row, e.g. --grid "
    "sigma_init=0.05,0.1 --grid popsize=64,128 (values of a list setting apart with ;: "
    "hidden=64,32;128).",
)
@click.option(
    "--merge-at",
    type=MERGE_AT,
    help="Merge schedule of the models that merge [default: the paper's, scaled].",
)
@click.option(
    "--branches",
    type=Integer(0, 1000),
    default=None,
    help="Branch from this many of a merging run's first merges (never its last; more "
    "than there are is refused) [default: 4, or all but the last merge where there "
    "are fewer].",
)
@click.option(
    "--report-dir",
    type=click.Path(file_okay=False),
    help="Where the final report task writes Table 1 and the figures [default: "
    "./NAME-report, made absolute now].",
)
@click.option(
    "--figures/--no-figures",
    default=True,
    show_default=True,
    help="Whether the report task draws the `report --plots` figures (they render "
    "episodes offscreen: a machine without EGL or OSMesa needs --no-figures).",
)
@click.option(
    "--primary",
    metavar="A>B:METRIC,...",
    help="The comparisons the study is for, declared now: its report adjusts them as one family "
    "and the paper's others apart, e.g. abcd>static:novel,384rules>abcd:novel (a side: a "
    "model, Nrules: a merging model's row with N rules, or with --grid a grid point as the "
    "study names it, abcd-sigma_init=0.05).",
)
def create(
    name,
    db,
    scale_name,
    seeds,
    models,
    protocol,
    morphologies,
    episodes,
    eval_steps,
    settings,
    grid,
    merge_at,
    branches,
    report_dir,
    figures,
    primary,
    pilot,
):
    """Store study NAME: every run, branch, evaluation and the report, with dependencies.

    Creating the same study again changes nothing; another plan under an existing name is
    refused. Nothing runs yet: `antmorph study plan NAME` estimates, `study run NAME` runs.
    """
    from antmorph.api.commands import plan_study
    from antmorph.store.studies import StudyStore
    from antmorph.study.plan import store_plan

    axes = _grid(grid)
    with contextlib.ExitStack() as opened:
        protocols = opened.enter_context(_maybe_store(db))
        planned = plan_study(
            protocols,
            name,
            scale_name,
            seeds="auto" if seeds == "auto" else _seeds(seeds),
            pilot=None if pilot is None else opened.enter_context(open_store(read_only(pilot))),
            models=None if models is None else _models(models),
            protocol=protocol,
            bodies=None if morphologies is None else parse_bodies(morphologies, "--morphologies"),
            episodes=episodes,
            episode_steps=eval_steps,
            settings=_overrides(settings),
            merge_at=merge_at,
            branches=branches,
            report_dir=report_dir,
            figures=figures,
            primary=primary,
            grid=axes,
        )
    if planned.power is not None:
        _said_seeds(planned.power, planned.beyond)
    plan, chosen, out = planned.plan, planned.protocol, planned.report_dir
    with open_store(db, create=True) as store:
        created = store_plan(store, plan, chosen, warn=plain_warning)
        if not created:  # its report goes where it was created
            with StudyStore(store) as studies:
                out = studies.get(name).settings["report_dir"]
    runs = sum(t.kind == "run" for t in plan.tasks)
    branched = sum(t.kind == "branch" for t in plan.tasks)
    verb = "created" if created else "exists, unchanged:"
    points = _grid_words(axes, len(plan.settings["models"]))
    click.echo(
        f"study {name} {verb} {plural(len(plan.tasks), 'task')} ({plural(runs, 'run')}{points}, "
        f"{plural(branched, 'branch')}, {plural(runs + branched, 'evaluation')} under protocol "
        f"{chosen.name}, 1 report into {out}); next: {command('study', 'plan', name)}, then "
        f"{command('study', 'run', name)}",
        err=True,
    )


@study.command(name="plan")
@click.argument("name")
@db_option
@click.option(
    "--cores",
    default=None,
    help="Comma list of core counts to give wall times for [default: this machine's, 64, 512].",
)
@click.option(
    "--measure",
    is_flag=True,
    help="Measure this machine's throughput again (otherwise the stored measurement, "
    "made the first time).",
)
@click.option(
    "--measure-seconds",
    type=Number(0.1, 3600.0),
    default=3.0,
    show_default=True,
    help="Seconds of episodes per network when measuring.",
)
@click.option(
    "--pilot",
    metavar="PATH|URL",
    default=None,
    help="A database of evaluated runs (a finished smaller study): for each of its report's "
    "comparisons, the seeds NAME needs for 80% power, and what they cost.",
)
@click.option(
    "--pilot-protocol",
    default=None,
    metavar="NAME",
    help="The protocol the pilot's runs were scored under [default: NAME's].",
)
@click.option(
    "--smallest-effect",
    type=Number(-1e12, 1e12),
    default=None,
    help="The smallest difference of scores worth finding; with --pilot, the seeds for it too.",
)
@json_option("Print the estimate as JSON.")
def plan_command(
    name, db, cores, measure, measure_seconds, pilot, pilot_protocol, smallest_effect, as_json
):
    """Estimate study NAME's cost: env steps, core-hours, wall time on N cores.

    This machine is measured once (control steps per second of one process, per network of the
    study, training episodes; the ES update per generation at each population and parameter
    count; each merge's K-Means) and the measurement is stored with the study, with the machine
    and its load then; steps are upper bounds (episodes that end early cost less).

    With --pilot DB: the power of the plan. The pilot's between-seed spread gives, for each of
    its report's comparisons (each reduced rule set against αABCD, αABCD against static; seed
    by seed where runs share a lineage), the seeds for 80% power of a two-sided t test at the
    observed difference (and at --smallest-effect), at the level that survives Holm's
    adjustment over the family (0.05 / its size), with the core-hours at NAME's scale.
    """
    from antmorph.exec.base import available_cores
    from antmorph.store.studies import StudyStore
    from antmorph.study.cost import estimate, other_machine

    counts = _int_list(cores, "--cores", low=1) if cores else [available_cores(), 64, 512]
    with open_store(db) as store, StudyStore(store.url) as studies:
        info = studies.get(name)
        throughput = _measured(studies, info, measure_seconds, again=measure)
    elsewhere = other_machine(throughput)
    result = estimate(info, throughput, counts)
    power = None
    if pilot is not None:
        from antmorph.report.primary import from_json

        declared = from_json(info.settings.get("primary"))
        power = _power(
            pilot, pilot_protocol or info.settings["protocol"], smallest_effect, declared
        )
    per_seed = result.core_hours / max(1, len(info.settings.get("seeds") or [1]))
    if as_json:
        click.echo(
            json.dumps(
                {
                    "study": name,
                    "steps": result.steps,
                    "total_steps": result.total_steps,
                    "core_hours": result.core_hours,
                    "update_hours": result.update_hours,
                    "merge_hours": result.merge_hours,
                    "critical_path_hours": result.critical_path_hours,
                    "wall_hours": {str(n): h for n, h in result.wall_hours.items()},
                    "throughput": throughput,
                    "measured_elsewhere": elsewhere,
                    **(
                        {}
                        if power is None
                        else {
                            "core_hours_per_seed": per_seed,
                            "power": [
                                {
                                    **row.to_json(),
                                    "core_hours_observed": _at(row.seeds_observed, per_seed),
                                    "core_hours_smallest": _at(row.seeds_smallest, per_seed),
                                }
                                for row in power
                            ],
                        }
                    ),
                },
                indent=1,
            )
        )
        return
    out = Console(highlight=False)
    table = Table(title=f"study {name}: cost at most (episodes that end early cost less)")
    for column in ("tasks", "env steps"):
        table.add_column(column, justify="right")
    for kind, steps in result.steps.items():
        n = sum(t.kind == kind for t in info.tasks)
        table.add_row(f"{n} {kind}", f"{steps:,}")
    table.add_row("total", f"{result.total_steps:,}")
    out.print(table)
    for line in _measurement_lines(throughput):
        out.print(line, markup=False)
    if elsewhere:
        out.print(
            f"note: that is another machine ({elsewhere}); "
            f"`{command('study', 'plan', name, '--measure')}` measures this one (`study "
            "run` does so itself)",
            markup=False,
        )
    out.print(
        f"core-hours: {result.core_hours:,.1f} (of which ES updates "
        f"{_hours(result.update_hours)}, merges {_hours(result.merge_hours)}); critical "
        "path (unlimited cores: one episode and one ES update per generation, and the "
        f"merges; the store's commits and the report's figures left out): "
        f"{_hours(result.critical_path_hours)}",
        markup=False,
    )
    for n, hours in result.wall_hours.items():
        out.print(f"wall time on {plural(n, 'core')}: {_hours(hours)}", markup=False)
    if power is not None:
        out.print(_power_table(name, power, per_seed, smallest_effect))


def _power(pilot: str, protocol: str, smallest: float | None, primary=()):
    from antmorph.study.power import power_from_pilot

    with open_store(read_only(pilot)) as store:
        return power_from_pilot(store, protocol, smallest=smallest, primary=primary)


def _at(seeds: int | None, per_seed: float) -> float | None:
    return None if seeds is None else seeds * per_seed


def _power_table(name: str, rows, per_seed: float, smallest: float | None) -> Table:
    alpha = rows[0].alpha
    table = Table(
        title=f"seeds for 80% power (two-sided t test at α = {alpha:.2g}: 0.05 over the "
        f"family of {len(rows)}); core-hours at {name}'s scale, {per_seed:,.1f} a seed",
        title_justify="left",
    )
    columns = ["A", "B", "metric", "pilot", "difference", "spread", "seeds", "core-hours"]
    if smallest is not None:
        columns += [f"seeds at {smallest:+g}", "core-hours at it"]
    for column in columns:
        table.add_column(column, justify="left" if column in ("A", "B", "metric") else "right")
    for row in rows:
        spread = f"{row.spread_a:,.1f}" + ("" if row.paired else f" / {row.spread_b:,.1f}")
        cells = [
            row.a,
            row.b,
            row.metric,
            f"{row.pilot_seeds} {'pairs' if row.paired else 'a side'}",
            f"{row.difference:+,.1f}",
            spread,
            _seed_cell(row.seeds_observed),
            _core_hours(row.seeds_observed, per_seed),
        ]
        if smallest is not None:
            cells += [_seed_cell(row.seeds_smallest), _core_hours(row.seeds_smallest, per_seed)]
        table.add_row(*(Text(printable(cell)) for cell in cells))
    return table


def _seed_cell(seeds: int | None) -> str:
    return "> 1,000" if seeds is None else f"{seeds:,}"


def _core_hours(seeds: int | None, per_seed: float) -> str:
    return "-" if seeds is None else f"{seeds * per_seed:,.1f}"


def _plan_note(studies, info, note) -> None:
    """At the start of `study run`: `study plan`'s estimate of what is left, from the stored
    measurement, measured again first where it was made on another machine."""
    from antmorph.exec.base import available_cores
    from antmorph.study.cost import MEASURE_S, estimate

    if info.throughput is None or info.done:
        return
    throughput = _measured(studies, info, MEASURE_S, note=note)
    if throughput is not info.throughput:
        for line in _measurement_lines(throughput):
            note(line, event="measured")
    done = frozenset(t.key for t in info.tasks if t.state == "DONE")
    cores = available_cores()
    left = estimate(info, throughput, [cores], done)
    note(
        f"study plan's estimate for the {plural(len(info.tasks) - len(done), 'task')} left: at "
        f"most {_hours(left.wall_hours[cores])} on {plural(cores, 'core')} (its steps are upper "
        "bounds)",
        event="estimate",
        hours=round(left.wall_hours[cores], 4),
    )


def _measured(studies, info, seconds: float, *, again: bool = False, note=None) -> dict:
    """The study's stored measurement of this machine, completed with the ES updates and merges
    an older one lacks; measured (and stored) where there is none, where ``again``, or where
    ``note`` is given (`study run`) and it was made on another machine, which ``note`` is told."""
    from antmorph.study.cost import measure, missing, other_machine, provenance

    stored = info.throughput
    elsewhere = None if stored is None else other_machine(stored)
    if stored is None or again or (note is not None and elsewhere):
        if stored is not None and not again:
            note(
                f"the study's throughput was {provenance(stored)}, on another machine "
                f"({elsewhere}): measuring this one"
            )
        throughput = measure(info, seconds)
    elif missing(info, stored) and not elsewhere:
        if note is not None:
            note(
                "the study's stored measurement lacks ES updates or merges this plan needs "
                "(made by an older antmorph): measuring them"
            )
        throughput = measure(info, seconds, known=stored)
    else:
        return stored
    studies.set_throughput(info.name, throughput)
    return throughput


def _measurement_lines(throughput: dict) -> list[str]:
    from antmorph.study.cost import provenance

    rates = ", ".join(f"{k} {v:,.0f}" for k, v in throughput["steps_per_s"].items())
    lines = [f"throughput {provenance(throughput)}; one process, control steps/s: {rates}"]
    tells = throughput.get("tell_s", {})
    merges = [(k.split("x"), v) for k, v in throughput.get("merge_s", {}).items()]
    if tells:
        lines.append(
            "ES update per generation (the master): "
            + ", ".join(f"{_update(key)} {_seconds(v)}" for key, v in tells.items())
        )
    if merges:
        lines.append(
            "K-Means per merge (one thread): "
            + ", ".join(f"{int(r):,} rules {_seconds(v)}" for (r, _), v in merges)
        )
    return lines


def _update(key: str) -> str:
    """A measured ES update by its key: ``500x61440`` (OpenES's tell) as 'pop 500 x 61,440
    parameters', ``cma:500x1920`` (CMA-ES's ask + tell) as 'CMA-ES pop 500 x 1,920 …'."""
    from antmorph.evolution.optimizers import OPTIMIZERS

    optimizer, _, size = key.rpartition(":")
    popsize, n_params = (int(n) for n in size.split("x"))
    titled = OPTIMIZERS[optimizer].title if optimizer in OPTIMIZERS else optimizer
    named = f"{titled} " if optimizer else ""
    return f"{named}pop {popsize} x {n_params:,} parameters"


def _seconds(seconds: float) -> str:
    if seconds < 0.1:
        return f"{seconds * 1000:.1f} ms"
    return f"{seconds:.2f} s" if seconds < 10 else f"{seconds:.0f} s"


@study.command()
@click.argument("name")
@db_option
@click.option(
    "--state",
    "states",
    multiple=True,
    type=click.Choice(TASK_STATES, case_sensitive=False),
    help="Only the tasks in this state, all of them (repeatable). STALE: RUNNING, but its "
    "process died.",
)
@click.option(
    "--all", "show_all", is_flag=True, help="Every task, DONE too [default: what needs an eye]."
)
@json_option("Print every task as JSON.")
@watch_options
def show(name, db, states, show_all, as_json, watch, interval):
    """Where study NAME stands: its counts, then the tasks RUNNING, STALE, FAILED and the
    next PENDING ones, as many as a screen holds (--all: every task): state, run progress,
    run, holder. `--watch` redraws it as the study runs, until q or Ctrl-C."""
    show_study(name, db, states, show_all, as_json, watch, interval)


@study.command(name="list")
@db_option
@json_option(
    "One JSON array, for scripts: each study's settings, its tasks in each state and its "
    "training so far (generations_done of generations_total), as `antmorph.open(DB).studies()`."
)
def list_command(db, as_json):
    """Every study in the database, with its progress."""
    from antmorph.api.client import Client

    with open_store(db) as store:
        rows = Client(store).studies().to_dict(orient="records")
    if as_json:  # tuples are JSON arrays; numpy's integers plain ones
        click.echo(json.dumps(rows, indent=1, default=int))
        return
    table = Table(title="studies")
    for column in ("study", "scale", "seeds", "models", "protocol", "tasks done"):
        table.add_column(column, **IDENTIFIER if column == "study" else {})
    for row in rows:
        cells = (
            row["study"],
            row["scale"],
            ",".join(map(str, row["seeds"])),
            ",".join(row["models"]) + (f" ({_grid_size(row['grid'])} grid)" if row["grid"] else ""),
            row["protocol"],
            f"{row['done']}/{row['tasks']}",
        )
        table.add_row(*(Text(printable(cell)) for cell in cells))  # text, never markup
    Console(highlight=False).print(table)


@study.command(name="run")
@click.argument("name")
@db_option
@click.option(
    "--concurrent-runs",
    "concurrent",
    type=Integer(1, 1000),
    default=1,
    show_default=True,
    help="Tasks at once in this process. On Ray they share the cluster's actors, so "
    "one run's ES update overlaps the others' rollouts (4 or more on a cluster); on "
    "the pool each gets its own --workers processes.",
)
@click.option("--retry-failed", is_flag=True, help="Run FAILED tasks again.")
@with_executor_options
@with_progress_options
def run_command(
    name, db, concurrent, retry_failed, workers, executor_kind, ray_address, log_format, quiet
):
    """Execute study NAME's ready tasks until it is done, then write its report.

    Idempotent and resumable: SIGKILL it at any moment and run it again (here or on another
    machine with the same database) and it continues, with results identical to an
    uninterrupted study. Several `study run` processes share the work; none takes a task
    another live process holds. Ctrl-C stops after the current generations.
    """
    from antmorph.store.studies import StudyStore
    from antmorph.study.runner import SlotExecutors, StudyRunner

    if executor_kind == "pool":
        check_workers(workers, warn=lambda message: None)
    # One connection stays open for the whole command: a process whose last connection to a
    # SQLite file closes and reopens while another process exits can read a half-removed WAL.
    with open_store(db) as store, StudyStore(store.url) as studies:
        info = studies.get(name)
        if retry_failed:
            studies.retry_failed(name)
        url, total = store.url, len(info.tasks)
        started = time.perf_counter()
        with progress_reporter(
            total,
            info.counts()["DONE"],
            f"study {name}",
            fields=STUDY_FIELDS,
            unit="task",
            log_format=log_format,
            quiet=quiet,
            every_s=10.0,
        ) as reporter:
            _plan_note(studies, info, reporter.note)
            events, tick = _events(reporter, info)
            with (
                SlotExecutors(executor_kind, workers, ray_address, reporter.warn) as pick,
                _ticking(events, tick),
            ):
                runner = StudyRunner(url, name, pick, concurrent=concurrent, events=events)
                outcome = runner.run()
            final = studies.get(name)
    seconds = time.perf_counter() - started
    counts = final.counts()
    if outcome.interrupted:
        reporter.summary(
            f"interrupted: {counts['DONE']}/{total} tasks done; continue with "
            f"`{command('study', 'run', name)}`",
            event="interrupted",
        )
        raise SystemExit(signals.interrupted_status())  # 130 after Ctrl-C, 143 after SIGTERM
    if counts["FAILED"]:
        first = outcome.failed[0] if outcome.failed else f"see {command('study', 'show', name)}"
        again = command("study", "run", name, "--retry-failed")
        raise ConfigError(
            f"study {name}: {plural(counts['FAILED'], 'task')} failed ({first}); "
            f"fix, then `{again}`"
        )
    if final.done:
        out = final.settings.get("report_dir")
        reporter.summary(
            f"study {name} done: {plural(total, 'task')} in {seconds:.0f} s here; report in {out}",
            study=name,
            seconds=round(seconds, 1),
        )
    else:
        reporter.summary(
            f"study {name}: {counts['DONE']}/{total} tasks done; the rest are "
            "held by other processes",
            study=name,
        )


@study.command()
@click.argument("name")
@db_option
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default=None,
    help="Directory for Table 1 (table1.txt, report.json) and figures/ [default: the "
    "study's report directory]; also becomes the study's report directory.",
)
def report(name, db, out):
    """Write study NAME's report now (Table 1 and the `report --plots` figures), done or not:
    a model appears once its runs are finished and evaluated."""
    from antmorph.store.studies import StudyStore
    from antmorph.study.runner import write_report
    from antmorph.study.specs import task_spec

    if out is not None and not out.strip():  # Path("") is the working directory: not by accident
        raise ConfigError("--out is empty: give a directory, e.g. ./quick-report")
    with open_store(db) as store, StudyStore(store.url) as studies:
        info = studies.get(name)
        report_task = next(t for t in info.tasks if t.kind == "report")
        target = str(Path(out).resolve()) if out is not None else info.settings["report_dir"]
        directory = write_report(store, info, target, figures=task_spec(report_task).figures)
        if out is not None:  # only a report written moves the study's report directory
            studies.set_report_dir(name, target)
    click.echo((directory / "table1.txt").read_text(), nl=False)
    click.echo(f"wrote {directory}", err=True)


# -- helpers --------------------------------------------------------------------------------------


def _said_seeds(needs, beyond: int) -> None:
    """``--seeds auto``: the seeds the pilot's comparison needs, said in one line on stderr."""
    click.echo(
        printable(
            f"seeds auto: {needs.seeds_observed} (the pilot's {needs.a} vs {needs.b} on "
            f"{needs.metric} needs them for 80% power at α = {needs.alpha:.2g}"
            + (f"; {beyond} beyond reach" if beyond else "")
            + ")"
        ),
        err=True,
    )


def _seeds(text: str | None) -> int | list[int] | None:
    """``5``: a count (seeds 0-4, checked by plan_study); ``0,1,2``: those seeds."""
    if text is None:
        return None
    values = _int_list(text, "--seeds")
    return values[0] if len(values) == 1 and "," not in text else values


def _int_list(text: str, option: str, low: int = 0) -> list[int]:
    """Integers in ASCII digits, comma-separated; none, an empty item (``1,``: a list cut short
    or a count mistyped), or one below ``low`` is refused."""
    try:
        values = [parse_int(part) for part in text.split(",")]
    except ValueError:
        raise ConfigError(
            f"{option} takes a count or a comma list of integers (digits 0-9), got {shown(text)}"
        ) from None
    if not values or any(v < low for v in values):
        words = "non-negative integers" if low == 0 else f"integers of at least {low}"
        raise ConfigError(f"{option} takes {words}, got {shown(text)}")
    return values


def _models(text: str) -> list[str]:
    return [m.strip() for m in text.split(",") if m.strip()]


def _overrides(settings) -> dict:
    from antmorph.evolution.settings import parse_setting

    overrides = {}
    for item in settings:
        key, equals, value = item.partition("=")
        if not equals:
            raise ConfigError(f"--set takes NAME=VALUE, got {item!r}")
        overrides[key.strip()] = parse_setting(key.strip(), value)
    return overrides


def _grid(items) -> dict:
    """``--grid NAME=V1,V2`` options as setting → values, each value parsed as ``--set`` parses
    it (one `error:` line for a bad name or value); values apart at ``;`` where the text has one
    (a list setting's values hold commas), else at commas."""
    from antmorph.evolution.settings import parse_setting

    axes: dict = {}
    for item in items:
        key, equals, text = item.partition("=")
        key = key.strip()
        if not equals or not key:
            raise ConfigError(f"--grid takes NAME=V1,V2,..., got {shown(item)}")
        if key in axes:
            raise ConfigError(f"--grid {key} is given twice: give its values once, {key}=A,B")
        parts = text.split(";") if ";" in text else text.split(",")
        axes[key] = [parse_setting(key, part) for part in parts]
    return axes


def _grid_words(axes: dict, models: int) -> str:
    """``: 2 × 2 grid points`` (for each of the models where there are several), or nothing."""
    if not axes:
        return ""
    times = f" for each of {models} models" if models > 1 else ""
    return f": {_grid_size(axes)} grid points{times}"


def _grid_size(axes: dict) -> str:
    """``2 × 2``: the values of each grid setting."""
    return " × ".join(str(len(values)) for values in axes.values())


class _NoProtocols:
    """Where the database does not exist yet: only the built-in protocols are known."""

    def protocols(self):
        return []


def _maybe_store(db):
    """The store to resolve protocols in, read only; where there is no database yet (a new
    file, an empty server database), none: nothing is created before the plan is valid."""
    from contextlib import nullcontext

    from antmorph.store import MissingDatabaseError
    from antmorph.store.engine import database_url, sqlite_file

    path = sqlite_file(database_url(db))
    if path is not None and not path.exists():
        return nullcontext(_NoProtocols())
    try:
        return open_store(db)
    except MissingDatabaseError:
        return nullcontext(_NoProtocols())


def _hours(hours: float) -> str:
    if hours < 1 / 60:
        return f"{hours * 3600:.0f} s"
    return f"{hours * 60:.0f} min" if hours < 2 else f"{hours:.1f} h ({hours / 24:.1f} days)"


def _events(reporter, info, clock=time.monotonic):
    """The runner's events as progress: a line per task started and ended, a line at each task's
    first generation here, and a progress update (tasks done, tasks running, where the running
    task is, steps/s over the last minute, the ETA of :class:`antmorph.study.progress.
    StudyProgress`) after each generation or chunk of episodes; ``tick`` (every second) updates
    once TICK_S pass without one, so a log never goes quiet for long. Returns the events and
    ``tick``."""
    from antmorph.study.progress import StudyProgress
    from antmorph.study.runner import Events
    from antmorph.study.specs import task_spec

    state = {"done": reporter.completed, "running": 0, "where": {}, "began": {}, "updated": clock()}
    progress = StudyProgress(info.tasks, clock())

    def started(task):
        state["running"] += 1
        state["where"][task.key] = f"{task.key} started"
        state["began"][task.key] = clock()
        reporter.note(f"started {task.key}", event="task_started", task=task.key)
        _update()

    def ended(task) -> None:
        state["where"].pop(task.key, None)
        state["began"].pop(task.key, None)
        state["running"] -= 1

    def finished(task, seconds):
        progress.finished(task.key, clock())
        ended(task)
        state["done"] += 1
        reporter.note(
            f"done {task.key} in {seconds:.0f} s",
            event="task_done",
            task=task.key,
            seconds=round(seconds, 1),
        )
        _update()

    def failed(task, message):
        progress.stopped(task.key)
        ended(task)
        reporter.warn(f"task {task.key} failed: {message}")
        _update()

    def generation(task, report):
        now = clock()
        start = task_spec(task).start_generation if task.kind == "branch" else 0  # a run: 0
        progress.generation(task.key, start, report.generation, report.total, report.env_steps, now)
        where = f"{task.key} {report.generation + 1}/{report.total} generations"
        if state["where"].get(task.key, "").endswith(" started"):
            seconds = now - state["began"].get(task.key, now)
            reporter.note(
                f"{where} (its first generation here, {seconds:.0f} s after it started)",
                event="task_progress",
                task=task.key,
                run_id=report.run_id,
                name=report.name,
                done=report.generation + 1,
                total=report.total,
            )
        state["where"][task.key] = where
        _update()

    def episodes(task, done, total):
        progress.episodes(task.key, done, total, clock())
        state["where"][task.key] = f"{task.key} {done}/{total} episodes"
        _update()

    def _update():
        where = list(state["where"].values())
        here = None if not where else where[0] + (f" (+{len(where) - 1} more)" if where[1:] else "")
        state["updated"] = clock()
        reporter.update(
            state["done"],
            running=state["running"],
            current=here,
            steps_per_s=progress.steps_per_s,
            remaining_s=progress.remaining_s,
        )

    def tick():
        if clock() - state["updated"] >= TICK_S:
            _update()

    events = Events(
        started=started,
        finished=finished,
        failed=failed,
        generation=generation,
        episodes=episodes,
        warn=reporter.warn,
    )
    return events, tick


@contextlib.contextmanager
def _ticking(events, tick):
    """Call ``tick`` every second (under the events' lock) while the study runs."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(1.0):
            with events.lock:
                tick()

    thread = threading.Thread(target=loop, daemon=True, name="study-progress")
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
