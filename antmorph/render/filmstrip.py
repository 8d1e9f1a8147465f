"""One picture of a gait: a row of frames per body, evenly over the episode (for reports).

The paper shows its robot (Fig. 1: the standard body beside the most reduced leg); a report
shows, beside Table 1, how each model's ES mean actually moves on such bodies. Each tile says
which body, which step and how far the ant had walked by then.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from antmorph.atomic import replacing
from antmorph.env.morphology import Morphology, by_name
from antmorph.errors import ConfigError
from antmorph.evolution.checkpoints import stored_policy
from antmorph.render.offscreen import Offscreen
from antmorph.render.recording import Recording, record
from antmorph.render.scene import tracking_camera, visual_model
from antmorph.render.video import check_size, overlay
from antmorph.store import RunStore

FRAMES = 8
TILE = (320, 240)
TITLE_PX = 28
"""Height of the title band above the frames."""
TITLE_FONT_PX = 16
TITLE_RGB = (235, 235, 235)
TITLE_BACKGROUND_RGB = (40, 40, 40)


def filmstrip(
    store: RunStore,
    run_id: int | str,
    morphologies: Sequence[Morphology | str],
    path: str | Path,
    frames: int = FRAMES,
    size: tuple[int, int] = TILE,
    steps: int | None = None,
    title: str | None = None,
) -> Path:
    """Write a PNG of the run's ES mean: one row per body, ``frames`` frames over its episode.

    The episode of each body is evaluation episode 0, as ``evaluate`` runs it (``steps``
    long, by default the paper protocol's 1,000, like ``evaluate --episode-steps``). Bodies are
    :class:`Morphology` objects or names ``morphology.by_name`` accepts. ``title`` is drawn in
    a band above the frames.
    """
    policy = stored_policy(store, run_id, steps=steps)
    bodies = [by_name(m) if isinstance(m, str) else m for m in morphologies]
    if not bodies:
        raise ConfigError("a filmstrip needs at least one body")
    recordings = [record(policy, body) for body in bodies]
    return write_filmstrip(recordings, path, frames, size, title=title)


def write_filmstrip(
    recordings: Sequence[Recording],
    path: str | Path,
    frames: int = FRAMES,
    size: tuple[int, int] = TILE,
    *,
    title: str | None = None,
) -> Path:
    """The filmstrip of recorded episodes (see :func:`filmstrip`)."""
    import imageio.v3 as iio

    if frames < 1:
        raise ConfigError(f"a filmstrip needs at least one frame, got {frames}")
    width, height = check_size(size)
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
    if title:
        sheet = np.concatenate([title_band(title, sheet.shape[1]), sheet])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as partial:  # whole or not at all (antmorph.atomic)
        iio.imwrite(partial, sheet)
    return path


def title_band(title: str, width: int) -> np.ndarray:
    """A TITLE_PX-high band of ``width`` pixels with ``title`` on it, left-aligned."""
    from PIL import Image, ImageDraw, ImageFont

    band = Image.new("RGB", (width, TITLE_PX), TITLE_BACKGROUND_RGB)
    draw = ImageDraw.Draw(band)
    font = ImageFont.load_default(size=TITLE_FONT_PX)
    draw.text((8, (TITLE_PX - TITLE_FONT_PX) // 2), title, fill=TITLE_RGB, font=font)
    return np.asarray(band)


def strip_steps(steps: int, frames: int) -> np.ndarray:
    """``frames`` step indices evenly from the first step to the last (repeats if fewer)."""
    return np.linspace(0, steps - 1, frames).round().astype(int)
