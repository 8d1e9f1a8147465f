"""Commands that show the ant: render (video, GIF, PNG frames; headless) and view (a window)."""

from __future__ import annotations

import re
import time

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from antmorph.cli.options import Integer, count, db_option, open_store, parse_bodies
from antmorph.errors import ConfigError
from antmorph.text import plural, run_ref, shown

MAX_TILE = 8192
"""Widest or tallest tile --size takes (an 8K frame per body)."""

console = Console(stderr=True)

_policy_options = [
    click.option(
        "--morphology",
        "morphologies",
        default="standard",
        show_default=True,
        help="Comma list of bodies, shown side by side: standard, novel (all 30), harsh (the "
        "14 harsher bodies), FL-0.35, thigh-FL-0.30, lame-FL, ..., or lengths 0.4/0.4/0.38/0.4.",
    ),
    click.option(
        "--generation",
        type=Integer(0, 2**63 - 1),
        help="A kept checkpoint's generation, numbered from 0 as every command prints it "
        "(`antmorph show RUN` lists the kept ones) [default: the last, as evaluate uses].",
    ),
    click.option(
        "--episode",
        "--seed",
        "episode",
        type=Integer(0, 2**63 - 1),
        default=0,
        show_default=True,
        help="Evaluation episode index: the episode evaluate scores as this index on each "
        "body (its seed comes from the run's seed, the body and the index).",
    ),
    click.option(
        "--protocol",
        default="paper",
        show_default=True,
        help="Evaluation protocol whose episode is played (its length; paper, quick, harsh "
        "and harsh-quick: 1,000 steps), so that the score is the one `evaluate --protocol` "
        "stores.",
    ),
    click.option(
        "--steps",
        type=count(),
        help="Episode length, like evaluate --episode-steps [default: the protocol's].",
    ),
]


def _with_policy_options(command):
    for option in reversed(_policy_options):
        command = option(command)
    return command


_ref = run_ref  # a run as typed: ASCII digits are an id, anything else a name


def _size(_ctx, _param, value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    match = re.fullmatch(r"\s*([0-9]+)\s*[x×]\s*([0-9]+)\s*", value)  # ASCII digits, not \d
    if match is None or not all(1 <= int(side) <= MAX_TILE for side in match.groups()):
        raise click.BadParameter(
            f"expected WIDTHxHEIGHT such as 640x480, each 1 … {MAX_TILE:,}, got {shown(value)}"
        )
    return int(match[1]), int(match[2])


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@_with_policy_options
@click.option(
    "-o",
    "--output",
    metavar="PATH",
    help="walk.mp4, walk.gif, or a folder for PNG frames [default: RUN.mp4].",
)
@click.option(
    "--size",
    default=None,
    callback=_size,
    help="Size of each body's tile [default: 640x480; 320x240 for a .gif].",
)
@click.option(
    "--every",
    type=count(),
    default=None,
    help="Draw every N-th control step (2: ~30 frames per simulated second) [default: 2; 4 "
    "for a .gif].",
)
@click.option("--fps", type=Integer(1, 1000), help="[default: real time, 1 / (0.0165 s x N)]")
@click.option(
    "--camera",
    type=click.Choice(["track", "fixed"]),
    default="track",
    show_default=True,
    help="track: follow the ant from the side; fixed: a still camera on the whole path.",
)
@click.option("--shadows", is_flag=True, help="Draw shadows (about 6x slower in software GL).")
def render(
    run_ref,
    db,
    morphologies,
    generation,
    episode,
    protocol,
    steps,
    output,
    size,
    every,
    fps,
    camera,
    shadows,
):
    """Film one episode of RUN's ES mean, offscreen (no display or GPU needed).

    The episode is the one `antmorph evaluate --protocol` scores for that body and episode
    index, run by the same code: the scores printed at the end are evaluate's (and where
    evaluate has stored that episode, its stored score is named beside).
    """
    from antmorph.render import record, render_video
    from antmorph.render.recording import stored_score

    bodies = parse_bodies(morphologies, "--morphology")
    with open_store(db) as store, store.reading():
        policy, protocol_name = _policy(store, run_ref, generation, protocol, steps)
        batches = store.evaluations(store.get_run(_ref(run_ref)).id)
    path = output or f"{re.sub(r'[^A-Za-z0-9_.+-]+', '_', policy.run_name)}.mp4"
    started = time.perf_counter()
    with console.status(f"simulating {plural(len(bodies), 'episode')} of {policy.run_name}"):
        recordings = [record(policy, body, episode) for body in bodies]
    columns = (
        TextColumn("[bold]rendering"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    )
    frames = [0]
    with Progress(*columns, console=console, transient=True) as progress:
        task = progress.add_task("frames", total=None)

        def advance(done: int, total: int) -> None:
            frames[0] = done
            progress.update(task, completed=done, total=total)

        written = render_video(
            recordings,
            path,
            size=size,
            every=every,
            fps=fps,
            camera=camera,
            shadows=shadows,
            progress=advance,
        )
    for r in recordings:
        click.echo(_score_line(r, policy, protocol_name, stored_score(batches, policy, r)))
    seconds = time.perf_counter() - started
    click.echo(f"wrote {written} ({_written(written, frames[0])}) in {seconds:.1f} s")
    if written.suffix.lower() == ".gif" and _bytes(written) > BIG_GIF:
        mp4 = written.with_suffix(".mp4")
        click.echo(f"note: an .mp4 of the same frames is several times smaller: -o {mp4}")


BIG_GIF = 10_000_000
"""A GIF above this many bytes gets a line that names the smaller MP4."""


def _bytes(path) -> int:
    """A file's size, or a folder's files' together."""
    if path.is_dir():
        return sum(f.stat().st_size for f in path.iterdir() if f.is_file())
    return path.stat().st_size


def _written(path, frames: int) -> str:
    """What was written, as a reader weighs it: its size in kB or MB and its frames."""
    size = _bytes(path)
    shown = f"{size / 1e6:,.1f} MB" if size >= 1e6 else f"{size / 1e3:,.0f} kB"
    return f"{shown}, {plural(frames, 'frame')}"


def _policy(store, run_ref: str, generation, protocol: str, steps):
    """The stored policy, playing the protocol's episode length unless ``--steps`` says
    otherwise; and the protocol named in the score line (none for another length)."""
    from antmorph.evolution.checkpoints import stored_policy
    from antmorph.evolution.evaluation import BUILTIN_PROTOCOLS, resolve_protocol, stored_protocols

    known = sorted({*BUILTIN_PROTOCOLS, *(p.name for p in stored_protocols(store))})
    if protocol not in known:
        raise ConfigError(
            f"unknown evaluation protocol {protocol!r}; known: {', '.join(known)} "
            "(--steps N plays an episode of another length)"
        )
    chosen = resolve_protocol(store, protocol)
    policy = stored_policy(store, _ref(run_ref), generation, steps or chosen.max_steps)
    return policy, chosen.name if policy.max_steps == chosen.max_steps else None


SCORE_DIGITS = 2
"""Decimals of a printed score (the report's tables show one; the last frame four)."""


def _score_line(recording, policy, protocol: str | None, stored: float | None) -> str:
    """The score to SCORE_DIGITS decimals, what it sums, and which stored evaluation it is:
    whether evaluate stored this very float (compared exactly, not as printed), and where it
    stored another, that one (both exactly where the rounding would show them alike)."""
    r = recording
    what = "all reward terms" if r.task == "walk" else "progress only"
    of = f" of protocol {protocol}" if protocol else ""
    score = _score(r.outcome.fitness)
    if stored is None:
        check = ""
    elif stored == r.outcome.fitness:
        check = "; evaluate stored the same score"
    elif _score(stored) == score:
        check = f"; evaluate stored {stored!r}, this episode scored {r.outcome.fitness!r}"
    else:
        check = f"; evaluate stored {_score(stored)}"
    return (
        f"{r.morphology.name}: score {score} ({r.task}: {what}), "
        f"distance {round(float(r.distance[-1]), 2) + 0.0:+.2f} m, {r.outcome.steps} of "
        f"{r.max_steps} steps (generation {policy.generation}, evaluation episode "
        f"{r.episode}{of}{check})"
    )


def _score(value: float) -> str:
    """``1,234.57``; a zero without its sign (a standing ant scores 0.00, not -0.00)."""
    return f"{round(float(value), SCORE_DIGITS) + 0.0:,.{SCORE_DIGITS}f}"


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@_with_policy_options
def view(run_ref, db, morphologies, generation, episode, protocol, steps):
    """Watch RUN's ES mean walk in MuJoCo's viewer, in real time (needs a display).

    Keys: space pauses, backspace restarts, N switches to the next body of --morphology.
    """
    from antmorph.render import record
    from antmorph.render.viewer import check_display
    from antmorph.render.viewer import view as open_viewer

    check_display()
    bodies = parse_bodies(morphologies, "--morphology")
    with open_store(db) as store, store.reading():
        policy, _ = _policy(store, run_ref, generation, protocol, steps)
    open_viewer(bodies, lambda body: record(policy, body, episode))
