"""Which MuJoCo rendering backend antmorph asks for, decided before mujoco is first imported.

dm_control picks a rendering backend at import; antmorph never renders outside ``antmorph
render``, and on a machine without a display the default (GLFW) only prints warnings. Users may
still choose one. ``antmorph/__init__.py`` imports this module first, so it runs before any part
of antmorph imports mujoco.
"""

import os as _os

_os.environ.setdefault("MUJOCO_GL", "disable")

# mujoco refuses a MUJOCO_GL it does not know when it is imported, which would fail every
# command with a traceback; keep the value for `antmorph render` to name in one line instead.
UNKNOWN_MUJOCO_GL = None
if _os.environ["MUJOCO_GL"].strip().lower() not in (
    "",
    "disable",
    "disabled",
    "off",
    "false",
    "0",
    "enable",
    "enabled",
    "on",
    "true",
    "1",
    "glfw",
    "glx",
    "egl",
    "osmesa",
    "wgl",
    "cgl",
):
    UNKNOWN_MUJOCO_GL, _os.environ["MUJOCO_GL"] = _os.environ["MUJOCO_GL"], "disable"
