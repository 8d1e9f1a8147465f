"""A Ctrl-C that a finalizer swallowed, kept until a place where the command can stop
(standard library only).

A signal's handler runs in the main thread between two bytecodes of whatever Python code runs
there, and that can be a finalizer (``__del__``, a weakref callback such as
``WeakValueDictionary``'s). Python cannot raise out of one: it prints "Exception ignored in …"
and goes on, so the interrupt was lost and the command carried on to its end (seen once in a
full test run: `evaluate` under SIGTERM stored all its episodes and exited 0). So while the
command line runs, :func:`unraisable` is ``sys.unraisablehook``: it keeps such a swallowed
``KeyboardInterrupt`` as pending, without the lines, and the next :func:`safe_point` raises it
where the command can stop the usual way.

Safe points are where the main thread waits for work it can stop: every progress update (after
each committed generation or chunk of episodes, ``cli/progress.py``) and each turn of a study's
wait for its slots (``study/runner.py``, whose progress comes from the slots' threads), the
moment a written file becomes its target (``atomic.py``: an export, a figure, a video; and
``db backup``'s copy, ``store/admin.py``) and the
end of every command (``cli/main.py``: its exit status then says it was stopped). A
program that calls the Python API keeps its own hook: nothing is pending there, and a safe point
does nothing.
"""

from __future__ import annotations

import sys
import threading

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
    can stop, in the main thread only (the one a signal's handler raises in)."""
    if _swallowed["pending"] and threading.current_thread() is threading.main_thread():
        _swallowed["pending"] = False
        raise KeyboardInterrupt
