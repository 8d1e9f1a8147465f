"""antmorph: evolve and merge Hebbian learning rules on a MuJoCo port of the AntBullet ant."""

import os as _os

# dm_control picks a rendering backend at import; antmorph never renders, and on a machine
# without a display the default (GLFW) only prints warnings. Users may still choose one.
_os.environ.setdefault("MUJOCO_GL", "disable")

__version__ = "0.4.0"
