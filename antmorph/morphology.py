"""Leg morphologies of the ant: the standard body, the paper's 30 novel variants, MjSpec edits.

A morphology is four ankle lengths, one per leg. The "ankle" is the lower-leg capsule
(``*_ankle_geom``, ``fromto 0 0 0 ±L ±L 0`` in its body frame); ``L`` is 0.4 on the standard body.
Changing ``L`` moves the capsule's far end along the same diagonal, so the segment is ``L·√2``
long, and MuJoCo recomputes that body's mass and inertia from the new geometry (density 1000).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import mujoco
import numpy as np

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
                raise ValueError(f"ankle length of {leg} must be a number, got {length!r}")
            if not math.isfinite(length) or length <= 0 or length > MAX_ANKLE:
                raise ValueError(
                    f"ankle length of {leg} must be in (0, {MAX_ANKLE}], got {length!r}"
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

    def build(self) -> mujoco.MjModel:
        """The compiled MuJoCo model of this body."""
        return build(self)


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


def by_name(name: str) -> Morphology:
    """``standard``, a novel variant's name (``FR-0.36``), or four lengths ``0.4,0.4,0.38,0.4``."""
    known = {m.name: m for m in [standard(), *novel()]}
    if name in known:
        return known[name]
    try:
        lengths = [float(part) for part in name.split(",")]
    except ValueError:
        raise ValueError(
            f"unknown morphology {name!r}: use 'standard', a novel name such as 'FL-0.35', "
            "or four ankle lengths such as '0.4,0.4,0.38,0.4'"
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


def build(morphology: Morphology | None = None) -> mujoco.MjModel:
    """Compile the body: masses, inertias and the ankle armature follow the edited geometry."""
    model = spec(morphology).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for joint_name in ANKLE_JOINTS:
        joint = model.joint(joint_name)
        model.dof_armature[joint.dofadr[0]] = AXIS_QUIRK_ARMATURE * _inertia_about_joint(
            model, data, joint.id
        )
    return model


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
