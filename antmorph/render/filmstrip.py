"""One picture of a gait: a row of frames per body, evenly over the episode (for reports).

The paper shows its robot (Fig. 1: the standard body beside the most reduced leg); a report
shows, beside Table 1, how each model's ES mean actually moves on such bodies. Each tile says
which body, which step and how far the ant had walked by then.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from antmorph.morphology import Morphology, by_name
from antmorph.render.offscreen import Offscreen
from antmorph.render.recording import Recording, load_policy, record
from antmorph.render.scene import tracking_camera, visual_model
from antmorph.render.video import _check_size, overlay
from antmorph.store import RunStore

FRAMES = 8
TILE = (320, 240)


def filmstrip(
    store: RunStore,
    run_id: int | str,
    morphologies: Sequence[Morphology | str],
    path: str | Path,
    frames: int = FRAMES,
    size: tuple[int, int] = TILE,
    steps: int | None = None,
) -> Path:
    """Write a PNG of the run's ES mean: one row per body, ``frames`` frames over its episode.

    The episode of each body is evaluation episode 0, as ``evaluate`` runs it (``steps``
    overrides the run's episode length, like ``evaluate --episode-steps``). Bodies are
    :class:`Morphology` objects or names ``morphology.by_name`` accepts.
    """
    policy = load_policy(store, run_id, steps=steps)
    bodies = [by_name(m) if isinstance(m, str) else m for m in morphologies]
    if not bodies:
        raise ValueError("a filmstrip needs at least one body")
    return write_filmstrip([record(policy, body) for body in bodies], path, frames, size)


def write_filmstrip(
    recordings: Sequence[Recording],
    path: str | Path,
    frames: int = FRAMES,
    size: tuple[int, int] = TILE,
) -> Path:
    """The filmstrip of recorded episodes (see :func:`filmstrip`)."""
    import imageio.v3 as iio

    if frames < 1:
        raise ValueError(f"a filmstrip needs at least one frame, got {frames}")
    width, height = _check_size(size)
    sheet = np.zeros((len(recordings) * height, frames * width, 3), dtype=np.uint8)
    for row, recording in enumerate(recordings):
        with Offscreen(visual_model(recording.morphology), width, height) as renderer:
            camera = tracking_camera(renderer.model)
            for column, step in enumerate(strip_steps(recording.steps, frames)):
                text = overlay(recording, int(step), score=False)
                tile = renderer.render(recording.qpos[step], camera, text)
                sheet[row * height : (row + 1) * height, column * width : (column + 1) * width] = (
                    tile
                )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, sheet)
    return path


def strip_steps(steps: int, frames: int) -> np.ndarray:
    """``frames`` step indices evenly from the first step to the last (repeats if fewer)."""
    return np.linspace(0, steps - 1, frames).round().astype(int)
