"""Still pictures of bodies, side by side: what each body of a protocol looks like (docs/bodies.md).

A body is shown as it comes to rest: reset as every episode starts it (joints at 0, torso at
0.75 m) with no noise, then ``SETTLE_STEPS`` control steps with the motors off, so that it
stands on the floor as gravity leaves it. No policy is involved: the picture is the body, not a
gait. Its changed legs carry the colours of :mod:`antmorph.render.scene` (red: a shorter ankle,
yellow: another thigh, brown: a heavier leg, purple: other motors, grey: a lame leg), and each
tile is titled with the body's name and its mass.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from antmorph.atomic import replacing
from antmorph.env import FastLoop, make_task
from antmorph.env.morphology import PORT_VERSION, Morphology, by_name
from antmorph.env.physics import AntPhysics
from antmorph.env.tasks import ACTION_SIZE
from antmorph.errors import ConfigError
from antmorph.render.filmstrip import title_band
from antmorph.render.offscreen import Offscreen
from antmorph.render.scene import visual_model
from antmorph.render.video import check_size

SETTLE_STEPS = 60
"""Control steps (1 s) with the motors off: the ant drops from 0.75 m and comes to rest."""

TILE = (288, 216)
COLUMNS = 5

CAMERA = {"distance": 3.4, "azimuth": 90.0, "elevation": -55.0}
"""From the side the videos film (−y, walking towards +x goes to the right), steeply from above,
so that the legs make an X and none hides another: FL (+x, +y) right and far, BR (+x, −y)
right and near, FR (−x, +y) left and far, BL (−x, −y) left and near."""

LABEL_PX = 22
"""Height of the band under each tile that names the body."""


def rest_pose(morphology: Morphology, port_version: int = PORT_VERSION) -> np.ndarray:
    """qpos of the body after ``SETTLE_STEPS`` control steps with the motors off, from the reset
    pose without noise."""
    physics = AntPhysics.from_morphology(morphology, port_version)
    task = make_task("distance", 0)
    task.start_from(np.zeros(ACTION_SIZE))
    loop = FastLoop(physics, task, SETTLE_STEPS)
    loop.reset()
    for _ in range(SETTLE_STEPS):
        loop.step(np.zeros(ACTION_SIZE))
    return physics.data.qpos.copy()


def body_camera(model: mujoco.MjModel, qpos: np.ndarray) -> mujoco.MjvCamera:
    """A still camera on the torso at rest, from :data:`CAMERA`."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = (qpos[0], qpos[1], 0.25)
    camera.distance = CAMERA["distance"]
    camera.azimuth = CAMERA["azimuth"]
    camera.elevation = CAMERA["elevation"]
    return camera


def body_sheet(
    bodies: Sequence[Morphology | str],
    path: str | Path,
    *,
    size: tuple[int, int] = TILE,
    columns: int = COLUMNS,
    title: str | Sequence[str] | None = None,
    port_version: int = PORT_VERSION,
) -> Path:
    """A PNG of each body at rest, ``columns`` to a row, each named with its mass under it.

    Bodies are :class:`Morphology` objects or names ``morphology.by_name`` accepts. ``title``
    (a line, or several) is drawn in a band above the tiles. The file is written whole or not
    at all.
    """
    import imageio.v3 as iio

    bodies = [by_name(b) if isinstance(b, str) else b for b in bodies]
    if not bodies:
        raise ConfigError("a sheet of bodies needs at least one body")
    width, height = check_size(size)
    columns = max(1, min(columns, len(bodies)))
    rows = math.ceil(len(bodies) / columns)
    tile_height = height + LABEL_PX
    sheet = np.full((rows * tile_height, columns * width, 3), 255, dtype=np.uint8)
    for index, body in enumerate(bodies):
        qpos = rest_pose(body, port_version)
        with Offscreen(visual_model(body), width, height) as renderer:
            tile = renderer.render(qpos, body_camera(renderer.model, qpos))
            mass = float(renderer.model.body_mass.sum())
        row, column = divmod(index, columns)
        top, left = row * tile_height, column * width
        sheet[top : top + height, left : left + width] = tile
        sheet[top + height : top + tile_height, left : left + width] = _label(
            f"{body.name}  ({mass:.1f} kg)", width
        )
    lines = [title] if isinstance(title, str) else list(title or ())
    if lines:
        sheet = np.concatenate([*(title_band(line, sheet.shape[1]) for line in lines), sheet])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as partial:  # whole or not at all (antmorph.atomic)
        iio.imwrite(partial, sheet)
    return path


def _label(text: str, width: int) -> np.ndarray:
    """A LABEL_PX-high white band with ``text`` centred on it in dark grey."""
    from PIL import Image, ImageDraw, ImageFont

    band = Image.new("RGB", (width, LABEL_PX), (255, 255, 255))
    draw = ImageDraw.Draw(band)
    font = ImageFont.load_default(size=14)
    left, _, right, _ = draw.textbbox((0, 0), text, font=font)
    draw.text(((width - (right - left)) // 2, 3), text, fill=(40, 40, 40), font=font)
    return np.asarray(band)


HARSH_TITLE = (
    "Protocol harsh: the standard body and the 14 harsher bodies, at rest with the motors off",
    "Walking direction: right (FL right and far, BR right and near, FR left and far, BL left and "
    "near). Red: shorter ankle, yellow: other thigh, brown: heavier leg, purple: weaker motors, "
    "grey: lame leg",
)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m antmorph.render.stills [PATH]``: the sheet of protocol harsh's bodies that
    docs/bodies.md shows (default docs/figures/bodies_harsh.png)."""
    import sys

    from antmorph.evolution.evaluation import HARSH

    argv = sys.argv[1:] if argv is None else argv
    path = argv[0] if argv else "docs/figures/bodies_harsh.png"
    print(body_sheet(HARSH.bodies, path, title=HARSH_TITLE))


if __name__ == "__main__":
    main()
