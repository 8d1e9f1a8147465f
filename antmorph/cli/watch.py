"""`runs --watch` and `study show --watch`: a listing redrawn in place until the user leaves.

For people who stay in the terminal while a run or a study trains (``antmorph dashboard`` is
the browser's view). Every refresh is a fresh read of the database, as the command without
``--watch`` makes (read-only: a watcher never writes). How it shows:

- stdout a terminal: the listing drawn in place (``rich.live``) under a line saying when it
  was read and how to leave (on top, as watch(1) has it: a listing taller than the terminal
  loses its last lines, never that one);
- stdin a terminal too: ``q`` leaves at once (stdin in cbreak mode, restored on the way out);
  Ctrl-C and SIGTERM leave as well, whatever stdin is;
- stdout not a terminal (``> file``, a pipe): the listing printed again every ``--interval``,
  under a timestamped line, until Ctrl-C or SIGTERM: a log of it.

Leaving, by any of these, is the end of the command, not an error: exit status 0, nothing
more printed.
"""

from __future__ import annotations

import contextlib
import os
import select
import sys
import time
from collections.abc import Callable, Iterator

import click
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.text import Text

from antmorph.cli.options import Number, is_terminal

View = Callable[[int, int], list[RenderableType]]
"""What a watch redraws: the listing for a terminal of (width, height) columns and lines."""


INTERVAL_S = 2.0


def watch_options(function):
    """``--watch`` and ``--interval SECONDS`` of a listing command (``interval``: None where
    not given; :func:`watch` takes it so, and refuses it without ``--watch``)."""
    function = click.option(
        "--interval",
        type=Number(0.2, 3600),
        metavar="SECONDS",
        help=f"With --watch: read the database again this often [default: {INTERVAL_S:g}].",
    )(function)
    return click.option(
        "--watch",
        is_flag=True,
        help="Redraw in place as it changes until q (or Ctrl-C); to a file or a pipe, print it "
        "again every --interval.",
    )(function)


def watch(view: View, interval: float | None, *, console: Console | None = None) -> None:
    """Show ``view`` again every ``interval`` seconds until the user leaves (see the module)."""
    interval = INTERVAL_S if interval is None else interval
    console = console or Console(highlight=False)
    try:
        if console.is_terminal:
            _live(console, view, interval)
        else:
            _log(console, view, interval)
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (antmorph.cli.signals): the way out
        return


def refuse_interval(interval: float | None, watching: bool) -> None:
    """``--interval`` without ``--watch`` would be ignored: refused instead."""
    if interval is not None and not watching:
        raise click.UsageError("--interval is how often --watch reads again: give --watch too")


def _live(console: Console, view: View, interval: float) -> None:
    with (
        _keys() as pressed,
        Live(console=console, auto_refresh=False, vertical_overflow="crop") as live,
    ):
        leave = "q or Ctrl-C leaves" if pressed is not None else "Ctrl-C leaves"
        while True:
            width, height = console.size
            when = time.strftime("%H:%M:%S")
            head = Text(f"read {when}, every {interval:g} s; {leave}", style="dim")
            live.update(Group(head, *view(width, max(3, height - 1))), refresh=True)
            if _wait(pressed, interval):
                return


def _log(console: Console, view: View, interval: float) -> None:
    while True:
        parts = view(console.width, 10**6)  # read first: an error is the one line it prints
        console.print(Text(f"-- {time.strftime('%Y-%m-%d %H:%M:%S')}", style="dim"))
        for part in parts:
            console.print(part, soft_wrap=True)
        console.file.flush()
        time.sleep(interval)


def _wait(pressed: Callable[[float], bytes] | None, interval: float) -> bool:
    """Wait ``interval`` seconds, or until ``q`` is pressed (True: leave)."""
    if pressed is None:
        time.sleep(interval)
        return False
    deadline = time.monotonic() + interval
    while (left := deadline - time.monotonic()) > 0:
        if b"q" in pressed(left).lower():
            return True
    return False


@contextlib.contextmanager
def _keys() -> Iterator[Callable[[float], bytes] | None]:
    """Where stdin is a terminal: a function that waits up to N seconds for keys and returns
    them, stdin in cbreak mode meanwhile (no echo, keys as typed; Ctrl-C still a signal) and
    restored after, however the watch ends. None where stdin is not a terminal."""
    stream = sys.stdin
    if not is_terminal(stream):
        yield None
        return
    import termios
    import tty

    fd = stream.fileno()
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)

    def pressed(timeout: float) -> bytes:
        ready, _, _ = select.select([fd], [], [], timeout)
        keys = os.read(fd, 64) if ready else b""
        if ready and not keys:  # the terminal hung up: no key will come, wait out the time
            time.sleep(timeout)
        return keys

    try:
        yield pressed
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
