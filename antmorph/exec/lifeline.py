"""Pool workers die with their master from the moment they exist.

The pool's forkserver imports this module before it forks anything (``antmorph.exec.pool``
names it in the forkserver's preload list), and two things follow.

- Every process the forkserver forks asks the kernel, first thing after the fork (before it
  imports or unpickles anything, which takes a second or two), for SIGKILL when its parent, the
  forkserver, dies (``PR_SET_PDEATHSIG``). It then checks that its parent is still the process
  it was forked by: a parent that died before the request took effect sends no signal (the
  classic race), and a worker that finds itself orphaned exits at once.
- The forkserver exits the moment its master does (a thread waits on a pidfd of the master).
  multiprocessing's forkserver would wait until every worker had gone too, since each worker
  holds a copy of the pipe whose end tells it that its clients are gone; the workers' own
  checks (the master's pipe, the master's pid) come only once they have started, or finished
  the chunk in hand.
- A child whose master closes the pipe before sending it the process to run (Ctrl-C reached the
  master while it was starting a worker) exits without a word. multiprocessing's forkserver child
  would print an ``EOFError: Ran out of input`` traceback under the master's one-line message.

It lives outside ``antmorph.exec``, whose import is heavy, and does nothing in any other
process: in the master the request would reach every subprocess started with a ``preexec_fn``.
Linux only; elsewhere (and for a forkserver started without this module) the worker's own check
in ``antmorph.exec.pool`` is what remains.
"""

from __future__ import annotations

import ctypes
import os
import select
import signal
import sys
import threading
import time
from types import FrameType

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _load_prctl():
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_prctl = _load_prctl()


def request_parent_death_signal() -> bool:
    """Ask for SIGKILL when this process's parent dies; whether the kernel took the request."""
    return _prctl is not None and _prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0


def _note_parent() -> None:
    """In the forkserver, just before each fork."""
    global _parent
    _parent = os.getpid()


def _follow_parent() -> None:
    """In each child of the forkserver, right after the fork."""
    if request_parent_death_signal() and os.getppid() != _parent:
        os._exit(0)  # the forkserver (so the master) died before the request: nobody to serve
    sys.excepthook = _quiet_when_abandoned


def _quiet_when_abandoned(kind, value, traceback) -> None:
    """The forkserver's child hands to ``sys.excepthook`` only what escapes before the process
    runs (the process object's own errors are printed by multiprocessing's bootstrap). An
    ``EOFError`` there means that the master closed the pipe without sending anything: it
    abandoned this start, and there is nothing to report. Anything else is printed as before."""
    if not issubclass(kind, EOFError):
        sys.__excepthook__(kind, value, traceback)


def _imported_by_a_forkserver() -> bool:
    """Whether multiprocessing's forkserver is importing this module as one of its preloads."""
    from multiprocessing import forkserver

    frame: FrameType | None = sys._getframe()
    while frame is not None:
        if frame.f_code is forkserver.main.__code__:
            return True
        frame = frame.f_back
    return False


def _exit_with_master() -> None:
    """In the forkserver: exit as soon as the master (its parent) has; its children follow,
    by their parent-death signal."""
    master = os.getppid()
    try:
        watched = os.pidfd_open(master)
    except (AttributeError, OSError):  # no pidfd (Linux before 5.3): look twice a second
        while os.getppid() == master:
            time.sleep(_POLL_S)
    else:
        select.select([watched], [], [])  # readable once the master has exited
    os._exit(0)


_POLL_S = 0.5
_parent = os.getpid()
if _imported_by_a_forkserver():
    os.register_at_fork(before=_note_parent, after_in_child=_follow_parent)
    threading.Thread(target=_exit_with_master, daemon=True, name="exit-with-master").start()
