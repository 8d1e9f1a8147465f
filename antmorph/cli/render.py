"""Commands that show the ant: render (video, GIF, PNG frames; headless) and view (a window)."""

from __future__ import annotations

import re
import time

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from antmorph.cli.options import db_option, open_store, parse_bodies

console = Console(stderr=True)

_policy_options = [
    click.option(
        "--morphology", "morphologies", default="standard", show_default=True,
        help="Comma list of bodies, shown side by side: standard, novel (all 30), FL-0.35, "
        "or lengths 0.4/0.4/0.38/0.4.",
    ),
    click.option(
        "--generation", type=click.IntRange(min=0),
        help="A kept checkpoint's generation [default: the last, as evaluate uses].",
    ),
    click.option(
        "--episode", "--seed", "episode", type=click.IntRange(min=0), default=0,
        show_default=True,
        help="Evaluation episode index: the episode evaluate scores as this index on each "
        "body (its seed comes from the run's seed, the body and the index).",
    ),
    click.option(
        "--steps", type=click.IntRange(min=1), help="Episode length [default: the run's].",
    ),
]  # fmt: skip


def _with_policy_options(command):
    for option in reversed(_policy_options):
        command = option(command)
    return command


def _ref(text: str) -> int | str:
    return int(text) if text.isdigit() else text


def _size(_ctx, _param, value: str) -> tuple[int, int]:
    match = re.fullmatch(r"\s*(\d+)\s*[x×]\s*(\d+)\s*", value)
    if match is None:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 640x480, got {value!r}")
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
    "--size", default="640x480", show_default=True, callback=_size, help="Size of each body's tile."
)
@click.option(
    "--every",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Draw every N-th control step (2: ~30 frames per simulated second).",
)
@click.option("--fps", type=click.IntRange(min=1), help="[default: real time, 1 / (0.0165 s x N)]")
@click.option(
    "--camera",
    type=click.Choice(["track", "fixed"]),
    default="track",
    show_default=True,
    help="track: follow the ant from the side; fixed: a still camera on the whole path.",
)
@click.option("--shadows", is_flag=True, help="Draw shadows (about 6x slower in software GL).")
def render(run_ref, db, morphologies, generation, episode, steps, output, size, every, fps,
           camera, shadows):  # fmt: skip
    """Film one episode of RUN's ES mean, offscreen (no display or GPU needed).

    The episode is the one `antmorph evaluate` scores for that body and episode index, run by
    the same code: the scores printed at the end are evaluate's.
    """
    from antmorph.render import load_policy, record, render_video

    bodies = parse_bodies(morphologies, "--morphology")
    with open_store(db) as store:
        policy = load_policy(store, _ref(run_ref), generation, steps)
    path = output or f"{re.sub(r'[^A-Za-z0-9_.+-]+', '_', policy.run_name)}.mp4"
    started = time.perf_counter()
    with console.status(f"simulating {len(bodies)} episode(s) of {policy.run_name}"):
        recordings = [record(policy, body, episode) for body in bodies]
    columns = (
        TextColumn("[bold]rendering"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, transient=True) as progress:
        task = progress.add_task("frames", total=None)
        written = render_video(
            recordings, path, size=size, every=every, fps=fps, camera=camera, shadows=shadows,
            progress=lambda done, total: progress.update(task, completed=done, total=total),
        )  # fmt: skip
    for r in recordings:
        what = "all reward terms" if r.task == "walk" else "progress only"
        click.echo(
            f"{r.morphology.name}: score {r.outcome.fitness:.4f} ({r.task}: {what}), "
            f"distance {round(float(r.distance[-1]), 2) + 0.0:+.2f} m, {r.outcome.steps} steps "
            f"(generation {policy.generation}, evaluation episode {r.episode})"
        )
    click.echo(f"wrote {written} in {time.perf_counter() - started:.1f} s")


@click.command()
@click.argument("run_ref", metavar="RUN")
@db_option
@_with_policy_options
def view(run_ref, db, morphologies, generation, episode, steps):
    """Watch RUN's ES mean walk in MuJoCo's viewer, in real time (needs a display).

    Keys: space pauses, backspace restarts, N switches to the next body of --morphology.
    """
    from antmorph.render import load_policy, record
    from antmorph.render.viewer import check_display
    from antmorph.render.viewer import view as open_viewer

    check_display()
    bodies = parse_bodies(morphologies, "--morphology")
    with open_store(db) as store:
        policy = load_policy(store, _ref(run_ref), generation, steps)
    open_viewer(bodies, lambda body: record(policy, body, episode))
