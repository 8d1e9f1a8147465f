"""Leg morphologies of the ant: the standard body, the paper's 30 novel variants, harsher bodies
beyond them, MjSpec edits.

A morphology is four ankle lengths, one per leg, and, for bodies beyond the paper's, per leg a
thigh length, a mass factor and a gear factor (every one at its standard value unless a body
changes it). The "ankle" is the lower-leg capsule (``*_ankle_geom``, ``fromto 0 0 0 ±L ±L 0`` in
its body frame); ``L`` is 0.4 on the standard body. Changing ``L`` moves the capsule's far end
along the same diagonal, so the segment is ``L·√2`` long, and the body's mass and inertia follow
the new geometry (density 1000). The thigh (``*_leg_geom``, ``L`` = 0.2) is edited the same way,
and the lower leg, which hangs at the thigh's far end, moves with it. A mass factor scales the
density of the leg's three capsules (so mass and inertia scale together); a gear factor scales
the leg's two motors; a leg whose gear factor is 0 is *lame*: present, passive, torqueless.

Parameters at their standard values change nothing in the model: every body the paper names
builds exactly the model it built before these parameters existed (tests/test_morphology.py).

The port is versioned (``PORT_VERSIONS``): a change to how the body moves is a change to results,
so every run stores the port version it was trained on and is replayed on that version.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, replace
from functools import lru_cache
from importlib import resources
from typing import Any

import mujoco
import numpy as np

from antmorph.errors import ConfigError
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

THIGH_GEOMS = ("left_leg_geom", "right_leg_geom", "back_leg_geom", "rightback_leg_geom")
"""The upper-leg capsule of each leg (between hip and ankle joint), in the order of ``LEGS``."""

FOOT_BODIES = ("front_left_foot", "front_right_foot", "left_back_foot", "right_back_foot")
"""The body of each lower leg: it sits at its thigh's far end, so a thigh edit moves it."""

LEG_GEOMS = (
    ("aux_1_geom", "left_leg_geom", "left_ankle_geom"),
    ("aux_2_geom", "right_leg_geom", "right_ankle_geom"),
    ("aux_3_geom", "back_leg_geom", "third_ankle_geom"),
    ("aux_4_geom", "rightback_leg_geom", "fourth_ankle_geom"),
)
"""Every capsule of each leg (hip stub, thigh, lower leg): what a mass factor makes heavier."""

LEG_MOTORS = (
    ("hip_1", "ankle_1"),
    ("hip_2", "ankle_2"),
    ("hip_3", "ankle_3"),
    ("hip_4", "ankle_4"),
)
"""Each leg's two motors: what a gear factor scales."""

STANDARD_THIGH = 0.2
"""Thigh length of the standard body (the fromto extent in x and in y, as for the ankle)."""

MAX_THIGH = 1.0
"""Longest thigh accepted: five times the standard, as for the ankle."""

STANDARD_FACTOR = 1.0
"""The mass and gear factor of a leg the body leaves as it is."""

MASS_FACTORS = (0.1, 5.0)
"""Lightest and heaviest leg accepted, as a factor of its standard mass: a massless leg would not
compile (MuJoCo needs mass behind every joint) and a much heavier one is no longer a leg."""

MAX_GEAR = 5.0
"""Strongest motors accepted, as a factor of the standard gear (250, and 250/√2 at the ankles);
0 is a lame leg."""

PARAMETERS = ("thighs", "masses", "gears")
"""The parameters beyond the ankles, in the order names and stored definitions list them; a
body keeps one only where it differs from the standard body (:attr:`Morphology.changes`)."""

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


PerLeg = tuple[float, float, float, float]
"""One value for each leg, in ``LEGS`` order (FL, FR, BL, BR)."""


def _every_leg(value: float) -> PerLeg:
    return (value, value, value, value)


_STANDARD_LEGS: dict[str, PerLeg] = {
    "thighs": _every_leg(STANDARD_THIGH),
    "masses": _every_leg(STANDARD_FACTOR),
    "gears": _every_leg(STANDARD_FACTOR),
}

_WHAT = {
    "ankles": ("ankle length", "ankle lengths"),
    "thighs": ("thigh length", "thigh lengths"),
    "masses": ("mass factor", "mass factors"),
    "gears": ("gear factor", "gear factors"),
}
"""How an error message calls one value and four values of each parameter."""

_RANGES = {
    "ankles": (0.0, MAX_ANKLE, False),
    "thighs": (0.0, MAX_THIGH, False),
    "masses": (*MASS_FACTORS, True),
    "gears": (0.0, MAX_GEAR, True),
}
"""(low, high, whether low itself is allowed) of each parameter; high always is."""


def _checked(parameter: str, values) -> tuple[float, ...]:
    """Four finite numbers within the parameter's range, as floats; a one-line ValueError that
    names the leg and the range otherwise."""
    one, four = _WHAT[parameter]
    values = tuple(values)
    if len(values) != len(LEGS):
        raise ConfigError(
            f"a morphology needs {len(LEGS)} {four} (FL, FR, BL, BR), got {len(values)}"
        )
    low, high, closed = _RANGES[parameter]
    for leg, value in zip(LEGS, values):
        if not isinstance(value, (int, float, np.floating, np.integer)):
            raise ConfigError(f"{one} of {leg} must be a number, got {shown(value)}")
        above = value >= low if closed else value > low
        if not math.isfinite(value) or not above or value > high:
            interval = f"{'[' if closed else '('}{low:g}, {high}]"
            raise ConfigError(f"{one} of {leg} must be in {interval}, got {shown(value)}")
    return tuple(float(x) + 0.0 for x in values)  # + 0.0: a gear of -0.0 is the lame leg's 0.0


@dataclass(frozen=True)
class Morphology:
    """Four ankle lengths (FL, FR, BL, BR) and a stable name; per leg, optionally, a thigh
    length, a mass factor and a gear factor (0: a lame leg), each standard by default."""

    ankles: PerLeg  # any four numbers given: checked, and kept as floats (__post_init__)
    name: str
    thighs: PerLeg = _STANDARD_LEGS["thighs"]
    masses: PerLeg = _STANDARD_LEGS["masses"]
    gears: PerLeg = _STANDARD_LEGS["gears"]

    def __post_init__(self) -> None:
        for parameter in ("ankles", *PARAMETERS):
            object.__setattr__(self, parameter, _checked(parameter, getattr(self, parameter)))

    @property
    def changes(self) -> dict[str, tuple[float, ...]]:
        """The parameters beyond the ankles that differ from the standard body's, in
        ``PARAMETERS`` order: empty for the standard body and for the paper's 30."""
        return {p: getattr(self, p) for p in PARAMETERS if getattr(self, p) != _STANDARD_LEGS[p]}

    @property
    def parameters_text(self) -> str | None:
        """:attr:`changes` as compact JSON (what the store keeps beside the ankles), or None."""
        changes = self.changes
        if not changes:
            return None
        return json.dumps({p: list(v) for p, v in changes.items()}, separators=(",", ":"))

    @property
    def key(self) -> tuple:
        """What identifies the body: its ankles, then, for a body beyond the paper's, the text of
        its other parameters. For every ankles-only body it is ``ankles`` itself, so that the
        seeds and stored episodes of those bodies are what they always were."""
        text = self.parameters_text
        return self.ankles if text is None else (*self.ankles, text)

    @property
    def lame(self) -> tuple[str, ...]:
        """The legs whose motors are off (gear factor 0)."""
        return tuple(leg for leg, gear in zip(LEGS, self.gears) if gear == 0)

    @classmethod
    def from_lengths(cls, ankles, name: str | None = None) -> Morphology:
        """A morphology with any per-leg lengths; the name defaults to the lengths themselves."""
        ankles = tuple(ankles)
        morphology = cls(ankles, name or "custom")
        if name is None:
            label = "-".join(f"{leg}{length:g}" for leg, length in zip(LEGS, morphology.ankles))
            morphology = cls(morphology.ankles, label)
        return morphology

    @classmethod
    def from_stored(
        cls, ankles, name: str, parameters: dict | str | None = None, what: str = "body"
    ) -> Morphology:
        """A body as the store keeps it: ankles, name, and the parameters beyond the ankles
        (a dict, or :attr:`parameters_text`; None for an ankles-only body). A parameter this
        antmorph does not know is refused, never dropped: it would be another body."""
        if isinstance(parameters, str):
            parameters = json.loads(parameters)
        parameters = dict(parameters or {})
        unknown = sorted(set(parameters) - set(PARAMETERS))
        if unknown:
            raise ConfigError(
                f"{what} {shown(name)} has parameters this antmorph does not know: "
                f"{', '.join(unknown)} (it knows {', '.join(PARAMETERS)})"
            )
        return cls(tuple(ankles), name, **{p: tuple(v) for p, v in parameters.items()})

    @property
    def reduction(self) -> float:
        """How much the shortest ankle lost against the standard (0 for the standard body)."""
        return round(STANDARD_ANKLE - min(self.ankles), 10)

    def build(self, port_version: int = PORT_VERSION) -> mujoco.MjModel:
        """The compiled MuJoCo model of this body."""
        return build(self, port_version)


def standard() -> Morphology:
    """The body the paper trains on: every ankle 0.4."""
    return Morphology(_every_leg(STANDARD_ANKLE), "standard")


def novel() -> list[Morphology]:
    """The paper's 30 unseen bodies: 6 leg sets x 5 reduced lengths, in a stable order.

    Names read like ``FL-0.35`` or ``FL+BR-0.37``.
    """
    variants = []
    for legs in NOVEL_LEG_SETS:
        for length in NOVEL_LENGTHS:
            fl, fr, bl, br = (length if leg in legs else STANDARD_ANKLE for leg in LEGS)
            variants.append(Morphology((fl, fr, bl, br), f"{'+'.join(legs)}-{length:.2f}"))
    return variants


HARSH_BODIES = (
    "FL-0.30",
    "FL-0.20",
    "FL+BR-0.30",
    "FL+BR-0.20",
    "FL+FR+BL+BR-0.20",
    "thigh-FL-0.10",
    "thigh-FL-0.30",
    "thigh-FL+FR+BL+BR-0.30",
    "mass-FL-2",
    "mass-FL+BR-2",
    "gear-FL-0.5",
    "gear-FL+BR-0.5",
    "lame-FL",
    "lame-BR",
)
"""The harsher bodies beyond the paper's 30 (docs/bodies.md), in a stable order: ankles cut
further (to 0.30 and 0.20, on one leg, a diagonal pair and all four), a thigh halved or made
half as long again (one leg; all four), legs twice as heavy, motors at half strength, and a
lame leg in front and at the back. Protocol ``harsh`` is defined by this tuple: never edit it;
a new set of bodies is a new tuple under a new protocol name."""


def harsh() -> list[Morphology]:
    """The bodies of :data:`HARSH_BODIES`, each named as it is written there."""
    return [by_name(name) for name in HARSH_BODIES]


LENGTHS_EXAMPLE = "0.4/0.4/0.38/0.4"
"""Four ankle lengths as every command takes them (FL/FR/BL/BR): slashes, because the options
that take bodies (--morphologies, --morphology) are comma lists of bodies."""

CHANGE_KINDS = {"thigh": "thighs", "mass": "masses", "gear": "gears"}
"""The word before the legs in a change's name (``thigh-FL-0.30``), and the parameter it sets;
a change without one (``FL-0.35``) sets ankle lengths, as the paper's names do."""

LAME = "lame"
"""``lame-FL``: the leg's motors at gear 0 (the same body as ``gear-FL-0``, named so)."""

CHANGE_SEPARATOR = "_"
"""Joins the changes of a body that makes several (``FL-0.30_lame-BR``)."""

_DEFAULTS = {"ankles": STANDARD_ANKLE, "thighs": STANDARD_THIGH}


def bodies(names: Iterable[str]) -> list[Morphology]:
    """Bodies by name, in order: ``standard``, ``novel`` (all 30), ``harsh`` (the 14 harsher
    ones) or any name :func:`by_name` takes; what ``--morphologies`` and ``morphologies=`` list."""
    groups = {"novel": novel, "harsh": harsh}
    chosen: list[Morphology] = []
    for name in names:
        chosen.extend(groups[name]() if name in groups else [by_name(name)])
    return chosen


def by_name(name: str) -> Morphology:
    """``standard``, a novel variant's name (``FR-0.36``), changes to the standard body
    (``FL-0.25``, ``thigh-FL-0.30``, ``mass-FL-2``, ``gear-FL+BR-0.5``, ``lame-FL``; several
    joined by ``_``), or four lengths ``0.4/0.4/0.38/0.4`` (or ``0.4,0.4,0.38,0.4``), in ASCII
    digits. A body made of changes is named as :func:`label` names it."""
    known = {m.name: m for m in [standard(), *novel()]}
    if name in known:
        return known[name]
    try:
        lengths = [parse_float(part) for part in name.replace("/", ",").split(",")]
    except ValueError:
        pass
    else:
        return Morphology.from_lengths(lengths)
    parsed = [_parse_change(name, part) for part in name.split(CHANGE_SEPARATOR)]
    changes = [change for change in parsed if change is not None]
    if len(changes) != len(parsed):
        raise ConfigError(
            f"unknown morphology {shown(name)}: use 'standard', a novel name such as 'FL-0.35', "
            "changes such as 'thigh-FL-0.30', 'mass-FL-2', 'gear-FL+BR-0.5' or 'lame-FL' "
            f"(several joined by '{CHANGE_SEPARATOR}'), or four ankle lengths (FL/FR/BL/BR) "
            f"such as '{LENGTHS_EXAMPLE}'"
        )
    values: dict[str, Any] = {  # lists of four, each changed in place; Morphology checks them
        p: list(_STANDARD_LEGS.get(p, standard().ankles)) for p in ("ankles", *PARAMETERS)
    }
    given: set[tuple[str, str]] = set()
    for parameter, legs, value in changes:
        for leg in legs:
            if (parameter, leg) in given:
                raise ConfigError(
                    f"morphology {shown(name)} sets the {_WHAT[parameter][0]} of {leg} twice"
                )
            given.add((parameter, leg))
            values[parameter][LEGS.index(leg)] = value
    try:
        body = Morphology(name="custom", **values)
    except ValueError as error:
        raise ConfigError(f"morphology {shown(name)}: {error}") from None
    return standard() if body.key == standard().key else replace(body, name=label(body))


def _parse_change(name: str, text: str) -> tuple[str, tuple[str, ...], float] | None:
    """(parameter, legs, value) of one change (``thigh-FL+BR-0.30``), or None when ``text``
    does not read as one."""
    parts = text.split("-")
    if len(parts) == 2 and parts[0] == LAME:
        parameter, legs, value = "gears", parts[1], "0"
    elif len(parts) == 3 and parts[0] in CHANGE_KINDS:
        parameter, legs, value = CHANGE_KINDS[parts[0]], parts[1], parts[2]
    elif len(parts) == 2:
        parameter, legs, value = "ankles", parts[0], parts[1]
    else:
        return None
    named = tuple(legs.split("+"))
    if not all(leg in LEGS for leg in named):
        return None
    if len(set(named)) != len(named):
        raise ConfigError(f"morphology {shown(name)} names a leg twice in {shown(text)}")
    try:
        return parameter, named, parse_float(value)
    except ValueError:
        return None


def label(morphology: Morphology) -> str:
    """The name of a body as its changes to the standard body, which :func:`by_name` reads back
    to the same body: ``standard``, ``FL+BR-0.35`` (the paper's names), ``thigh-FL-0.30``,
    ``mass-FL-2``, ``gear-FL-0.5``, ``lame-FL``, ``FL-0.30_lame-BR``. Legs with the same value
    share a change; lengths show two decimals, factors as few as they need, and any value
    more digits where it has them."""
    changes = []
    for parameter, prefix in (("ankles", ""), *((p, f"{k}-") for k, p in CHANGE_KINDS.items())):
        values = getattr(morphology, parameter)
        standard_value = _DEFAULTS.get(parameter, STANDARD_FACTOR)
        for value in dict.fromkeys(v for v in values if v != standard_value):
            legs = "+".join(leg for leg, v in zip(LEGS, values) if v == value)
            if parameter == "gears" and value == 0:
                changes.append(f"{LAME}-{legs}")
            elif parameter in _DEFAULTS:
                changes.append(f"{prefix}{legs}-{_decimals(value, 2)}")
            else:
                changes.append(f"{prefix}{legs}-{_decimals(value, 0)}")
    return CHANGE_SEPARATOR.join(changes) or "standard"


def _decimals(value: float, least: int) -> str:
    """``value`` with at least ``least`` decimals (none: as ``g`` writes it), and every digit
    it needs to read back exactly."""
    text = f"{value:.{least}f}" if least else f"{value:g}"
    return text if float(text) == value else repr(value)


@lru_cache(maxsize=1)
def _base_xml() -> str:
    return resources.files("antmorph").joinpath("assets", _ASSET).read_text()


def spec(morphology: Morphology | None = None) -> mujoco.MjSpec:
    """The editable MjSpec of a body, its ankle capsules set to the morphology's lengths, and
    its thighs, leg densities and motor gears edited where the morphology changes them (a
    standard value edits nothing: the file's own numbers stay, bit for bit)."""
    morphology = morphology or standard()
    model_spec = mujoco.MjSpec.from_string(_base_xml())
    for geom_name, length in zip(ANKLE_GEOMS, morphology.ankles):
        _set_length(model_spec.geom(geom_name), length)
    for leg, length in enumerate(morphology.thighs):
        if length != STANDARD_THIGH:
            # The lower leg hangs at the thigh's far end: it moves with it, unchanged.
            model_spec.body(FOOT_BODIES[leg]).pos = _set_length(
                model_spec.geom(THIGH_GEOMS[leg]), length
            )
    for leg, factor in enumerate(morphology.masses):
        if factor != STANDARD_FACTOR:
            for geom_name in LEG_GEOMS[leg]:
                geom = model_spec.geom(geom_name)
                geom.density = geom.density * factor  # MuJoCo derives mass and inertia from it
    for leg, factor in enumerate(morphology.gears):
        if factor != STANDARD_FACTOR:
            for motor in LEG_MOTORS[leg]:
                actuator = model_spec.actuator(motor)
                actuator.gear = [actuator.gear[0] * factor, *actuator.gear[1:]]
    return model_spec


def _set_length(geom: mujoco.MjsGeom, length: float) -> np.ndarray:
    """Move a leg capsule's far end to ``length`` along its diagonal (the capsule keeps its
    direction and start); the new far end."""
    far_end = np.asarray(geom.fromto[3:6], dtype=float)
    direction = far_end / np.abs(far_end).max()
    geom.fromto = np.concatenate([geom.fromto[:3], direction * length])
    return direction * length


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
        raise ConfigError(f"unknown port version {port_version!r}; this antmorph knows {known}")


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
