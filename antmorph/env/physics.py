"""The ant's MuJoCo physics: named accessors for what the task reads, and the limit ratchet.

Accessors read raw ``mjData`` arrays through indices computed once, so the episode loop pays
no name look-ups. ``step`` runs the control step's substeps with pybullet's joint-limit
ratchet in between (docs/port.md, "Joint limits at reset").
"""

from __future__ import annotations

import os
from typing import NamedTuple

import mujoco
import numpy as np


def _import_dm_control_without_its_renderer():
    """dm_control binds an OpenGL back end named by ``MUJOCO_GL`` when it is imported, and a
    back end this machine lacks (EGL without libEGL, GLFW without a display) fails the import
    or prints GLFW warnings: every command would. antmorph only simulates with dm_control
    (``antmorph render`` drives MuJoCo's contexts itself, antmorph/render/backend.py), so
    dm_control is imported with its renderer disabled and the user's ``MUJOCO_GL`` is put
    back for the renderer."""
    chosen = os.environ.get("MUJOCO_GL")
    os.environ["MUJOCO_GL"] = "disable"
    try:
        import dm_control.mujoco  # noqa: F401
    finally:
        if chosen is None:
            os.environ.pop("MUJOCO_GL", None)
        else:
            os.environ["MUJOCO_GL"] = chosen


_import_dm_control_without_its_renderer()

from dm_control import mujoco as dm_mujoco  # noqa: E402
from dm_control.mujoco.wrapper import MjModel as DmMjModel  # noqa: E402

from antmorph.env import morphology as morph  # noqa: E402
from antmorph.env._kernels import advance_ratchet  # noqa: E402

JOINTS = ("hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3", "hip_4", "ankle_4")
"""Actuated joints in pybullet's action order (FL, FR, BL, BR; hip then ankle)."""

FEET = ("front_left_foot", "front_right_foot", "left_back_foot", "right_back_foot")
"""The bodies holding the ankle capsules, in the order of the observation's contact flags."""

N_SUBSTEPS = 4
"""Physics steps per control step: pybullet's stepSimulation runs 4 x 0.004125 s."""

CONTROL_TIMESTEP = 0.0165
"""Seconds per control step (pybullet's scene.dt)."""

RATCHET_THRESHOLD = 0.04
"""rad. Bullet corrects a limit violation only while it is smaller than this; a larger one is
never pushed back, the joint can only move towards its range (a ratchet)."""

FOOT_CONTACT_DISTANCE = 0.02
"""m. Bullet keeps contact points up to its breaking threshold, positive distances included."""


class StateViews(NamedTuple):
    """The mjData arrays the compiled kernels read and write (views, valid for the physics)."""

    qpos: np.ndarray
    qvel: np.ndarray
    xipos: np.ndarray
    xanchor: np.ndarray
    geom_xpos: np.ndarray
    geom_xmat: np.ndarray
    ctrl: np.ndarray


class AntPhysics(dm_mujoco.Physics):
    """dm_control Physics of the ant with accessors and the ratchet-emulating control step."""

    @classmethod
    def from_morphology(
        cls, morphology: morph.Morphology | None = None, port_version: int = morph.PORT_VERSION
    ) -> AntPhysics:
        """Physics of a body (any per-leg ankle lengths) on a version of the port."""
        model = morph.build(morphology, port_version)
        # Let divergence show as non-finite state (which ends the episode) instead of
        # MuJoCo silently resetting mjData to the initial pose.
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        physics = cls.from_model(DmMjModel(model))
        physics.morphology = morphology or morph.standard()
        physics.port_version = port_version
        return physics

    def _reload_from_data(self, data) -> None:
        super()._reload_from_data(data)
        self._index()

    def _index(self) -> None:
        """Resolve every name the accessors need to array indices, once."""
        m = self.model.ptr
        joint_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) for name in JOINTS]
        self._qpos_idx = np.array([m.jnt_qposadr[j] for j in joint_ids], dtype=np.int64)
        self._qvel_idx = np.array([m.jnt_dofadr[j] for j in joint_ids], dtype=np.int64)
        self._joint_ids = np.array(joint_ids, dtype=np.int64)
        self.nominal_range = m.jnt_range[self._joint_ids].copy()
        self._range_mid = self.nominal_range.mean(axis=1)
        self._range_half = 0.5 * (self.nominal_range[:, 1] - self.nominal_range[:, 0])
        self._torso_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
        self._foot_geoms = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in morph.ANKLE_GEOMS],
            dtype=np.int64,
        )
        self._foot_half_length = m.geom_size[self._foot_geoms, 1].copy()
        self._foot_radius = m.geom_size[self._foot_geoms, 0].copy()
        # pybullet's "parts": every body's COM, plus one massless hinge link per joint whose COM
        # is the joint location, plus the floor at the origin (it adds nothing to the sum).
        self._body_ids = np.arange(1, m.nbody)
        self._n_centroid_points = len(self._body_ids) + len(JOINTS) + 1
        d = self.data.ptr
        self._qpos, self._qvel = d.qpos, d.qvel
        self._xipos, self._xanchor = d.xipos, d.xanchor
        self._geom_xpos, self._geom_xmat = d.geom_xpos, d.geom_xmat
        self.views = StateViews(
            d.qpos, d.qvel, d.xipos, d.xanchor, d.geom_xpos, d.geom_xmat, d.ctrl
        )
        self._jnt_range = m.jnt_range
        self._limits_held = 0
        self.kernel_index = np.concatenate(
            [[m.nbody], self._qpos_idx, self._qvel_idx, self._foot_geoms, self._joint_ids]
        ).astype(np.int64)

    def kernel_geometry(self) -> np.ndarray:
        """Range mids and half-widths, foot half-lengths and radii: the kernel's geometry."""
        return np.concatenate(
            [self._range_mid, self._range_half, self._foot_half_length, self._foot_radius]
        )

    @property
    def n_centroid_points(self) -> int:
        """Points averaged into the centroid: 13 bodies, 8 hinge links and the floor."""
        return self._n_centroid_points

    # -- accessors ---------------------------------------------------------------------------

    def torso_position(self) -> np.ndarray:
        """World position of the torso (sphere centre = its COM)."""
        return self._qpos[0:3]

    def torso_quaternion(self) -> np.ndarray:
        """Torso orientation, (w, x, y, z)."""
        return self._qpos[3:7]

    def torso_velocity(self) -> np.ndarray:
        """World linear velocity of the torso's COM."""
        return self._qvel[0:3]

    def torso_rpy(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw with R = Rz(yaw)·Ry(pitch)·Rx(roll), as pybullet's getEuler."""
        w, x, y, z = self._qpos[3:7]
        roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return float(roll), float(pitch), float(yaw)

    def joint_angles(self) -> np.ndarray:
        """Joint angles in action order, rad."""
        return self._qpos[self._qpos_idx]

    def set_joint_angles(self, angles: np.ndarray) -> None:
        """Place the joints (action order); call ``after_reset`` before reading accessors."""
        self._qpos[self._qpos_idx] = angles

    def joint_velocities(self) -> np.ndarray:
        """Joint angular velocities in action order, rad/s."""
        return self._qvel[self._qvel_idx]

    def joint_positions_relative(self) -> np.ndarray:
        """Joint angles mapped to [-1, 1] over their nominal range (outside it: beyond ±1)."""
        return (self.joint_angles() - self._range_mid) / self._range_half

    def joint_speeds(self) -> np.ndarray:
        """pybullet's scaled joint speeds: 0.1 x joint velocity."""
        return 0.1 * self.joint_velocities()

    def foot_contacts(self) -> np.ndarray:
        """1.0 per lower leg whose capsule is within Bullet's contact distance of the floor."""
        centre_z = self._geom_xpos[self._foot_geoms, 2]
        axis_z = np.abs(self._geom_xmat[self._foot_geoms, 8])
        lowest = centre_z - axis_z * self._foot_half_length - self._foot_radius
        return (lowest < FOOT_CONTACT_DISTANCE).astype(float)

    def centroid(self) -> np.ndarray:
        """pybullet's body_xyz: x, y = mean of the 22 part points; z = torso height."""
        total = self._xipos[self._body_ids, :2].sum(axis=0) + self._xanchor[
            self._joint_ids, :2
        ].sum(axis=0)
        return np.array([*(total / self._n_centroid_points), self._qpos[2]])

    # -- the control step --------------------------------------------------------------------

    def reset_ratchet(self) -> None:
        """Start the ratchet from the current angles: a joint outside its range is held there."""
        self._jnt_range[self._joint_ids] = (-np.inf, np.inf)  # the ratchet's max/min take q
        self._limits_held = self._advance_ratchet()

    def _advance_ratchet(self) -> int:
        return advance_ratchet(
            self._qpos,
            self._jnt_range,
            self._qpos_idx,
            self._joint_ids,
            self.nominal_range,
            RATCHET_THRESHOLD,
        )

    def step(self, nstep: int = N_SUBSTEPS) -> None:
        """Advance ``nstep`` substeps with the current control, running the ratchet.

        While a limit is held the ratchet runs after every substep, as Bullet's constraint
        would; once every joint is back within the threshold of its range it runs after the
        control step only (a violation must then grow past 0.04 rad in one control step and
        come back within it to be missed). Keeps dm_control's "legacy step" layout (finish the
        pending step, step, then recompute position/velocity quantities) so that every
        accessor reads the post-step state.
        """
        m, d = self.model.ptr, self.data.ptr
        if self._limits_held:
            mujoco.mj_step2(m, d)
            self._advance_ratchet()
            for _ in range(nstep - 1):
                mujoco.mj_step(m, d)
                self._advance_ratchet()
        else:
            mujoco.mj_step2(m, d)
            if nstep > 1:
                mujoco.mj_step(m, d, nstep - 1)
        self._limits_held = self._advance_ratchet()
        mujoco.mj_step1(m, d)
