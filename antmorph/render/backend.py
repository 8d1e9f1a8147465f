"""Which OpenGL back end renders offscreen, chosen once per process, with a one-line failure.

MuJoCo renders through an OpenGL context, and on a machine with no display (SSH, CI) that
context comes from EGL (a GPU driver, or Mesa's software one) or OSMesa (Mesa in software).
PyOpenGL fixes its platform the first time it is imported, so a process cannot try EGL, fail
and fall back to OSMesa. Each candidate is therefore tried in a short child process first, and
the first that can create a context is used here. A ``MUJOCO_GL`` set by the user wins and is
not probed (so does a ``PYOPENGL_PLATFORM`` of egl or osmesa, which binds PyOpenGL to it).
``mujoco.Renderer`` is not used: it takes the back end that ``import mujoco`` picked from
``MUJOCO_GL`` at import time, before this module could choose one.

``antmorph`` itself sets ``MUJOCO_GL=disable`` on import (training never renders, and GLFW on a
machine without a display only prints warnings), so "disable" counts as no choice here. The
choice is not written back to ``MUJOCO_GL``: MuJoCo and dm_control read it only at import, and
child processes (training workers) should not inherit a GL back end.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import os
import re
import subprocess
import sys
import warnings

from antmorph.errors import ConfigError

AUTO_ORDER = ("egl", "osmesa")
"""Tried in this order when ``MUJOCO_GL`` is unset: EGL uses a GPU where there is one."""

PACKAGES = {
    "egl": "libegl1 libegl-mesa0",
    "osmesa": "libosmesa6",
    "glfw": "a display and libglfw3",
}
"""What to install (Debian/Ubuntu names) for each back end."""

NO_CHOICE = ("", "disable", "disabled", "off", "false", "0")
"""Values of ``MUJOCO_GL`` that leave the choice to ``backend()``."""

PROBE_TIMEOUT_S = 60.0
"""A context is created in well under a second; the limit only guards against a hung driver."""

_PROBE = """
import importlib, sys
try:
    cls = importlib.import_module("mujoco." + sys.argv[1]).GLContext
    context = cls.__new__(cls)
    try:
        context.__init__(16, 16)
        context.make_current()
    except BaseException:
        context.free = lambda: None  # half made: its finaliser would raise over the cause
        raise
    context.free()
except Exception as error:
    print(f"{type(error).__name__}: {error}", file=sys.stderr)
    sys.exit(1)
"""
"""Creates and frees one small context; on failure its last stderr line is the cause."""


class BackendError(ConfigError):
    """No OpenGL back end works: a problem the user fixes by installing a package.

    A :class:`~antmorph.errors.ConfigError` (``MUJOCO_GL`` or what is installed), so that the
    command line prints it as its one ``error:`` line.
    """


def context_class(name: str):
    """The ``GLContext`` class of a back end (importing it fixes PyOpenGL's platform)."""
    if name == "egl":
        from mujoco.egl import GLContext
    elif name == "osmesa":
        from mujoco.osmesa import GLContext
    elif name == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise BackendError(
            f"MUJOCO_GL={name!r} is not a back end antmorph can render with; "
            f"use one of {', '.join(PACKAGES)}"
        )
    return GLContext


@functools.cache
def backend() -> str:
    """The back end of this process: the user's ``MUJOCO_GL``, else the first that works."""
    from antmorph.mujoco_gl import UNKNOWN_MUJOCO_GL

    chosen = (UNKNOWN_MUJOCO_GL or os.environ.get("MUJOCO_GL", "")).strip().lower()
    platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if chosen in NO_CHOICE and platform in AUTO_ORDER:
        chosen = platform  # PyOpenGL is bound to it already: the only one that can work
    if chosen in NO_CHOICE:
        failures = {}
        for name in AUTO_ORDER:
            failures[name] = _probe(name)
            if failures[name] is None:
                chosen = name
                break
        else:
            tried = "; ".join(f"{name}: {reason}" for name, reason in failures.items())
            raise BackendError(
                f"no OpenGL back end for offscreen rendering ({tried}); install "
                f"{PACKAGES['osmesa']} (apt-get install {PACKAGES['osmesa']}) or "
                f"{PACKAGES['egl']}, or set MUJOCO_GL"
            )
    return chosen


def gl_context(width: int, height: int):
    """A current OpenGL context of at least ``width`` x ``height`` pixels, or BackendError."""
    name = backend()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            context = _create(context_class(name), width, height)
        except BackendError:
            raise
        except Exception as error:  # ImportError, RuntimeError, PyOpenGL's: all one cause
            raise unusable(name, error) from None
        if name == "glfw" and caught:  # GLFW reports a missing display as warnings, then fails
            reason = glfw_reason(caught[0].message)
            del context  # its finaliser warns again: let it do so in here
            gc.collect()
            raise unusable(name, reason)
    return context


def _create(cls, width: int, height: int):
    """A current context of ``cls``; one that fails half made is disarmed before it is dropped.

    MuJoCo's contexts free themselves in ``__del__``, which assumes ``__init__`` finished: an
    OSMesa context whose library is missing would print an ``Exception ignored in
    GLContext.__del__`` traceback under the one-line error. Building the object in two steps
    keeps a reference to it, so its ``free`` can be made a no-op first.
    """
    context = cls.__new__(cls)
    try:
        context.__init__(width, height)
        context.make_current()
    except BaseException:
        _disarm(context)
        raise
    return context


def _disarm(context) -> None:
    """Free what a half-made context holds, if it can, then make its finaliser do nothing."""
    with contextlib.suppress(Exception):
        context.free()
    context.free = lambda: None


def unusable(name: str, reason: object) -> BackendError:
    """The one line for a back end that cannot render here, and what would fix it."""
    fix = (
        f"install {PACKAGES[name]}"
        if name in ("egl", "osmesa")
        else f"unset MUJOCO_GL, or set it to osmesa (apt-get install {PACKAGES['osmesa']}) or egl"
    )
    return BackendError(f"MUJOCO_GL={name} cannot render offscreen ({_first_line(reason)}); {fix}")


def glfw_reason(message: object) -> str:
    """GLFW's words in a warning ``(65550) b'X11: Failed to open display :99'``."""
    text = str(message).strip()
    match = re.fullmatch(r"\(\d+\) b?(['\"])(.*)\1", text)
    return match[2] if match else text


def _probe(name: str) -> str | None:
    """``None`` if a child process can create a ``name`` context, else why not (one line)."""
    env = {**os.environ, "MUJOCO_GL": name, "PYOPENGL_PLATFORM": name}
    try:
        result = subprocess.run(
            [sys.executable, "-c", _PROBE, name],
            env=env,
            capture_output=True,
            text=True,
            timeout=PROBE_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return f"no context after {PROBE_TIMEOUT_S:.0f} s"
    if result.returncode == 0:
        return None
    lines = [line for line in result.stderr.strip().splitlines() if line.strip()]
    return _first_line(lines[-1] if lines else f"exit status {result.returncode}")


def _first_line(error: object, limit: int = 120) -> str:
    text = str(error).strip().splitlines()
    line = text[0] if text else type(error).__name__
    return line if len(line) <= limit else line[: limit - 1] + "…"
