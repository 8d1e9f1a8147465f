"""A live window: MuJoCo's viewer (passive mode) playing recorded episodes in real time.

Each body's episode is simulated once (the same episode ``render`` draws and ``evaluate``
scores) and then played back at the control rate, so pausing, restarting and switching bodies
never change what is shown. The window keeps one model; switching body copies the four ankle
capsules' geometry of the other body into it (the bodies differ in nothing else that is seen).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from antmorph.env import CONTROL_TIMESTEP
from antmorph.env.morphology import Morphology
from antmorph.errors import ConfigError
from antmorph.render.backend import glfw_reason
from antmorph.render.recording import Recording
from antmorph.render.scene import TRACKING, visual_model
from antmorph.render.video import overlay

KEY_PAUSE = 32  # space
KEY_RESTART = 259  # backspace
KEY_NEXT_BODY = ord("N")
KEYS_HELP = "space: pause   backspace: restart   N: next body"

GEOM_FIELDS = ("geom_size", "geom_pos", "geom_quat", "geom_rbound", "geom_aabb", "geom_rgba")
"""What differs, to the eye, between two bodies' models."""

HOLD_AT_END_S = 1.5
"""The last frame stays this long before the episode starts again."""


class NoDisplayError(ConfigError):
    """The viewer needs a desktop; printed by the command line as its one ``error:`` line."""


def check_display() -> None:
    """Refuse, in one line, where no window can open (SSH, CI, a container, a DISPLAY that
    names no X server)."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise NoDisplayError(
            "antmorph view needs a display (DISPLAY is not set); on this machine use "
            "`antmorph render RUN -o walk.mp4` instead"
        )
    _check_glfw()


def _check_glfw() -> None:
    """Start GLFW here, where its failure can be one line: MuJoCo's viewer starts it in its own
    thread, where a display that cannot be opened prints GLFW's warnings, "ERROR: could not
    initialize GLFW" and ends the process. A started GLFW stays started for the viewer."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            import glfw

            started = glfw.init()
        except Exception as error:  # no libglfw, or glfw's own error reporting raised
            started, caught = False, [*caught, warnings.WarningMessage(str(error), Warning, "", 0)]
    if not started:
        reason = glfw_reason(caught[0].message) if caught else "GLFW could not start"
        raise NoDisplayError(
            f"antmorph view cannot open a window on display "
            f"{os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY') or '-'} "
            f"({reason}); use `antmorph render RUN -o walk.mp4` instead"
        )


@dataclass
class _Controls:
    """What the keys change; read by the playback loop, written by the viewer's thread."""

    n_bodies: int
    paused: bool = False
    restart: bool = False
    body: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_key(self, key: int) -> None:
        with self.lock:
            if key == KEY_PAUSE:
                self.paused = not self.paused
            elif key == KEY_RESTART:
                self.restart = True
            elif key == KEY_NEXT_BODY:
                self.body = (self.body + 1) % self.n_bodies
                self.restart = True


def view(bodies: Sequence[Morphology], record: Callable[[Morphology], Recording]) -> None:
    """Open the viewer on ``bodies[0]``; ``record`` simulates a body's episode on first show."""
    check_display()
    import mujoco.viewer

    recordings: dict[int, Recording] = {}
    models = [visual_model(body) for body in bodies]
    model = models[0]
    data = mujoco.MjData(model)
    controls = _Controls(len(bodies))
    try:
        handle = mujoco.viewer.launch_passive(model, data, key_callback=controls.on_key)
    except RuntimeError as error:  # macOS outside mjpython, or GLFW without a usable display
        raise NoDisplayError(
            f"antmorph view cannot open a window ({error}); use "
            "`antmorph render RUN -o walk.mp4` instead"
        ) from None
    with handle:
        handle.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        handle.cam.trackbodyid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
        handle.cam.distance, handle.cam.azimuth = TRACKING["distance"], TRACKING["azimuth"]
        handle.cam.elevation = TRACKING["elevation"]
        shown, step, next_tick = -1, 0, time.perf_counter()
        while handle.is_running():
            with controls.lock:
                body, paused, restart = controls.body, controls.paused, controls.restart
                controls.restart = False
            if body != shown:
                if body not in recordings:
                    recordings[body] = record(bodies[body])
                with handle.lock():
                    for name in GEOM_FIELDS:
                        getattr(model, name)[:] = getattr(models[body], name)
                shown = body
            recording = recordings[body]
            if restart:
                step = 0
            with handle.lock():
                data.qpos[:] = recording.qpos[step]
                mujoco.mj_forward(model, data)
                labels, values = overlay(recording, step)
                handle.set_texts(
                    [
                        (None, mujoco.mjtGridPos.mjGRID_TOPLEFT, labels, values),
                        (None, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, KEYS_HELP, ""),
                    ]
                )
            handle.sync()
            next_tick += CONTROL_TIMESTEP
            if not paused:
                if step < recording.steps - 1:
                    step += 1
                else:
                    next_tick += HOLD_AT_END_S
                    step = 0
            time.sleep(max(0.0, next_tick - time.perf_counter()))
            next_tick = max(next_tick, time.perf_counter() - CONTROL_TIMESTEP)
