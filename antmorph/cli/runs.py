"""Commands that compute: run, resume, branch, evaluate."""

from __future__ import annotations

import contextlib
import time

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from antmorph.cli.options import db_option, make_executor, open_store, with_executor_options
from antmorph.presets import PRESETS

console = Console(stderr=True)


def _preset_help() -> str:
    return "; ".join(f"{name}: {config.description}" for name, config in PRESETS.items())


def _int_list(value: str | None) -> tuple[int, ...] | None:
    if value is None:
        return None
    value = value.strip()
    if value in ("", "none"):
        return ()
    try:
        return tuple(int(part) for part in value.split(","))
    except ValueError:
        raise click.BadParameter(f"expected generations like 600,800,1000; got {value!r}") from None


@contextlib.contextmanager
def _progress(total: int, start: int, label: str):
    """A rich progress bar fed by the run loop's GenerationReports."""
    columns = (
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("mean {task.fields[mean]:>9}  max {task.fields[max]:>9}  "
                   "rules {task.fields[rules]:>6}  {task.fields[rate]:>7} steps/s"),
        TimeRemainingColumn(),
    )  # fmt: skip
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task(
            label, total=total, completed=start, mean="-", max="-", rules="-", rate="-"
        )

        def listener(report) -> None:
            if report.merged_to is not None:
                progress.console.print(
                    f"  merge after generation {report.generation + 1}: "
                    f"{report.rule_count} → {report.merged_to} rules"
                )
            rate = report.env_steps / max(report.wall_time_s, 1e-9)
            progress.update(
                task, completed=report.generation + 1, mean=f"{report.fitness_mean:.1f}",
                max=f"{report.fitness_max:.1f}",
                rules=str(report.merged_to or report.rule_count or "-"), rate=f"{rate:.0f}",
            )  # fmt: skip
            if report.nonfinite:
                progress.console.print(
                    f"  generation {report.generation}: {report.nonfinite} non-finite "
                    "fitness values, ranked last"
                )

        yield listener


@click.command()
@click.option("--preset", default="demo", show_default=True, help=f"Model to run. {_preset_help()}")
@db_option
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--generations", type=click.IntRange(min=1), help="Override the preset's count.")
@click.option("--popsize", type=click.IntRange(min=2), help="Population size (even).")
@click.option("--episode-steps", type=click.IntRange(min=1), help="Control steps per episode.")
@click.option("--merge-at", help="Generations after which rules are halved, e.g. 600,800.")
@click.option("--checkpoint-every", type=click.IntRange(min=1), help="Keep a snapshot every N.")
@click.option("--name", help="Run name [default: preset, seed and time].")
@with_executor_options
def run(preset, db, seed, generations, popsize, episode_steps, merge_at, checkpoint_every, name,
        workers, executor_kind, ray_address):  # fmt: skip
    """Evolve a model from a preset (options override its settings).

    Ctrl-C stops after storing what is done; `antmorph resume RUN` continues it exactly.
    """
    from antmorph import experiment
    from antmorph.presets import get_preset

    overrides = {
        "generations": generations, "popsize": popsize, "episode_steps": episode_steps,
        "merge_at": _int_list(merge_at), "checkpoint_every": checkpoint_every,
    }  # fmt: skip
    config = get_preset(preset).replace(**{k: v for k, v in overrides.items() if v is not None})
    with (
        open_store(db, create=True) as store,
        make_executor(executor_kind, workers, ray_address) as executor,
        _progress(config.generations, 0, preset) as listener,
    ):
        started = time.perf_counter()
        run_id = experiment.start(
            store, config, seed, executor, name=name, preset=preset, listener=listener
        )
        info = store.get_run(run_id)
    console.print(
        f"run {run_id} ({info.name}) finished in {time.perf_counter() - started:.0f} s; "
        f"next: antmorph evaluate {run_id}"
    )


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@click.option(
    "--force", is_flag=True,
    help="Resume a RUNNING run whose process was killed before its heartbeat went stale.",
)  # fmt: skip
@with_executor_options
def resume(run_ref, db, force, workers, executor_kind, ray_address):
    """Continue RUN (id or name) from its last committed generation.

    A run that was interrupted (Ctrl-C) or whose process died (shown as STALE by `antmorph
    runs`) resumes to exactly the result it would have had.
    """
    from antmorph import experiment

    with open_store(db) as store:
        info = store.get_run(_ref(run_ref))
        done = store.latest_checkpoint(info.id)
        start = 0 if done is None else done.generation + 1
        total = info.config["generations"]
        with (
            make_executor(executor_kind, workers, ray_address) as executor,
            _progress(total, start, info.name) as listener,
        ):
            experiment.resume(
                store, info.id, executor, listener=listener, force=force,
                warn=lambda message: console.print(f"[yellow]warning:[/] {message}"),
            )  # fmt: skip
    console.print(f"run {info.id} ({info.name}) finished")


@click.command()
@click.option("--from-merge", "event_id", type=int, required=True, help="Merge event id.")
@db_option
@click.option("--generations", type=click.IntRange(min=1), help="Total [default: the parent's].")
@click.option("--merge-at", help="Further merges, e.g. 1200,1400 [default: none].")
@click.option("--name", help="Run name [default: parent name and rule count].")
@with_executor_options
def branch(event_id, db, generations, merge_at, name, workers, executor_kind, ray_address):
    """Continue the rule set of a merge event as its own run (the paper's reduced models)."""
    from antmorph import experiment

    with open_store(db) as store:
        point = store.get_merge_event(event_id)
        parent = store.get_run(point.event.run_id)
        total = generations or parent.config["generations"]
        label = f"branch {point.event.rules_after} rules"
        with (
            make_executor(executor_kind, workers, ray_address) as executor,
            _progress(total, point.event.generation + 1, label) as listener,
        ):
            run_id = experiment.branch(
                store, event_id, executor, generations=generations,
                merge_at=_int_list(merge_at) or (), name=name, listener=listener,
            )  # fmt: skip
    console.print(f"branch run {run_id} from merge event {event_id} finished")


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@click.option("--episodes", type=click.IntRange(min=1), default=100, show_default=True)
@click.option(
    "--morphologies",
    help="Comma list: standard, novel (all 30), FL-0.35, or lengths 0.4/0.4/0.38/0.4 "
    "[default: all 31].",
)
@click.option("--episode-steps", type=click.IntRange(min=1), help="[default: the run's]")
@with_executor_options
def evaluate(run_ref, db, episodes, morphologies, episode_steps, workers, executor_kind,
             ray_address):  # fmt: skip
    """Score RUN's ES mean on the standard body and the 30 novel ones; stored."""
    from antmorph.evaluate import evaluate_run
    from antmorph.report.tables import evaluation_table

    bodies = _morphologies(morphologies)
    with open_store(db) as store, make_executor(executor_kind, workers, ray_address) as executor:
        info = store.get_run(_ref(run_ref))
        with console.status(f"evaluating {info.name}: {episodes} episodes per body"):
            _, results = evaluate_run(
                store, info.id, executor, episodes=episodes, morphologies=bodies,
                max_steps=episode_steps,
            )  # fmt: skip
    Console().print(evaluation_table(info.name, results))


def _morphologies(value: str | None):
    """Bodies from a comma list: 'standard', 'novel' (all 30), FL-0.35, or 0.4/0.4/0.38/0.4."""
    from antmorph.morphology import by_name, novel

    if value is None:
        return None
    bodies = []
    for name in filter(None, (part.strip() for part in value.split(","))):
        bodies.extend(novel() if name == "novel" else [by_name(name.replace("/", ","))])
    if not bodies:
        raise ValueError("--morphologies names no body")
    return bodies


def _ref(text: str) -> int | str:
    return int(text) if text.isdigit() else text
