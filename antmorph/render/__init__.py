"""See the ant walk: videos, GIFs, PNG frames and filmstrips of a run's policy, and a live viewer.

>>> policy = stored_policy(store, "mine")   # antmorph.evolution.checkpoints: what evaluate scores
>>> recordings = [record(policy, by_name(b)) for b in ("standard", "FL-0.35")]
>>> render_video(recordings, "walk.mp4")                     # side by side, ~30 fps
>>> filmstrip(store, "mine", ["standard", "FL-0.35"], "mine.png")

Nothing here is imported by training or evaluation. An OpenGL back end (EGL or OSMesa, no
display needed) is chosen on the first frame, not on import (``antmorph.render.backend``).
"""

from antmorph.render.backend import BackendError
from antmorph.render.filmstrip import filmstrip, write_filmstrip
from antmorph.render.recording import Recording, record
from antmorph.render.video import default_fps, render_video

__all__ = [
    "BackendError",
    "Recording",
    "default_fps",
    "filmstrip",
    "record",
    "render_video",
    "write_filmstrip",
]
