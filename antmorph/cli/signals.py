"""Ctrl-C and SIGTERM, one way: SIGTERM (what ``kill``, ``systemctl stop`` and a cluster
scheduler's end of a job send) is raised as Ctrl-C is, a ``KeyboardInterrupt`` in the main thread,
so that every command stops as Ctrl-C stops it (the chunk or generation in flight finished or
dropped, a run INTERRUPTED and resumable, one ``interrupted:`` line); only the exit status says
which it was: 128 + the signal, as a shell reports a process that the signal ended.

A signal that lands in a finalizer is not lost: :mod:`antmorph.interrupts` keeps it for the next
place the command can stop."""

from __future__ import annotations

import signal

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
