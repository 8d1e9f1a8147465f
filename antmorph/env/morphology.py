"""Leg morphologies of the ant: the standard body, the paper's 30 novel variants, MjSpec edits.

A morphology is four ankle lengths, one per leg. The "ankle" is the lower-leg capsule
(``*_ankle_geom``, ``fromto 0 0 0 ±L ±L 0`` in its body frame); ``L`` is 0.4 on the standard body.
Changing ``L`` moves the capsule's far end along the same diagonal, so the segment is ``L·√2``
long, and the body's mass and inertia follow the new geometry (density 1000).

The port is versioned (``PORT_VERSIONS``): a change to how the body moves is a change to results,
so every run stores the port version it was trained on and is replayed on that version.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import mujoco
import numpy as np

from antmorph.text import parse_float, shown

LEGS = ("FL", "FR", "BL", "BR")
"""Leg codes in action order: front-left, front-right, back-left, back-right."""

ANKLE_GEOMS = ("left_ankle_geom", "right_ankle_geom", "third_ankle_geom", "fourth_ankle_geom")
"""The lower-leg capsule of each leg, in the order of ``LEGS``."""

STANDARD_ANKLE = 0.4
"""Ankle length of the body the paper trains on."""

NOVEL_LENGTHS = (0.39, 0.38, 0.37, 0.36, 0.35)
"""The five reduced ankle lengths of the paper's novel morphologies."""

NOVEL_LEG_SETS = (("FL",), ("FR",), ("BL",), ("BR",), ("FL", "FR"), ("FL", "BR"))
"""Which legs are reduced together: each leg alone, both front legs, and front-left + back-right."""

MAX_ANKLE = 2.0
"""Longest ankle accepted: five times the standard; beyond it the body is no longer an ant."""

_ASSET = "ant.xml"

PORT_VERSIONS = {
    1: "link inertias of the exact capsules (antmorph 0.1, 0.2)",
    2: "link inertias as pybullet computes them: each link's AABB box (antmorph 0.3)",
}
"""Revisions of the port's dynamics (docs/port.md, "Port versions"). New runs use the latest;
a run stored without one was trained on version 1."""

PORT_VERSION = max(PORT_VERSIONS)

BULLET_MARGIN = 0.04
"""m. The collision margin of pybullet's compound shapes, which their AABB (and so the box
inertia of a link without <inertial>) includes."""


@dataclass(frozen=True)
class Morphology:
    """Four ankle lengths (FL, FR, BL, BR) and a stable name."""

    ankles: tuple[float, float, float, float]
    name: str

    def __post_init__(self) -> None:
        ankles = tuple(self.ankles)
        if len(ankles) != len(LEGS):
            raise ValueError(
                f"a morphology needs {len(LEGS)} ankle lengths (FL, FR, BL, BR), got {len(ankles)}"
            )
        for leg, length in zip(LEGS, ankles):
            if not isinstance(length, (int, float, np.floating, np.integer)):
                raise ValueError(f"ankle length of {leg} must be a number, got {shown(length)}")
            if not math.isfinite(length) or length <= 0 or length > MAX_ANKLE:
                raise ValueError(
                    f"ankle length of {leg} must be in (0, {MAX_ANKLE}], got {shown(length)}"
                )
        object.__setattr__(self, "ankles", tuple(float(x) for x in ankles))

    @classmethod
    def from_lengths(cls, ankles, name: str | None = None) -> Morphology:
        """A morphology with any per-leg lengths; the name defaults to the lengths themselves."""
        ankles = tuple(ankles)
        morphology = cls(ankles, name or "custom")
        if name is None:
            label = "-".join(f"{leg}{length:g}" for leg, length in zip(LEGS, morphology.ankles))
            morphology = cls(morphology.ankles, label)
        return morphology

    @property
    def reduction(self) -> float:
        """How much the shortest ankle lost against the standard (0 for the standard body)."""
        return round(STANDARD_ANKLE - min(self.ankles), 10)

    def build(self, port_version: int = PORT_VERSION) -> mujoco.MjModel:
        """The compiled MuJoCo model of this body."""
        return build(self, port_version)


def standard() -> Morphology:
    """The body the paper trains on: every ankle 0.4."""
    return Morphology((STANDARD_ANKLE,) * len(LEGS), "standard")


def novel() -> list[Morphology]:
    """The paper's 30 unseen bodies: 6 leg sets x 5 reduced lengths, in a stable order.

    Names read like ``FL-0.35`` or ``FL+BR-0.37``.
    """
    variants = []
    for legs in NOVEL_LEG_SETS:
        for length in NOVEL_LENGTHS:
            ankles = tuple(length if leg in legs else STANDARD_ANKLE for leg in LEGS)
            variants.append(Morphology(ankles, f"{'+'.join(legs)}-{length:.2f}"))
    return variants


LENGTHS_EXAMPLE = "0.4/0.4/0.38/0.4"
"""Four ankle lengths as every command takes them (FL/FR/BL/BR): slashes, because the options
that take bodies (--morphologies, --morphology) are comma lists of bodies."""


def by_name(name: str) -> Morphology:
    """``standard``, a novel variant's name (``FR-0.36``), or four lengths ``0.4/0.4/0.38/0.4``
    (or ``0.4,0.4,0.38,0.4``), in ASCII digits."""
    known = {m.name: m for m in [standard(), *novel()]}
    if name in known:
        return known[name]
    try:
        lengths = [parse_float(part) for part in name.replace("/", ",").split(",")]
    except ValueError:
        raise ValueError(
            f"unknown morphology {shown(name)}: use 'standard', a novel name such as 'FL-0.35', "
            f"or four ankle lengths (FL/FR/BL/BR) such as '{LENGTHS_EXAMPLE}'"
        ) from None
    return Morphology.from_lengths(lengths)


@lru_cache(maxsize=1)
def _base_xml() -> str:
    return resources.files("antmorph").joinpath("assets", _ASSET).read_text()


def spec(morphology: Morphology | None = None) -> mujoco.MjSpec:
    """The editable MjSpec of a body, its ankle capsules set to the morphology's lengths."""
    morphology = morphology or standard()
    model_spec = mujoco.MjSpec.from_string(_base_xml())
    for geom_name, length in zip(ANKLE_GEOMS, morphology.ankles):
        geom = model_spec.geom(geom_name)
        far_end = np.asarray(geom.fromto[3:6], dtype=float)
        # Keep the capsule's direction (the leg's diagonal), scale its extent to the new length.
        direction = far_end / np.abs(far_end).max()
        geom.fromto = np.concatenate([geom.fromto[:3], direction * length])
    return model_spec


ANKLE_JOINTS = ("ankle_1", "ankle_2", "ankle_3", "ankle_4")

AXIS_QUIRK_ARMATURE = math.sqrt(2.0) - 1.0
"""pybullet keeps the ankle axes unnormalised (length √2): the link turns at √2·q̇ while its pose
advances at q̇. Its dynamics equal a normalised joint with the torque divided by √2 (the ankle
motors' gear in ant.xml) and (√2 − 1) x the link's inertia about the axis as armature
(docs/port.md, "Unnormalised ankle axes")."""


def build(morphology: Morphology | None = None, port_version: int = PORT_VERSION) -> mujoco.MjModel:
    """Compile the body: masses, inertias and the ankle armature follow the edited geometry."""
    check_port_version(port_version)
    model_spec = spec(morphology)
    if port_version >= 2:
        _set_bullet_inertias(model_spec)
    model = model_spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for joint_name in ANKLE_JOINTS:
        joint = model.joint(joint_name)
        model.dof_armature[joint.dofadr[0]] = AXIS_QUIRK_ARMATURE * _inertia_about_joint(
            model, data, joint.id
        )
    return model


def check_port_version(port_version: int) -> None:
    if port_version not in PORT_VERSIONS:
        known = ", ".join(f"{v} ({text})" for v, text in PORT_VERSIONS.items())
        raise ValueError(f"unknown port version {port_version!r}; this antmorph knows {known}")


def _set_bullet_inertias(model_spec: mujoco.MjSpec) -> None:
    """Give every leg link the inertia pybullet gives an MJCF link without <inertial>.

    pybullet takes the solid box of the link's compound-shape AABB, margin included, diagonal
    in the link frame (``btCompoundShape::calculateLocalInertia``): the capsules' products of
    inertia are lost and the legs are 1.7–2.2x heavier about their hinges than the exact
    capsules (docs/port.md, "Link inertias"). The torso, a single sphere at its link origin,
    keeps its exact inertia, as in Bullet. Mass and centre of mass stay those of the capsules.

    The inertias go into the spec before compiling: MuJoCo keeps each body's collision
    bounding volumes in its inertial frame, so inertias changed after compiling would silently
    lose contacts.
    """
    compiled = model_spec.compile()
    data = mujoco.MjData(compiled)
    mujoco.mj_kinematics(compiled, data)
    for body in model_spec.bodies[1:]:
        index = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_BODY, body.name)
        box = _aabb_box_inertia(compiled, data, index)
        body.explicitinertial = True
        body.mass = compiled.body_mass[index]
        body.ipos = compiled.body_ipos[index]
        if box is None:  # the torso
            body.iquat = compiled.body_iquat[index]
            body.inertia = compiled.body_inertia[index]
        else:
            body.iquat = (1.0, 0.0, 0.0, 0.0)  # diagonal in the link frame
            body.inertia = box
    model_spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO


def _aabb_box_inertia(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> np.ndarray | None:
    """Principal moments of the solid box spanning the body's capsules (plus Bullet's margin)
    in its own frame, or None for a single sphere at the body origin (the torso)."""
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
    if not geoms or model.geom_type[geoms[0]] == mujoco.mjtGeom.mjGEOM_SPHERE:
        return None
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    rotation = data.xmat[body].reshape(3, 3)
    for g in geoms:
        centre = rotation.T @ (data.geom_xpos[g] - data.xpos[body])
        axis = rotation.T @ data.geom_xmat[g].reshape(3, 3)[:, 2]
        radius = model.geom_size[g, 0]
        half = model.geom_size[g, 1] if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0
        for end in (centre + half * axis, centre - half * axis):
            lo, hi = np.minimum(lo, end - radius), np.maximum(hi, end + radius)
    x, y, z = hi - lo + 2 * BULLET_MARGIN
    return model.body_mass[body] / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])


def _inertia_about_joint(model: mujoco.MjModel, data: mujoco.MjData, joint_id: int) -> float:
    """Moment of inertia of a leaf body about its hinge axis through the joint anchor."""
    body = model.jnt_bodyid[joint_id]
    axis = data.xaxis[joint_id]
    rotation = data.ximat[body].reshape(3, 3)
    inertia_world = rotation @ np.diag(model.body_inertia[body]) @ rotation.T
    offset = data.xipos[body] - data.xanchor[joint_id]
    perpendicular = offset - axis * (offset @ axis)
    return float(
        axis @ inertia_world @ axis + model.body_mass[body] * perpendicular @ perpendicular
    )
