"""Ctrl-C and SIGTERM, one way: SIGTERM (what ``kill``, ``systemctl stop`` and a cluster
scheduler's end of a job send) is raised as Ctrl-C is, a ``KeyboardInterrupt`` in the main thread,
so that every command stops as Ctrl-C stops it (the chunk or generation in flight finished or
dropped, a run INTERRUPTED and resumable, one ``interrupted:`` line); only the exit status says
which it was: 128 + the signal, as a shell reports a process that the signal ended.

A signal's handler runs in the main thread between two bytecodes of whatever Python code runs
there, and that can be a finalizer (``__del__``, a weakref callback such as
``WeakValueDictionary``'s). Python cannot raise out of one: it prints "Exception ignored in …"
and goes on, so the interrupt was lost and the command carried on to its end (seen once in a
full test run: `evaluate` under SIGTERM stored all its episodes and exited 0). So while the
command line runs, ``sys.unraisablehook`` keeps such a swallowed ``KeyboardInterrupt`` as
pending, without the lines, and the next :func:`safe_point` (every progress update, in the main
thread: after each committed generation or chunk of episodes) raises it where it can stop the
command the usual way."""

from __future__ import annotations

import signal
import sys
import threading

INTERRUPTED = 128 + signal.SIGINT
"""130: the exit status after Ctrl-C, every command alike."""

TERMINATED = 128 + signal.SIGTERM
"""143: the exit status after SIGTERM."""

_stopped_by = {"signal": signal.SIGINT}
"""The signal the command was stopped by, for its exit status."""


def terminated(_signum, _frame) -> None:
    """The SIGTERM handler of the command line: Ctrl-C's ``KeyboardInterrupt``, remembered as
    SIGTERM's."""
    _stopped_by["signal"] = signal.SIGTERM
    raise KeyboardInterrupt


def interrupted_status() -> int:
    """The exit status of a command stopped by a signal: 130 after Ctrl-C, 143 after SIGTERM."""
    return TERMINATED if _stopped_by["signal"] == signal.SIGTERM else INTERRUPTED


_swallowed = {"pending": False}
"""Whether a finalizer swallowed the ``KeyboardInterrupt`` of a Ctrl-C or SIGTERM."""


def unraisable(hook) -> None:
    """``sys.unraisablehook`` of the command line: a ``KeyboardInterrupt`` a finalizer could not
    raise is kept for the next :func:`safe_point`; anything else is shown as Python shows it."""
    if hook.exc_type is not None and issubclass(hook.exc_type, KeyboardInterrupt):
        _swallowed["pending"] = True
        return
    sys.__unraisablehook__(hook)


def safe_point() -> None:
    """Raise the ``KeyboardInterrupt`` a finalizer swallowed, if one did: called where a command
    can stop (its progress updates), in the main thread only."""
    if _swallowed["pending"] and threading.current_thread() is threading.main_thread():
        _swallowed["pending"] = False
        raise KeyboardInterrupt
