"""Commands that compute: run, resume, branch, evaluate."""

from __future__ import annotations

import contextlib
import json
import time

import click
from rich.console import Console

from antmorph.cli.hints import evaluate_command
from antmorph.cli.options import (
    MERGE_AT,
    Integer,
    branch_settings_option,
    check_workers,
    count,
    db_option,
    json_option,
    make_executor,
    missing_database,
    name_option,
    open_store,
    parse_bodies,
    protocol_option,
    run_config,
    seed_option,
    with_executor_options,
    with_progress_options,
    with_settings_options,
)
from antmorph.cli.progress import Field, progress_reporter
from antmorph.evolution.presets import PRESETS
from antmorph.text import run_ref, shown

console = Console(stderr=True)


def _preset_help() -> str:
    """The preset option's help: the names, with `antmorph presets` for what each is (their 26
    descriptions took 70 lines of `run --help` before its options)."""
    names = ", ".join(PRESETS)
    return f"Model to run [default: demo]: {names}; `antmorph presets` says what each is."


RUN_FIELDS = (
    Field("mean", "mean", "{:.1f}", keep=3),
    Field("max", "max", "{:.1f}", keep=1),
    Field("rules", "rules", keep=2),
    Field("steps_per_s", "steps/s", "{:.0f}", suffix=True),
)
"""What a run's progress shows after each generation (on a narrow terminal, mean and rules
stay longest); text and JSON lines add elapsed and ETA."""


@contextlib.contextmanager
def _progress(total: int, start: int, label: str, log_format: str, quiet: bool):
    """A reporter (bar, log lines or JSON lines) and the listener that feeds it the run loop's
    GenerationReports; from the run's creation (``began=reporter.for_run``) on, each line names
    the run by id and current name."""
    with progress_reporter(
        total,
        start,
        label,
        fields=RUN_FIELDS,
        log_format=log_format,
        quiet=quiet,
        numbered=True,
    ) as reporter:

        def listener(report) -> None:
            if report.name is not None:  # renamed while it trains: the next line says so
                reporter.for_run(report.run_id, report.name)
            done = report.generation + 1
            if report.merged_to is not None:  # generations count from 0, as `show` lists them
                reporter.note(
                    f"merge after generation {report.generation}: {report.rule_count} → "
                    f"{report.merged_to} rules",
                    event="merge",
                    generation=report.generation,
                    rules_before=report.rule_count,
                    rules_after=report.merged_to,
                )
            reporter.update(
                done,
                mean=report.fitness_mean,
                max=report.fitness_max,
                rules=report.merged_to or report.rule_count or None,
                steps_per_s=report.env_steps / max(report.wall_time_s, 1e-9),
            )
            if report.nonfinite:
                reporter.note(
                    f"generation {report.generation}: {report.nonfinite} non-finite fitness "
                    "values, ranked last",
                    event="nonfinite",
                    generation=report.generation,
                    count=report.nonfinite,
                )

        yield reporter, listener


@click.command()
@click.option("--preset", default=None, help=_preset_help())
@db_option
@seed_option
@click.option("--generations", type=count(), help="Override the preset's count (at most 10^6).")
@click.option("--popsize", type=count(2), help="Population size (even, at most 10^6).")
@click.option("--episode-steps", type=count(), help="Control steps per episode (at most 10^6).")
@click.option(
    "--merge-at",
    type=MERGE_AT,
    help="Counts of generations after which rules are halved, increasing, e.g. 600,800 (600: "
    "after generation 599; generations are numbered from 0); `none` for no merges [default: the "
    "preset's, less those past --generations].",
)
@click.option("--checkpoint-every", type=count(), help="Keep a snapshot every N.")
@name_option("Run name [default: PRESET-sSEED, e.g. demo-s0, or demo-s0-2 … where taken].")
@with_settings_options
@with_executor_options
@with_progress_options
def run(
    preset,
    db,
    seed,
    generations,
    popsize,
    episode_steps,
    merge_at,
    checkpoint_every,
    name,
    settings,
    config_file,
    workers,
    executor_kind,
    ray_address,
    log_format,
    quiet,
):
    """Evolve a model from a preset (options, --set and --config override its settings).

    Settings come from the preset, then the --config file, then the options and --set
    (`antmorph run --preset evolve-merge --set sigma_init=0.05 --set n_rules=768`). Ctrl-C
    stops after storing what is done; `antmorph resume RUN` continues it exactly.
    """
    from antmorph.api import commands

    explicit = {
        "generations": generations,
        "popsize": popsize,
        "episode_steps": episode_steps,
        "merge_at": merge_at,
        "checkpoint_every": checkpoint_every,
    }
    explicit = {k: v for k, v in explicit.items() if v is not None}
    warnings: list[str] = []
    config, preset, extra = run_config(
        preset, config_file, explicit, settings, warn=warnings.append
    )
    seed = extra.get("seed", 0) if seed is None else seed
    if executor_kind == "pool":  # refuse before the database is created
        check_workers(workers, warn=lambda message: None)
    label = name or extra.get("name") or preset  # until the run is stored: then run 3 (big)
    with (
        open_store(db, create=True) as store,
        _progress(config.generations, 0, label, log_format, quiet) as (reporter, listener),
        make_executor(executor_kind, workers, ray_address, warn=reporter.warn) as executor,
    ):
        for message in warnings:
            reporter.warn(message)
        started = time.perf_counter()
        info = commands.train(  # the run as its last commit left it (its name, if renamed)
            store,
            config,
            seed,
            executor,
            preset=preset,
            name=extra.get("name") if name is None else name,
            listener=listener,
            close_executor=True,
            began=reporter.for_run,
        )
    run_id = info.id
    seconds = time.perf_counter() - started
    reporter.summary(
        f"run {run_id} ({info.name}) finished in {seconds:.0f} s; next: "
        f"{evaluate_command(run_id, info.config)}",
        run_id=run_id,
        name=info.name,
        seconds=round(seconds, 1),
    )


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@click.option(
    "--force",
    is_flag=True,
    help="Resume a run held by a process on another host that you know is dead, before its "
    "heartbeat goes stale (a process on this host is checked, and never overridden).",
)
@with_executor_options
@with_progress_options
def resume(run_ref, db, force, workers, executor_kind, ray_address, log_format, quiet):
    """Continue RUN (id or name) from its last committed generation.

    A run that was interrupted (Ctrl-C) or whose process died (shown as STALE by `antmorph
    runs`) resumes to exactly the result it would have had. A run whose process was killed on
    this host resumes at once; one still running is refused, naming its process.
    """
    from antmorph.evolution import loop
    from antmorph.store import RunFinishedError, RunStatus

    with open_store(db) as store:
        info = store.get_run(_ref(run_ref))
        if info.status is RunStatus.FINISHED:  # before a progress display or a worker starts
            raise RunFinishedError(loop.finished_message(info))
        done = store.latest_checkpoint(info.id)
        start = 0 if done is None else done.generation + 1
        total = info.config["generations"]
        ended = []  # the run as its last commit left it (its name now, had it been renamed)
        with (
            _progress(total, start, info.name, log_format, quiet) as (reporter, listener),
            make_executor(executor_kind, workers, ray_address, warn=reporter.warn) as executor,
        ):
            reporter.for_run(info.id, info.name)
            loop.resume(
                store,
                info.id,
                executor,
                listener=listener,
                force=force,
                warn=reporter.warn,
                close_executor=True,
                ended=ended.append,
            )
    info = ended[0]
    reporter.summary(
        f"run {info.id} ({info.name}) finished; next: {evaluate_command(info.id, info.config)}",
        run_id=info.id,
        name=info.name,
    )


@click.command()
@click.argument("run_ref", metavar="[RUN]", required=False)
@click.option(
    "--from-merge",
    "event_id",
    type=Integer(1, 2**63 - 1),
    help="Merge event id (antmorph show RUN lists them); give no RUN.",
)
@click.option(
    "--from-generation",
    "generation",
    type=count(0),
    help="Continue RUN from the checkpoint it kept after this generation, numbered from 0 "
    "(`antmorph show RUN` lists the kept ones; after 600 generations is 599), before its "
    "first merge.",
)
@db_option
@click.option("--generations", type=count(), help="Total [default: the parent's].")
@click.option(
    "--merge-at",
    type=MERGE_AT,
    help="Further merges, counts of generations as for run --merge-at, e.g. 1200,1400 (after "
    "generations 1199 and 1399); `none` for none [default: none from a merge, the parent's "
    "from a generation].",
)
@branch_settings_option
@name_option("Run name [default: parent name and rule count, or parent name-afterG].")
@with_executor_options
@with_progress_options
def branch(
    run_ref,
    event_id,
    generation,
    db,
    generations,
    merge_at,
    settings,
    name,
    workers,
    executor_kind,
    ray_address,
    log_format,
    quiet,
):
    """Continue a run as its own run, with the parent's seed and settings but those --set
    changes: from a merge event's rule set (the paper's reduced models; --set optimizer=cma:
    CMA-ES from there), or RUN from a generation before its first merge (`antmorph branch abcd-s0
    --from-generation 599 --merge-at 600,800,1000,1200,1400` is Evolve & Merge, 600 generations
    sooner: docs/training.md)."""
    from antmorph.evolution import loop

    if (event_id is None) == (generation is None):
        raise click.UsageError("give --from-merge ID, or RUN and --from-generation G")
    if event_id is not None and run_ref is not None:
        raise click.UsageError("--from-merge names its run: give no RUN")
    if generation is not None and run_ref is None:
        raise click.UsageError("--from-generation G continues a RUN: give it")
    if generation is not None:
        _branch_from_generation(
            run_ref,
            generation,
            db,
            generations,
            merge_at,
            settings,
            name,
            workers,
            executor_kind,
            ray_address,
            log_format,
            quiet,
        )
        return
    with open_store(db) as store:
        point = store.get_merge_event(event_id)
        parent = store.get_run(point.event.run_id)
        total = generations or parent.config["generations"]
        label = f"branch {point.event.rules_after} rules"
        with (
            _progress(total, point.event.generation + 1, label, log_format, quiet) as (
                reporter,
                listener,
            ),
            make_executor(executor_kind, workers, ray_address, warn=reporter.warn) as executor,
        ):
            ended = []  # the run as its last commit left it (its name now)
            run_id = loop.branch(
                store,
                event_id,
                executor,
                generations=generations,
                merge_at=merge_at or (),
                settings=settings,
                name=name,
                listener=listener,
                close_executor=True,
                ended=ended.append,
                began=reporter.for_run,
            )
    reporter.summary(
        f"branch run {run_id} ({ended[0].name}) from merge event {event_id} finished; next: "
        f"{evaluate_command(run_id, ended[0].config)}",
        run_id=run_id,
        name=ended[0].name,
        merge_event=event_id,
    )


def _branch_from_generation(
    run_ref,
    generation,
    db,
    generations,
    merge_at,
    settings,
    name,
    workers,
    executor_kind,
    ray_address,
    log_format,
    quiet,
):
    """`branch RUN --from-generation G`: every refusal before a worker starts or a row is
    written (loop.continuation), then the branch."""
    from antmorph.evolution import loop

    with open_store(db) as store:
        plan = loop.continuation(
            store,
            _ref(run_ref),
            generation,
            generations=generations,
            merge_at=merge_at,
            settings=settings,
            name=name,
        )
        label = f"branch of {plan.parent.name} after {generation}"
        with (
            _progress(plan.config.generations, plan.start, label, log_format, quiet) as (
                reporter,
                listener,
            ),
            make_executor(executor_kind, workers, ray_address, warn=reporter.warn) as executor,
        ):
            for message in plan.warnings:
                reporter.warn(message)
            ended = []  # the run as its last commit left it (its name now)
            run_id = loop.branch_from_generation(
                store,
                plan,
                executor,
                listener=listener,
                close_executor=True,
                ended=ended.append,
                began=reporter.for_run,
            )
    reporter.summary(
        f"branch run {run_id} ({ended[0].name}) from generation {generation} of run "
        f"{plan.parent.id} ({plan.parent.name}) finished; next: "
        f"{evaluate_command(run_id, ended[0].config)}",
        run_id=run_id,
        name=ended[0].name,
        parent_run_id=plan.parent.id,
        generation=generation,
    )


@click.command()
@click.argument("run_refs", metavar="RUN...", nargs=-1)
@db_option
@protocol_option(
    None,
    "Evaluation protocol: paper (the default: standard + 30 novel bodies × 100 episodes × "
    "1,000 steps), quick (× 10 episodes), harsh (standard + 14 harsher bodies × 100 episodes "
    "× 1,000 steps; docs/bodies.md), harsh-quick (× 10), one stored before, or a NEW name for "
    "the protocol that --morphologies/--episodes/--episode-steps define.",
)
@click.option("--episodes", type=count(), help="Episodes per body [paper: 100].")
@click.option(
    "--morphologies",
    help="Comma list: standard, novel (all 30), harsh (the 14 harsher bodies), FL-0.35, "
    "FL-0.20, thigh-FL-0.30, mass-FL-2, gear-FL-0.5, lame-FL, or lengths 0.4/0.4/0.38/0.4 "
    "[paper: standard and all 30 novel bodies].",
)
@click.option("--episode-steps", type=count(), help="Steps per episode [paper: 1000].")
@click.option(
    "--generation",
    type=count(0),
    help="Score the ES mean of a kept checkpoint of this generation, numbered from 0 as every "
    "command prints it (`antmorph show RUN` lists the kept ones) [default: the last; a run "
    "still training needs it].",
)
@click.option(
    "--policy",
    metavar="FILE.npz|MODULE:FUNCTION",
    help="Score a policy from elsewhere instead of a RUN: a policy file (`antmorph export RUN "
    "--policy FILE.npz`) or a Python function observation -> action (MODULE importable from "
    "here). Stored as an external model, its own row in `antmorph report`.",
)
@click.option(
    "--baseline",
    "baselines",
    metavar="zero,random",
    help="Score the floors instead of a RUN: `zero` (every torque 0) and `random` (uniform "
    "torques from each episode's own stream), comma-separated; each its own row in Table 1, "
    "marked (baseline).",
)
@click.option(
    "--name",
    "policy_name",
    metavar="NAME",
    help="With --policy: the external model's name [default: the file's stem or the function's "
    "name]; its run is NAME-sSEED.",
)
@click.option(
    "--seed",
    "policy_seed",
    type=count(0),
    default=0,
    show_default=True,
    help="With --policy: play the episodes a run of this seed gets (one row pools the seeds).",
)
@json_option("Print the summary as JSON.")
@with_executor_options
@with_progress_options
def evaluate(
    run_refs,
    db,
    protocol,
    episodes,
    morphologies,
    episode_steps,
    generation,
    policy,
    baselines,
    policy_name,
    policy_seed,
    as_json,
    workers,
    executor_kind,
    ray_address,
    log_format,
    quiet,
):
    """Score each RUN's ES mean under an evaluation protocol; stored as it goes.

    The standard body is scored by the training reward, every other body by distance walked.
    Each chunk of episodes is committed when done: Ctrl-C (or a kill) keeps it, and running
    the same command again continues where it stopped. Episodes outside the paper's protocol
    (other bodies, fewer episodes, other lengths) are stored under their own protocol and
    shown apart by `antmorph report`, never mixed into Table 1's columns. A run still training
    is refused (its last checkpoint moves on): `--generation G` scores one it keeps for good.

    With --policy instead of RUN, a policy trained elsewhere plays the same episodes (bodies,
    episode seeds, lengths) in this process and is stored as an external model:
    `antmorph evaluate --policy ppo.npz --protocol quick`, or `--policy mymodule:act`.
    `--baseline zero,random` scores the floors a trained model is read against.
    """
    from antmorph.api import commands
    from antmorph.evolution.evaluation import resolve_protocol
    from antmorph.report.tables import evaluation_summary

    bodies = None if morphologies is None else parse_bodies(morphologies, "--morphologies")
    if baselines is not None:
        from antmorph.evolution.baselines import BASELINES, PREFIX

        names = [name.strip() for name in baselines.split(",")]
        unknown = [name for name in names if name not in BASELINES]
        if run_refs or policy is not None or generation is not None or policy_name is not None:
            raise click.UsageError("--baseline scores the built-in floors: give no RUN or --policy")
        if unknown or not names:
            raise click.BadParameter(
                f"unknown baseline {shown(','.join(unknown))}; choose from {', '.join(BASELINES)}",
                param_hint="--baseline",
            )
        asked = dict(name=protocol, bodies=bodies, episodes=episodes, max_steps=episode_steps)
        for name in dict.fromkeys(names):
            _evaluate_external(
                db, PREFIX + name, None, policy_seed, asked, as_json, log_format, quiet
            )
        return
    if policy is not None:
        if run_refs or generation is not None:
            raise click.UsageError("--policy scores a policy from elsewhere: give no RUN")
        asked = dict(name=protocol, bodies=bodies, episodes=episodes, max_steps=episode_steps)
        _evaluate_external(db, policy, policy_name, policy_seed, asked, as_json, log_format, quiet)
        return
    if not run_refs:
        raise click.UsageError("give a RUN to score (or --policy for a policy from elsewhere)")
    if policy_name is not None:
        raise click.UsageError("--name names a --policy's model; a RUN has its name")
    summaries = []
    with open_store(db) as store, make_executor(executor_kind, workers, ray_address) as executor:
        chosen = resolve_protocol(
            store, protocol, bodies=bodies, episodes=episodes, max_steps=episode_steps
        )
        for info in commands.runs_to_evaluate(store, [_ref(ref) for ref in run_refs], generation):
            with _episode_progress(f"evaluate {info.name}", log_format, quiet) as (
                progress,
                reporter,
            ):
                reporter.for_run(info.id, info.name, "evaluate")
                evaluated = commands.evaluate(
                    store,
                    info,
                    executor,
                    chosen,
                    generation=generation,
                    progress=progress,
                    warn=reporter.warn,
                )
            summaries.append(evaluated.summary())
            if not as_json:
                table = evaluation_summary(info.name, evaluated.result, evaluated.scores)
                Console(highlight=False).print(table)
    if as_json:
        click.echo(json.dumps(summaries, indent=1))


def _evaluate_external(db, policy, name, seed, protocol, as_json, log_format, quiet) -> None:
    """`evaluate --policy`: score a policy from elsewhere into the store, print its summary.

    The policy is loaded before any database is opened, and a database that does not exist yet
    is created only once the first chunk of episodes has played: a damaged file, a module that
    does not import, a policy that raises or returns NaN at once leave no file behind (and an
    existing database byte-identical)."""
    from antmorph.api.scoring import resolve_policy, score_policy
    from antmorph.evolution.evaluation import resolve_protocol
    from antmorph.report.tables import evaluation_summary, run_json

    resolved = resolve_policy(policy, name)
    with contextlib.ExitStack() as opened:
        if missing_database(db):
            existing, store = None, lambda: opened.enter_context(open_store(db, create=True))
        else:
            existing = store = opened.enter_context(open_store(db, create=True))
        chosen = resolve_protocol(existing, **protocol)
        with _episode_progress(f"evaluate {policy}", log_format, quiet) as (progress, reporter):
            score = score_policy(
                store,
                resolved,
                chosen,
                seed=seed,
                progress=progress,
                began=lambda run_id, name: reporter.for_run(run_id, name, "evaluate"),
            )
    assert score.result is not None and score.scores is not None  # score_policy stores both
    if as_json:
        summary = run_json(score.scores) | {"protocol": chosen.name, "added": score.added}
        click.echo(json.dumps([summary | {"external": True}], indent=1))
    else:
        table = evaluation_summary(score.run_name, score.result, score.scores)
        Console(highlight=False).print(table)


EVALUATE_FIELDS = (Field("rate", "episodes/s", "{:.1f}", suffix=True),)


@contextlib.contextmanager
def _episode_progress(label: str, log_format: str, quiet: bool):
    """Episodes stored / needed, episodes/s and ETA after every commit: a bar on a terminal,
    a line at most every 10 s in a log (the last always), or JSON lines."""
    with progress_reporter(
        0,
        0,
        label,
        fields=EVALUATE_FIELDS,
        unit="episode",
        log_format=log_format,
        quiet=quiet,
        every_s=10.0,
    ) as reporter:
        first: list[tuple[float, int]] = []

        def update(done: int, total: int) -> None:
            now = time.perf_counter()
            first.append((now, done))
            t0, d0 = first[0]
            rate = (done - d0) / (now - t0) if now > t0 and done > d0 else None
            if not first[1:]:  # what was stored before this call is not this call's speed
                reporter.start = done
            reporter.update(done, total=total, rate=rate)

        yield update, reporter


_ref = run_ref  # a run as typed: ASCII digits are an id, anything else a name
