"""Frames of one body: MuJoCo's own renderer, driven directly, closed explicitly.

One ``Offscreen`` per body: its GL context, MuJoCo's GPU-side model (``MjrContext``), a scene
and a pixel buffer. Text is drawn by MuJoCo (``mjr_overlay``) into the frame before it is read
back, so no imaging library is involved. ``close`` frees the context: OSMesa's would otherwise
be freed by a finaliser at interpreter exit, when PyOpenGL is already gone, and raise.
"""

from __future__ import annotations

import mujoco
import numpy as np

from antmorph.render import backend
from antmorph.render.scene import MAX_GEOMS

OFFSCREEN_SAMPLES = 0
"""No multisampling: in software rendering 4 samples cost ~2x the frame for softer edges."""

SHADOWS = False
"""Shadow maps cost ~6x a frame in software rendering (osmesa: 0.03 s → 0.18 s at 640 x 480);
``--shadows`` turns them on."""


class Offscreen:
    """Renders one model's states to RGB arrays, with optional text in the top-left corner."""

    def __init__(
        self, model: mujoco.MjModel, width: int, height: int, *, shadows: bool = SHADOWS
    ) -> None:
        self.model, self.width, self.height = model, width, height
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        model.vis.quality.offsamples = OFFSCREEN_SAMPLES
        self.data = mujoco.MjData(model)
        self._gl = backend.gl_context(width, height)
        try:
            font = (
                mujoco.mjtFontScale.mjFONTSCALE_100
                if height < 400
                else (mujoco.mjtFontScale.mjFONTSCALE_150)
            )
            self._context = mujoco.MjrContext(model, font)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        except mujoco.FatalError as error:  # a context that exists but cannot draw
            self._gl.free()
            raise backend.unusable(backend.backend(), error) from None
        except BaseException:
            self._gl.free()
            raise
        self._scene = mujoco.MjvScene(model, maxgeom=MAX_GEOMS)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._option = mujoco.MjvOption()
        self._viewport = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)

    def render(
        self, qpos: np.ndarray, camera: mujoco.MjvCamera, text: tuple[str, str] | None = None
    ) -> np.ndarray:
        """The frame of the body at ``qpos`` (a new array, top row first).

        ``text`` is (labels, values): two columns of newline-separated lines.
        """
        if np.all(np.isfinite(qpos)):  # a diverged state keeps the last finite pose
            self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model,
            self.data,
            self._option,
            None,
            camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        mujoco.mjr_render(self._viewport, self._scene, self._context)
        if text is not None:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_TOPLEFT,
                self._viewport,
                text[0],
                text[1],
                self._context,
            )
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._context)
        return np.flipud(self._pixels).copy()

    def close(self) -> None:
        """Free MuJoCo's GL resources, then the context itself (idempotent)."""
        if self._gl is None:
            return
        self._gl.make_current()
        self._context.free()
        self._gl.free()
        self._gl = None

    def __enter__(self) -> Offscreen:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
