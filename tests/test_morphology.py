"""The standard body, the 30 novel variants, and what an ankle edit changes in the model."""

import math

import numpy as np
import pytest

from antmorph.env import morphology as morph

DENSITY = 1000.0
RADIUS = 0.08


def capsule_mass(length: float) -> float:
    """Mass of an ankle capsule whose fromto spans ``length`` in x and in y."""
    segment = length * math.sqrt(2.0)
    return DENSITY * (math.pi * RADIUS**2 * segment + 4.0 / 3.0 * math.pi * RADIUS**3)


def test_standard_body_weighs_what_pybullet_simulates():
    model = morph.build(morph.standard())
    assert model.body_mass.sum() == pytest.approx(182.176, abs=1e-3)
    assert model.nu == 8 and model.nq == 15


def test_thirty_novel_variants_are_distinct_with_unique_stable_names():
    variants = morph.novel()
    assert len(variants) == 30
    assert len({v.name for v in variants}) == 30
    assert len({v.ankles for v in variants}) == 30
    assert variants[0].name == "FL-0.39" and variants[-1].name == "FL+BR-0.35"
    assert morph.by_name("FL+BR-0.35").ankles == (0.35, 0.4, 0.4, 0.35)
    assert morph.by_name("FR-0.36").ankles == (0.4, 0.36, 0.4, 0.4)
    assert all(v.ankles != morph.standard().ankles for v in variants)


@pytest.mark.parametrize("leg", range(4))
def test_an_ankle_length_changes_that_geom_and_body_mass_and_nothing_else(leg):
    standard = morph.build(morph.standard())
    ankles = [0.4] * 4
    ankles[leg] = 0.35
    edited = morph.build(morph.Morphology.from_lengths(ankles))
    geom = standard.geom(morph.ANKLE_GEOMS[leg]).id
    body = standard.geom_bodyid[geom]

    assert edited.geom_size[geom, 1] == pytest.approx(0.35 * math.sqrt(2) / 2)
    assert standard.body_mass[body] == pytest.approx(capsule_mass(0.4))
    assert edited.body_mass[body] == pytest.approx(capsule_mass(0.35))

    others = np.arange(standard.nbody) != body
    np.testing.assert_array_equal(edited.body_mass[others], standard.body_mass[others])
    np.testing.assert_array_equal(edited.body_inertia[others], standard.body_inertia[others])
    other_geoms = np.arange(standard.ngeom) != geom
    np.testing.assert_array_equal(edited.geom_size[other_geoms], standard.geom_size[other_geoms])
    np.testing.assert_array_equal(edited.geom_pos[other_geoms], standard.geom_pos[other_geoms])
    np.testing.assert_array_equal(edited.body_pos, standard.body_pos)
    np.testing.assert_array_equal(edited.jnt_range, standard.jnt_range)
    np.testing.assert_array_equal(edited.actuator_gear, standard.actuator_gear)
    # The ankle's axis-quirk armature is (√2 − 1) x its inertia about the axis: it follows the
    # geometry of that leg only.
    dof = standard.jnt_dofadr[standard.joint(morph.ANKLE_JOINTS[leg]).id]
    changed = np.flatnonzero(edited.dof_armature != standard.dof_armature)
    assert changed.tolist() == [dof]
    assert edited.dof_armature[dof] < standard.dof_armature[dof]


@pytest.mark.parametrize(
    "ankles",
    [
        (0.4, 0.4, 0.4, 0.0),
        (0.4, -0.1, 0.4, 0.4),
        (0.4, float("nan"), 0.4, 0.4),
        (0.4, 0.4, float("inf"), 0.4),
        (0.4, 0.4, 0.4, 50.0),
        (0.4, 0.4, 0.4),
        (0.4,) * 5,
        (0.4, "long", 0.4, 0.4),
    ],
)
def test_impossible_morphologies_raise_a_clear_value_error(ankles):
    with pytest.raises(ValueError, match="ankle length"):
        morph.Morphology.from_lengths(ankles)


def test_unknown_morphology_names_raise():
    with pytest.raises(ValueError, match="unknown morphology"):
        morph.by_name("FL-0.3x")
