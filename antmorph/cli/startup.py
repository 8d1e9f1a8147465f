"""Ctrl-C (or SIGTERM) while the command line loads: one line and exit status 130 (143), never a
traceback.

Loading takes about a second (click, rich, numpy, numba, MuJoCo), and a ``KeyboardInterrupt``
raised in that second surfaces from deep inside an import, or worse, inside a C extension's
initialisation, which reports it as ``ImportError: initialization failed``. So while the command
line loads, SIGINT ends the process at once with the line below: nothing has been read or
stored yet, so there is nothing to clean up. SIGTERM does the same, as it does Ctrl-C's work at
any later moment. The caller restores the previous handlers once the command line is loaded; from
then on the command itself turns Ctrl-C and SIGTERM into its own ``interrupted:`` line
(:class:`antmorph.cli.main.AntmorphGroup`).

Only Python's own start-up, before antmorph's first line runs, is outside this: a Ctrl-C in those
few milliseconds ends the process by SIGINT, as for any Python program.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

LINE = b"interrupted during start-up: nothing was read or stored\n"


def _end(signum, _frame) -> None:
    """128 + the signal, as every command exits after Ctrl-C (130) or SIGTERM (143)."""
    os.write(2, LINE)
    os._exit(128 + signum)


@contextlib.contextmanager
def loading() -> Iterator[None]:
    """Ctrl-C or SIGTERM inside the block ends the process with one line (main thread only:
    elsewhere signal handlers cannot be set, and the main thread's own handling applies)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {number: signal.signal(number, _end) for number in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
