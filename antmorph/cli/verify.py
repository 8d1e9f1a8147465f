"""`antmorph verify`: replay stored generations, merges and episodes on this install.

One line per check on stdout, then the provenance of every session that wrote the run against
this install, then a verdict; `--json` prints the same as one object. Exit status 0 when every
check replays, 1 when one differs (the last line, and the JSON's ``verdict``, say ``DIFFERS``),
and 1 with one ``error:`` line for a mistake (an unknown run). Nothing is written to the database.
"""

from __future__ import annotations

import time

import click
from rich.console import Console
from rich.text import Text

from antmorph.cli.options import (
    count,
    db_option,
    echo_json,
    json_option,
    make_executor,
    open_store,
    read_only,
    with_executor_options,
    with_progress_options,
)
from antmorph.cli.progress import progress_reporter
from antmorph.text import run_ref

DEFAULT_GENERATIONS = 3  # antmorph.verify's defaults, here so that --help needs no heavy import
DEFAULT_EPISODES = 5


@click.command()
@click.argument("run_refs", metavar="RUN...", nargs=-1, required=True)
@db_option
@click.option(
    "--generations",
    "generation_count",
    type=count(0),
    default=DEFAULT_GENERATIONS,
    show_default=True,
    help="Training generations to replay per run, spread over the run (each from the kept "
    "checkpoint before it), and the last generation besides, from the last state kept before "
    "it (0: none). Every merge is replayed.",
)
@click.option(
    "--episodes",
    "episode_count",
    type=count(0),
    default=DEFAULT_EPISODES,
    show_default=True,
    help="Stored evaluation episodes to replay per run, spread across bodies (0: none).",
)
@json_option("Print the checks and verdict as JSON.")
@click.option(
    "--force-port-version",
    type=count(),
    default=None,
    hidden=True,
    help="Replay on this port version instead of the run's (docs/reproducibility.md).",
)
@click.option(
    "--force-training-protocol",
    default=None,
    hidden=True,
    help="Replay training under this protocol instead of the run's (docs/reproducibility.md).",
)
@with_executor_options
@with_progress_options
@click.pass_context
def verify(
    ctx,
    run_refs,
    db,
    generation_count,
    episode_count,
    as_json,
    force_port_version,
    force_training_protocol,
    workers,
    executor_kind,
    ray_address,
    log_format,
    quiet,
):
    """Replay what RUN... stored on this install and compare it bit for bit.

    Training generations (from the kept checkpoint before each: every fitness, the env-step
    total, σ and lr, the ES state after it when kept), the last generation always, every merge
    (K-Means on the stored rule table) and a sample of stored evaluation episodes (score, steps,
    reward terms); every generation's stored mean, max, min and std against its fitness. Then the
    versions each session of the run (start, resumes) recorded against this install's: what
    differs is the likely cause of a DIFFERS. Exit status 1 when anything differs. Reads only.
    """
    from antmorph.verify import Overrides, plan_run

    overrides = Overrides(force_port_version, force_training_protocol)
    with open_store(read_only(db)) as store, store.reading():
        ids = list(dict.fromkeys(store.get_run(_ref(ref)).id for ref in run_refs))
        plans = [
            plan_run(
                store,
                run_id,
                generations=generation_count,
                episodes=episode_count,
                overrides=overrides,
            )
            for run_id in ids
        ]
    results = []
    with make_executor(executor_kind, workers, ray_address) as executor:
        for plan in plans:
            results.append(_replay(plan, executor, log_format, quiet))
            if not as_json:
                _print_run(results[-1])
    differs = any(result.differs for result in results)
    if as_json:
        echo_json(_json(results))
    else:
        _console().print(Text(_verdict(results)))
    if differs:
        ctx.exit(1)


def _replay(plan, executor, log_format: str, quiet: bool):
    from antmorph.verify import replay

    label = f"verify {plan.run.name}"
    with progress_reporter(
        plan.size, 0, label, unit="check", log_format=log_format, quiet=quiet
    ) as reporter:
        return replay(plan, executor, progress=lambda done, _total, _next: reporter.update(done))


def _console() -> Console:
    return Console(highlight=False, soft_wrap=True)


def _print_run(result) -> None:
    """The run's checks, the provenance of each session against this install, its verdict."""
    out = _console()
    run = result.run
    forced = f"; {', '.join(result.forced)}" if result.forced else ""
    out.print(Text(f"run {run.id} ({run.name}), seed {run.seed}{forced}"))
    for check in result.checks:
        out.print(Text(check.describe()))
    for line in _provenance_lines(result):
        out.print(Text(line))


def _provenance_lines(result) -> list[str]:
    """Each session with what it ran on, then what this install has otherwise."""
    from antmorph.verify import Environment

    lines = []
    for session in result.sessions:
        where = [] if session.generation is None else [f"from generation {session.generation}"]
        if session.at is not None:
            where.append(time.strftime("%Y-%m-%d %H:%M", time.localtime(session.at)))
        label = f"{_SESSION_WORDS.get(session.kind, session.kind)}"
        environment = Environment.of(session.provenance).describe()
        lines.append(_row("provenance", label, f"{environment} ({', '.join(where)})"))
    lines.append(_row("provenance", "this install", result.here.describe()))
    found = [(session, diffs) for session, diffs in result.session_differences() if diffs]
    if not found:
        unrecorded = (
            sorted(
                set.intersection(
                    *(set(Environment.of(s.provenance).unrecorded()) for s in result.sessions)
                )
            )
            if result.sessions
            else []
        )
        tail = f" (not recorded, so not compared: {', '.join(unrecorded)})" if unrecorded else ""
        lines.append(_row("provenance", "", f"this install has what every session recorded{tail}"))
    for session, diffs in found:
        changes = "; ".join(f"{what} {recorded} → {here}" for what, recorded, here in diffs)
        lines.append(_row("provenance", f"differs from {session.kind}", changes))
    return lines


def _row(kind: str, label: str, text: str) -> str:
    """The columns every line of the report shares (antmorph.verify.Check.describe's)."""
    return f"{kind:<11} {label:<22} {text}"


_SESSION_WORDS = {"start": "made with", "resume": "resumed under", "branch": "branched under"}


def _verdict(results) -> str:
    """The last line: ``verdict: ok`` or ``verdict: DIFFERS``, and where."""
    checks = [(result.run, check) for result in results for check in result.checks]
    replayed = [(run, check) for run, check in checks if check.status != "skipped"]
    bad = [(run, check) for run, check in replayed if check.status == "DIFFERS"]
    runs = f"{len(results)} run{'s' if len(results) != 1 else ''}"
    skipped = len(checks) - len(replayed)
    tail = f" ({skipped} skipped)" if skipped else ""
    if not replayed:
        return f"verdict: ok: {runs} with nothing stored that can be replayed{tail}"
    if not bad:
        return (
            f"verdict: ok: {len(replayed)} checks of {runs} replay bit for bit on this "
            f"install{tail}"
        )
    where = ", ".join(
        f"run {run.id} {check.kind} {check.label} ({check.differences[0].what})"
        for run, check in bad[:3]
    ) + (", …" if len(bad) > 3 else "")
    return (
        f"verdict: DIFFERS: {len(bad)} of {len(replayed)} checks of {runs} do not replay on this "
        f"install{tail}: {where}"
    )


def _json(results) -> dict:
    return {
        "verdict": "differs" if any(result.differs for result in results) else "ok",
        "runs": [result.to_json() for result in results],
    }


_ref = run_ref  # a run as typed: ASCII digits are an id, anything else a name
