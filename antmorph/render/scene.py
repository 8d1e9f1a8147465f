"""What the camera sees: a visual twin of a body's model, and the two cameras.

The simulated model is never touched. Rendering uses a second model compiled from the same
MjSpec, with what only the eye needs added (a floor grid, a sky, a colour for shortened
ankles and for every other leg a body changes); the recorded joint positions are copied into it
before each frame. Materials and textures have no effect on dynamics, but keeping them out of
the simulated model makes that true by construction rather than by argument.
"""

from __future__ import annotations

import mujoco
import numpy as np

from antmorph.env import morphology as morph

GRID_CELL_M = 0.5
"""Floor squares are this wide, so that speed can be read off the grid (two squares a metre)."""

FLOOR_RGB = ((0.36, 0.42, 0.50), (0.30, 0.36, 0.44))
"""The checker's two shades: blue-grey, far from the ant's orange so that masks separate them."""

GRID_LINE_RGB = (0.80, 0.84, 0.90)

SKY_RGB = ((0.55, 0.68, 0.85), (0.95, 0.96, 0.98))

SHORT_ANKLE_RGBA = (0.85, 0.20, 0.15, 1.0)
"""Ankles shorter than the standard body's are drawn red: the legs a novel body changed."""

THIGH_RGBA = (0.95, 0.75, 0.10, 1.0)
"""A thigh longer or shorter than the standard's is drawn yellow."""

HEAVY_RGBA = (0.35, 0.20, 0.10, 1.0)
"""A leg heavier than the standard's (mass factor above 1) is drawn dark brown, a lighter one
pale (LIGHT_RGBA)."""

LIGHT_RGBA = (0.95, 0.90, 0.80, 1.0)

WEAK_RGBA = (0.55, 0.35, 0.80, 1.0)
"""A leg whose motors are weaker or stronger than the standard's (gear factor ≠ 1) is drawn
purple."""

LAME_RGBA = (0.55, 0.55, 0.55, 1.0)
"""A lame leg (gear 0: its motors give no torque) is drawn grey."""

TRACKING = {"distance": 3.2, "azimuth": 90.0, "elevation": -18.0}
"""Side view from −y looking at +y (walking, +x, goes to the right), a little from above."""

FIXED_ELEVATION = -25.0
"""The still camera looks down a little more steeply, to show the path on the grid."""

FIXED_MARGIN_M = 3.0
"""Width the still camera sees beyond the path: the ant's span (1.6 m) and room around it."""

FIXED_LOOKAT_Z = 0.6
"""Aim above the ant, so that it sits in the lower half of the frame, clear of the text."""

MAX_GEOMS = 200
"""Scene capacity: the ant has 17 geoms; the rest is room for the floor's tiles."""


def visual_model(morphology: morph.Morphology | None = None) -> mujoco.MjModel:
    """A body's model with the floor grid, the sky and its changed legs coloured; same qpos."""
    morphology = morphology or morph.standard()
    spec = morph.spec(morphology)
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=512,
        height=512,
        rgb1=FLOOR_RGB[0],
        rgb2=FLOOR_RGB[1],
        mark=mujoco.mjtMark.mjMARK_EDGE,
        markrgb=GRID_LINE_RGB,
    )
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        width=256,
        height=256,
        rgb1=SKY_RGB[0],
        rgb2=SKY_RGB[1],
    )
    grid = spec.add_material(name="grid", texuniform=True)
    # The checker texture holds 2 x 2 squares; one texture per 2 cells' width.
    grid.texrepeat = (1.0 / (2 * GRID_CELL_M), 1.0 / (2 * GRID_CELL_M))
    grid.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    spec.geom("floor").material = "grid"
    spec.geom("floor").rgba = (1.0, 1.0, 1.0, 1.0)
    for leg, geom_names in enumerate(morph.LEG_GEOMS):
        colour = leg_rgba(morphology, leg)
        if colour is not None:
            for geom_name in geom_names:
                spec.geom(geom_name).rgba = colour
    for geom_name, length in zip(morph.THIGH_GEOMS, morphology.thighs):
        if length != morph.STANDARD_THIGH:
            spec.geom(geom_name).rgba = THIGH_RGBA
    for geom_name, length in zip(morph.ANKLE_GEOMS, morphology.ankles):
        if length < morph.STANDARD_ANKLE:
            spec.geom(geom_name).rgba = SHORT_ANKLE_RGBA
    spec.visual.headlight.ambient = (0.35, 0.35, 0.35)
    spec.visual.headlight.diffuse = (0.5, 0.5, 0.5)
    spec.visual.map.zfar = 60.0
    return spec.compile()


def leg_rgba(morphology: morph.Morphology, leg: int) -> tuple[float, ...] | None:
    """The colour of a whole leg a body changed beyond its geometry (None: the ant's own): grey
    when lame, purple for other motors, brown or pale for another mass. Geometry colours (a
    changed thigh, a shorter ankle) are drawn over it, capsule by capsule."""
    if morphology.gears[leg] == 0:
        return LAME_RGBA
    if morphology.gears[leg] != morph.STANDARD_FACTOR:
        return WEAK_RGBA
    if morphology.masses[leg] != morph.STANDARD_FACTOR:
        return HEAVY_RGBA if morphology.masses[leg] > morph.STANDARD_FACTOR else LIGHT_RGBA
    return None


def tracking_camera(model: mujoco.MjModel) -> mujoco.MjvCamera:
    """Follows the ant's centre of mass from the side; the floor grid shows the speed."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    camera.distance = TRACKING["distance"]
    camera.azimuth = TRACKING["azimuth"]
    camera.elevation = TRACKING["elevation"]
    return camera


def fixed_camera(path_xy: np.ndarray, aspect: float) -> mujoco.MjvCamera:
    """A still camera from the same side that frames the whole path (``path_xy``: torso x, y).

    Used where motion must be measured in the image (the ant moves, the floor does not) and to
    see at once how far an episode went.
    """
    low, high = np.nanmin(path_xy, axis=0), np.nanmax(path_xy, axis=0)
    centre = (low + high) / 2
    extent = max(high[0] - low[0], (high[1] - low[1]) * aspect, 1.0) + FIXED_MARGIN_M
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = (centre[0], centre[1], FIXED_LOOKAT_Z)
    # 45° vertical field of view (MuJoCo's default): the width seen at distance d is
    # 2·d·tan(22.5°)·aspect; choose d so that the path fits.
    camera.distance = extent / (2 * np.tan(np.radians(22.5)) * aspect)
    camera.azimuth = TRACKING["azimuth"]
    camera.elevation = FIXED_ELEVATION
    return camera
