"""Harsher bodies beyond the paper's 30: thighs, leg masses, motor gears and lame legs, named,
built, stored and scored under protocols ``harsh`` and ``harsh-quick`` (docs/bodies.md).

Every body the paper names must build the model it built before these parameters existed: the
digests below were recorded with antmorph at commit cc96cae, before the parameters were added.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import TRAINED_EVALUATION, assert_one_error_line

from antmorph.env import morphology as morph
from antmorph.env.physics import AntPhysics
from antmorph.evolution import evaluation
from antmorph.evolution.evaluation import (
    HARSH,
    HARSH_QUICK,
    PAPER,
    QUICK,
    EvaluationProtocol,
    episode_seed,
    task_for,
)
from antmorph.store import EvaluationEpisode, RunStore

DENSITY = 1000.0
RADIUS = 0.08
TORSO_RADIUS = 0.25

SCHEMA5 = Path(__file__).parent / "data" / "schema5.sqlite"

LEG_BODIES = (
    ("front_left_leg", "aux_1", "front_left_foot"),
    ("front_right_leg", "aux_2", "front_right_foot"),
    ("left_back_leg", "aux_3", "left_back_foot"),
    ("right_back_leg", "aux_4", "right_back_foot"),
)
"""Per leg: the body of its hip stub, of its thigh, of its lower leg (ant.xml)."""

BEFORE = {
    # name: (sha256 of spec(...).to_xml(), digest of every array of the port-1 model, port 2)
    "standard": (
        "bbb88788b3450509d688f4708309c91387e78045747e1e0c0b7d7c5f432048db",
        "b546939976c5216723fb2a217d22e920ffe897655974735ec74bfb31fa80e811",
        "91e1c3d562bec8af77eda529d596e5ed1b6ec2c7da9358395cfb5a2b0d8156ec",
    ),
    "FL+BR-0.35": (
        "40e92067f8aa75f88c5477362811631cd03d25a671a326a6669b2ef3ac709d38",
        "0caad709e696718b4f740fec7e64bde715347d888116078788e987e6cd468d3c",
        "282cfa3c2f4f7591c3d70d85a9a4d033d4404279efa3772544d124c627a3f049",
    ),
    "BL-0.39": (
        "234beb0247c21cb8c94fd25841ec77c5a9d4c3b3fec1cc453d0001f41cab8046",
        "6038389ed8e47d40591cdde2a448fd41b7bd2d382fab2c78c69f7e71f645034c",
        "9762fe1fdff9ed3d91fb95d13fc62206e91d56bff02bce5d06764c82e7fe50cf",
    ),
    "FR-0.36": (
        "5cf585995d228df89e94776c300f6b4f09e3956f29840d7f586bd248041e2df0",
        "e84a7ae1025d9d9bf770fd6ac81416a51f6db9f3f150e91b62cd9f4097c8aa17",
        "8910e29c34dc325194e26a15e2b98399ddf26f960dd4b42019494be91a932f9b",
    ),
}

SEEDS_BEFORE = {  # episode_seed(7, body, e) for e = 0, 3, at commit cc96cae
    "standard": [2538758647, 2959722081],
    "FL-0.35": [304524185, 4025886653],
    "FL+BR-0.35": [4055429139, 4250059413],
    "BL-0.39": [1254109507, 2574722200],
}

DEFINITIONS_BEFORE = {  # sha256 of json.dumps(definition, sort_keys=True) at commit cc96cae
    "paper": "e9d431844f7b48962be2add6576b399a789bd0325cd970bdaec1007443397424",
    "quick": "e829f4bd9a929ab0d6ff74774ad2914c86b713c75267893f179664dc5ff594c4",
}

HARSH_DEFINITIONS = {  # as first named (62fea90): a name never changes meaning
    "harsh": "ec3f5465156c47e01ab83b565078e49216538968c52042296ee1a9d702120d50",
    "harsh-quick": "b3f414a0ebc36a5553670c11935abb408220e165cb7d69090ed3703d1699fcee",
}


def model_digest(model: mujoco.MjModel) -> str:
    """sha256 over every array of a compiled model, by attribute name."""
    digest = hashlib.sha256()
    for name in sorted(dir(model)):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:
            continue
        if isinstance(value, np.ndarray):
            digest.update(name.encode())
            digest.update(np.ascontiguousarray(value).tobytes())
    return digest.hexdigest()


def capsule_mass(length: float, density: float = DENSITY) -> float:
    """A leg capsule whose fromto spans ``length`` in x and in y: cylinder plus two half balls."""
    segment = length * math.sqrt(2.0)
    return density * (math.pi * RADIUS**2 * segment + 4.0 / 3.0 * math.pi * RADIUS**3)


def leg_masses(model: mujoco.MjModel) -> list[list[float]]:
    """Per leg, the masses of its hip-stub, thigh and lower-leg bodies."""
    return [[float(model.body(name).mass[0]) for name in leg] for leg in LEG_BODIES]


def expected_leg(thigh: float, ankle: float, factor: float = 1.0) -> list[float]:
    """Hip stub (0.2 long, never changed), thigh and lower leg, at density 1000 x factor."""
    density = DENSITY * factor
    return [capsule_mass(0.2, density), capsule_mass(thigh, density), capsule_mass(ankle, density)]


TORSO_MASS = DENSITY * 4.0 / 3.0 * math.pi * TORSO_RADIUS**3


# -- the bodies the paper names are what they were ------------------------------------------------


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_the_papers_bodies_build_the_model_they_built_before_these_parameters(name):
    body = morph.by_name(name)
    xml, port1, port2 = BEFORE[name]
    assert hashlib.sha256(morph.spec(body).to_xml().encode()).hexdigest() == xml
    assert model_digest(morph.build(body, 1)) == port1
    assert model_digest(morph.build(body, 2)) == port2
    spelled_out = morph.Morphology(
        body.ankles, body.name, thighs=(0.2,) * 4, masses=(1.0,) * 4, gears=(1,) * 4
    )
    assert spelled_out == body and model_digest(spelled_out.build(2)) == port2


def test_the_papers_bodies_keep_their_keys_seeds_and_stored_definitions():
    for body in [morph.standard(), *morph.novel()]:
        assert body.changes == {} and body.parameters_text is None and body.key == body.ankles
    for name, seeds in SEEDS_BEFORE.items():
        assert [episode_seed(7, morph.by_name(name), e) for e in (0, 3)] == seeds
    for protocol in (PAPER, QUICK):
        text = json.dumps(protocol.definition, sort_keys=True).encode()
        assert hashlib.sha256(text).hexdigest() == DEFINITIONS_BEFORE[protocol.name]
        assert all(set(b) == {"name", "ankles", "task"} for b in protocol.definition["bodies"])
        assert EvaluationProtocol.from_definition(protocol.name, protocol.definition) == protocol


# -- geometry and masses in the compiled model ----------------------------------------------------


@pytest.mark.parametrize("port_version", [1, 2])
def test_every_harsh_body_has_the_geometry_and_masses_its_parameters_say(port_version):
    standard = morph.build(morph.standard(), port_version)
    for body in morph.harsh():
        model = morph.build(body, port_version)
        for leg in range(4):
            thigh, ankle = body.thighs[leg], body.ankles[leg]
            thigh_geom = model.geom(morph.THIGH_GEOMS[leg])
            ankle_geom = model.geom(morph.ANKLE_GEOMS[leg])
            # capsule half-lengths: a fromto spanning L in x and y is L·√2 long
            assert thigh_geom.size[1] == pytest.approx(thigh * math.sqrt(2) / 2, abs=1e-12)
            assert ankle_geom.size[1] == pytest.approx(ankle * math.sqrt(2) / 2, abs=1e-12)
            foot = model.body(morph.FOOT_BODIES[leg]).pos
            np.testing.assert_allclose(np.abs(foot), [thigh, thigh, 0.0], atol=1e-12)
            expected = expected_leg(thigh, ankle, body.masses[leg])
            np.testing.assert_allclose(leg_masses(model)[leg], expected, rtol=1e-12)
        total = TORSO_MASS + sum(
            sum(expected_leg(t, a, f)) for t, a, f in zip(body.thighs, body.ankles, body.masses)
        )
        assert model.body_mass.sum() == pytest.approx(total, rel=1e-12), body.name
        # nothing else changes: joints, their ranges, the torso
        np.testing.assert_array_equal(model.jnt_range, standard.jnt_range)
        assert model.body("torso").mass[0] == standard.body("torso").mass[0]
        assert (model.nq, model.nv, model.nu, model.nbody) == (15, 14, 8, standard.nbody)


def test_masses_follow_geometry_by_hand():
    """The numbers docs/bodies.md states, from the capsule formula."""
    assert round(TORSO_MASS, 2) == 65.45
    assert sum(expected_leg(0.2, 0.4)) == pytest.approx(29.18, abs=0.01)
    thigh = morph.build(morph.by_name("thigh-FL-0.30"))
    assert thigh.body("aux_1").mass[0] == pytest.approx(capsule_mass(0.3), rel=1e-12)
    assert thigh.body("aux_1").mass[0] - capsule_mass(0.2) == pytest.approx(
        DENSITY * math.pi * RADIUS**2 * 0.1 * math.sqrt(2), rel=1e-9
    )  # a longer thigh is heavier by its extra cylinder alone
    assert thigh.body_mass.sum() == pytest.approx(185.02, abs=0.01)
    assert morph.build(morph.by_name("mass-FL+BR-2")).body_mass.sum() == pytest.approx(
        240.54, abs=0.01
    )
    assert morph.build(morph.by_name("FL+FR+BL+BR-0.20")).body_mass.sum() == pytest.approx(
        159.43, abs=0.01
    )


def test_a_mass_factor_scales_mass_inertia_and_the_ankle_armature_of_that_leg_alone():
    standard, heavy = morph.build(morph.standard()), morph.build(morph.by_name("mass-FL-2"))
    fl = [standard.body(name).id for name in LEG_BODIES[0]]
    others = np.setdiff1d(np.arange(standard.nbody), fl)
    np.testing.assert_allclose(heavy.body_mass[fl], 2 * standard.body_mass[fl], rtol=1e-12)
    np.testing.assert_allclose(heavy.body_inertia[fl], 2 * standard.body_inertia[fl], rtol=1e-12)
    np.testing.assert_array_equal(heavy.body_mass[others], standard.body_mass[others])
    np.testing.assert_array_equal(heavy.geom_size, standard.geom_size)
    dof = standard.joint("ankle_1").dofadr[0]
    assert heavy.dof_armature[dof] == pytest.approx(2 * standard.dof_armature[dof], rel=1e-12)
    changed = np.flatnonzero(heavy.dof_armature != standard.dof_armature)
    assert changed.tolist() == [dof]


def test_a_gear_factor_scales_that_legs_two_motors_alone():
    standard, weak = morph.build(morph.standard()), morph.build(morph.by_name("gear-FL+BR-0.5"))
    expected = standard.actuator_gear.copy()
    for motor in (*morph.LEG_MOTORS[0], *morph.LEG_MOTORS[3]):
        expected[standard.actuator(motor).id, 0] *= 0.5
    np.testing.assert_array_equal(weak.actuator_gear, expected)
    assert weak.actuator("hip_1").gear[0] == 125.0
    assert weak.actuator("ankle_4").gear[0] == pytest.approx(250 / math.sqrt(2) / 2, rel=1e-6)
    np.testing.assert_array_equal(weak.body_mass, standard.body_mass)
    np.testing.assert_array_equal(weak.dof_armature, standard.dof_armature)


def _run(body: morph.Morphology, action: np.ndarray, steps: int = 40) -> tuple[np.ndarray, ...]:
    """qpos after ``steps`` control steps of one constant action, from the same start."""
    physics = AntPhysics.from_morphology(body)
    physics.set_joint_angles(np.full(8, 0.05))
    physics.reset_ratchet()
    physics.after_reset()
    physics.data.ctrl[:] = action
    for _ in range(steps):
        physics.step()
    return physics.data.qpos.copy(), physics.data.qfrc_actuator.copy()


def test_a_lame_leg_gives_no_torque_whatever_it_is_told():
    lame = morph.by_name("lame-FL")
    assert lame.lame == ("FL",) and lame.gears == (0.0, 1.0, 1.0, 1.0)
    model = lame.build()
    fl_dofs = [model.joint(j).dofadr[0] for j in ("hip_1", "ankle_1")]
    push = np.ones(8)
    other = push.copy()
    other[[0, 1]] = -1.0  # the lame leg's two actions only
    qpos, force = _run(lame, push)
    again, _ = _run(lame, other)
    np.testing.assert_array_equal(qpos, again)  # its actions change nothing, bit for bit
    others = [dof for dof in range(6, model.nv) if dof not in fl_dofs]  # past the free joint
    assert np.all(force[fl_dofs] == 0.0) and np.all(force[others] != 0.0)
    # the same two actions on the standard body do move it
    assert not np.array_equal(_run(morph.standard(), push)[0], _run(morph.standard(), other)[0])
    # the leg is still there: it weighs, collides and is observed as before
    standard = morph.build(morph.standard())
    np.testing.assert_array_equal(model.body_mass, standard.body_mass)
    np.testing.assert_array_equal(model.geom_size, standard.geom_size)
    assert morph.by_name("gear-FL-0") == lame


# -- names ----------------------------------------------------------------------------------------


def test_harsh_names_read_back_to_the_same_body_and_are_unique():
    bodies = morph.harsh()
    assert [b.name for b in bodies] == list(morph.HARSH_BODIES)
    assert len({b.name for b in bodies}) == len({b.key for b in bodies}) == 14
    paper = {b.key for b in [morph.standard(), *morph.novel()]}
    assert not paper & {b.key for b in bodies}
    for body in [morph.standard(), *morph.novel(), *bodies]:
        assert morph.label(body) == body.name
        assert morph.by_name(body.name) == body


@pytest.mark.parametrize(
    ("name", "canonical", "changes"),
    [
        ("FL-0.25", "FL-0.25", {}),
        ("BR+FL-0.225", "FL+BR-0.225", {}),  # legs in LEGS order, every digit kept
        ("thigh-BL-0.3", "thigh-BL-0.30", {"thighs": (0.2, 0.2, 0.3, 0.2)}),
        ("mass-FR-0.5", "mass-FR-0.5", {"masses": (1.0, 0.5, 1.0, 1.0)}),
        ("gear-FL+FR-2", "gear-FL+FR-2", {"gears": (2.0, 2.0, 1.0, 1.0)}),
        ("gear-BL-0", "lame-BL", {"gears": (1.0, 1.0, 0.0, 1.0)}),
        (
            "lame-BR_FL-0.30_thigh-FR-0.15",
            "FL-0.30_thigh-FR-0.15_lame-BR",
            {"thighs": (0.2, 0.15, 0.2, 0.2), "gears": (1.0, 1.0, 1.0, 0.0)},
        ),
        ("FR-0.40", "standard", {}),  # a change to the standard value is no change
    ],
)
def test_changes_parse_to_one_canonical_name_that_parses_back(name, canonical, changes):
    body = morph.by_name(name)
    assert body.name == canonical and body.changes == changes
    assert morph.by_name(canonical) == body
    assert morph.label(body) == canonical


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("thigh-FL-5", "morphology 'thigh-FL-5': thigh length of FL must be in (0, 1.0], got 5.0"),
        ("thigh-FL-0", "thigh length of FL must be in (0, 1.0], got 0.0"),
        ("mass-FL-0", "mass factor of FL must be in [0.1, 5.0], got 0.0"),
        ("mass-BR-6", "mass factor of BR must be in [0.1, 5.0], got 6.0"),
        ("gear-FR-9", "gear factor of FR must be in [0, 5.0], got 9.0"),
        ("FL-0", "ankle length of FL must be in (0, 2.0], got 0.0"),
        ("FL-0.30_FL-0.25", "morphology 'FL-0.30_FL-0.25' sets the ankle length of FL twice"),
        ("lame-FL_gear-FL-0.5", "sets the gear factor of FL twice"),
        ("gear-FL+FL-0.5", "names a leg twice"),
        ("lame-XX", "unknown morphology 'lame-XX'"),
        ("thigh-FL-0.3x", "unknown morphology"),
        ("gear-FL--1", "unknown morphology"),
        ("heavy-FL-2", "unknown morphology"),
    ],
)
def test_bad_bodies_are_one_clear_error(name, message):
    with pytest.raises(ValueError) as raised:
        morph.by_name(name)
    text = str(raised.value)
    assert message in text and "\n" not in text


@pytest.mark.parametrize(
    ("parameter", "values", "message"),
    [
        ("thighs", (0.2, 0.2, 0.2), "needs 4 thigh lengths"),
        ("thighs", (0.2, float("nan"), 0.2, 0.2), "thigh length of FR must be in (0, 1.0]"),
        ("masses", (1, 1, 1, "heavy"), "mass factor of BR must be a number"),
        ("gears", (1, 1, -0.5, 1), "gear factor of BL must be in [0, 5.0], got -0.5"),
        ("gears", (1, 1, 1, float("inf")), "gear factor of BR must be in [0, 5.0]"),
    ],
)
def test_out_of_range_parameters_are_refused_by_the_morphology_itself(parameter, values, message):
    with pytest.raises(ValueError) as raised:
        morph.Morphology((0.4,) * 4, "x", **{parameter: values})
    assert message in str(raised.value)


def test_a_stored_body_with_a_parameter_this_antmorph_does_not_know_is_refused():
    definition = HARSH.definition
    definition["bodies"][1]["tendons"] = [1, 1, 1, 1]
    with pytest.raises(ValueError, match="does not know: tendons"):
        EvaluationProtocol.from_definition("harsh", definition)


# -- the protocols ----------------------------------------------------------------------------


def test_the_harsh_protocols_are_the_standard_body_and_the_harsher_ones():
    assert [b.name for b in HARSH.bodies] == ["standard", *morph.HARSH_BODIES]
    assert (HARSH.episodes, HARSH.max_steps, HARSH.size) == (100, 1000, 1500)
    assert (HARSH_QUICK.bodies, HARSH_QUICK.episodes) == (HARSH.bodies, 10)
    assert evaluation.BUILTIN_PROTOCOLS["harsh"] is HARSH
    assert evaluation.BUILTIN_PROTOCOLS["harsh-quick"] is HARSH_QUICK
    assert not HARSH.is_paper_shaped() and PAPER.is_paper_shaped()
    assert [b.name for b in HARSH.novel_bodies()] == list(morph.HARSH_BODIES)
    assert [b.name for b in PAPER.novel_bodies()] == [b.name for b in morph.novel()]
    assert [task_for(b) for b in HARSH.bodies] == ["walk"] + ["distance"] * 14
    # only changed parameters are stored, and the definition reads back to the same bodies
    stored = {b["name"]: b for b in HARSH.definition["bodies"]}
    assert set(stored["standard"]) == set(stored["FL-0.20"]) == {"name", "ankles", "task"}
    assert stored["lame-BR"]["gears"] == [1.0, 1.0, 1.0, 0.0] and "thighs" not in stored["lame-BR"]
    assert stored["thigh-FL-0.30"]["thighs"] == [0.3, 0.2, 0.2, 0.2]
    assert EvaluationProtocol.from_definition("harsh", HARSH.definition) == HARSH
    for protocol in (HARSH, HARSH_QUICK):
        text = json.dumps(protocol.definition, sort_keys=True).encode()
        assert hashlib.sha256(text).hexdigest() == HARSH_DEFINITIONS[protocol.name]
    # bodies with the standard ankles are still told apart: keys and seeds differ
    assert len({b.key for b in HARSH.bodies}) == 15
    assert len({episode_seed(0, b, 0) for b in HARSH.bodies}) == 15


def test_novel_columns_count_changed_bodies_and_never_a_longer_ankle_alone():
    longer = morph.by_name("FL-0.45")
    protocol = EvaluationProtocol(
        "mixed", (morph.standard(), longer, morph.by_name("lame-FL")), 1, 10
    )
    assert [b.name for b in protocol.novel_bodies()] == ["lame-FL"]


def _stored(store: RunStore, run: str, steps: int) -> list[EvaluationEpisode]:
    run_id = store.get_run(run).id
    return [e for b in store.evaluations(run_id) if b.max_steps == steps for e in b.episodes]


def test_an_evaluation_under_harsh_bodies_stores_every_body_apart_and_reports_it(
    cli, trained_copy, monkeypatch
):
    db = str(trained_copy)
    check = ["--episodes", "1", "--episode-steps", "20", "--executor", "serial", "--quiet"]
    done = cli(
        "evaluate",
        "mine",
        "--protocol",
        "harsh-check",
        "--morphologies",
        "standard,harsh",
        *check,
        "--db",
        db,
    )
    assert done.exit_code == 0, done.stderr
    assert "15 of 15 (15 computed now)" in done.stdout
    with RunStore(db, create=False) as store:
        episodes = _stored(store, "mine", 20)
    by_name = {e.morphology: e for e in episodes}
    assert len(episodes) == 15 and set(by_name) == {b.name for b in HARSH.bodies}
    for body in HARSH.bodies:
        stored = by_name[body.name]
        assert (stored.body_key, stored.task) == (body.key, task_for(body))
        assert stored.body_parameters == body.parameters_text
    assert by_name["lame-FL"].body_parameters == '{"gears":[0.0,1.0,1.0,1.0]}'
    assert by_name["standard"].body_parameters is None
    assert by_name["lame-FL"].ankles == by_name["gear-FL-0.5"].ankles == by_name["standard"].ankles

    reported = cli("report", "--protocol", "harsh-check", "--db", db, env={"COLUMNS": "200"})
    assert reported.exit_code == 0, reported.stderr
    assert "novel columns: protocol harsh-check's 14 novel bodies" in reported.stdout
    for name in ("lame-FL", "gear-FL+BR-0.5", "thigh-FL+FR+BL+BR-0.30", "mass-FL-2"):
        assert name in reported.stdout
    as_json = json.loads(cli("report", "--protocol", "harsh-check", "--json", "--db", db).stdout)
    [run] = as_json["rows"][0]["runs"]
    per_body = run["per_body"]
    assert run["original"] == per_body["standard"]
    assert run["novel"] == pytest.approx(np.mean([per_body[n] for n in morph.HARSH_BODIES]))
    assert run["worst_novel"] == min(per_body[n] for n in morph.HARSH_BODIES)

    # The name `harsh` itself, through evaluate and report (shrunk to this check's size): the
    # episodes are the ones stored already, under another protocol's name.
    small = EvaluationProtocol("harsh", HARSH.bodies, 1, 20)
    monkeypatch.setitem(evaluation.BUILTIN_PROTOCOLS, "harsh", small)
    again = cli("evaluate", "mine", "--protocol", "harsh", *check, "--db", db)
    assert again.exit_code == 0 and "15 of 15 (0 computed now)" in again.stdout
    harsh_report = json.loads(cli("report", "--protocol", "harsh", "--json", "--db", db).stdout)
    assert harsh_report["rows"][0]["runs"][0]["novel"] == run["novel"]

    # verify replays the stored episodes of every body, lame and heavy ones included
    verified = cli("verify", "mine", "--episodes", "20", "--db", db)
    assert verified.exit_code == 0, verified.stdout
    assert "lame-FL #0" in verified.stdout and "thigh-FL-0.10 #0" in verified.stdout


def test_a_bad_body_on_the_command_line_is_one_error_line(cli, trained_copy):
    result = cli(
        "evaluate",
        "mine",
        "--protocol",
        "x",
        "--morphologies",
        "standard,thigh-FL-5",
        *TRAINED_EVALUATION,
        "--db",
        trained_copy,
    )
    assert_one_error_line(result, "thigh length of FL must be in (0, 1.0], got 5.0")


# -- the store keeps what tells such bodies apart ---------------------------------------------


def test_a_schema5_file_upgrades_and_then_keeps_bodies_with_equal_ankles_apart(tmp_path, cli):
    path = tmp_path / "old.db"
    shutil.copyfile(SCHEMA5, path)
    # Every row kept, NULL parameters for every old episode, the schema of a fresh file:
    # tests/test_store_upgrade.py, for every old file.
    upgraded = cli("db", "upgrade", "--db", path)
    assert upgraded.exit_code == 0 and upgraded.stdout.strip() == "schema 5 → 6"

    with RunStore(path, create=False) as store:
        run = store.get_run("static-s1")
        [batch] = store.evaluations(run.id)
        stored = {e.morphology for e in batch.episodes}
        assert stored == {"standard", "FL-0.35", "FL0.4-FR0.4-BL0.3-BR0.4"}
        bodies = [morph.standard(), morph.by_name("lame-FL"), morph.by_name("gear-FL-0.5")]
        tiny = EvaluationProtocol("tiny-harsh", tuple(bodies), 2, batch.max_steps)
        store.define_protocol(tiny.name, tiny.definition)
        store.record_evaluation(
            run.id,
            batch.generation,
            [
                EvaluationEpisode(
                    b.name,
                    b.ankles,
                    e,
                    1.0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    batch.max_steps,
                    task="distance",
                    body_parameters=b.parameters_text,
                )
                for b in bodies[1:]
                for e in range(2)
            ],
            max_steps=batch.max_steps,
            protocol=tiny.name,
        )
        done = store.evaluated(run.id, batch.generation, batch.max_steps)
        assert tiny.keys() <= done  # standard's episodes were there; both new bodies' are added
        episodes = evaluation.protocol_episodes(store, run.id, batch.generation, tiny)
        assert [(e.morphology, e.episode) for e in episodes] == [
            (b.name, e) for b in bodies for e in range(2)
        ]


def test_the_table_of_docs_bodies_md_is_the_models():
    """Every row of docs/bodies.md's table: the body's parameters and masses, as built."""
    text = (Path(__file__).parent.parent / "docs" / "bodies.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [cell.strip().replace("*", "") for cell in line.strip("|").split("|")]
        if len(cells) == 7 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[1:]
    assert list(rows) == [b.name for b in HARSH.bodies]
    for body in HARSH.bodies:
        model = body.build()
        four = [
            "/".join(f"{v:g}" for v in values)
            for values in (body.ankles, body.thighs, body.masses, body.gears)
        ]
        legs = " / ".join(f"{sum(masses):.2f}" for masses in leg_masses(model))
        assert rows[body.name] == [*four, legs, f"{model.body_mass.sum():.2f}"], body.name


# -- pictures -----------------------------------------------------------------------------------


def test_the_visual_twin_colours_each_changed_leg_and_leaves_the_physics_alone():
    from antmorph.render import scene

    body = morph.by_name("FL-0.30_thigh-FR-0.30_mass-BL-2_lame-BR")
    model = scene.visual_model(body)

    def rgba(geom: str) -> tuple[float, ...]:
        return tuple(np.round(model.geom(geom).rgba, 6))

    def colour(value: tuple[float, ...]) -> tuple[float, ...]:
        return tuple(np.round(np.array(value, dtype=np.float32), 6))

    assert rgba("left_ankle_geom") == colour(scene.SHORT_ANKLE_RGBA)
    assert rgba("right_leg_geom") == colour(scene.THIGH_RGBA)
    assert {rgba(g) for g in morph.LEG_GEOMS[2]} == {colour(scene.HEAVY_RGBA)}
    assert {rgba(g) for g in morph.LEG_GEOMS[3]} == {colour(scene.LAME_RGBA)}
    assert rgba("aux_1_geom") == rgba("torso_geom")  # the rest is the ant's own colour
    physics = body.build()
    np.testing.assert_array_equal(model.body_mass, physics.body_mass)
    np.testing.assert_array_equal(model.geom_size, physics.geom_size)


@pytest.mark.render
def test_a_sheet_of_bodies_shows_each_one_named(tmp_path):
    import imageio.v3 as iio

    from antmorph.render.stills import LABEL_PX, body_sheet

    path = body_sheet(["standard", "lame-FL", "thigh-FL-0.30"], tmp_path / "b.png", size=(96, 72))
    sheet = iio.imread(path)
    assert sheet.shape == (72 + LABEL_PX, 3 * 96, 3)
    tiles = [sheet[:72, k * 96 : (k + 1) * 96].astype(int) for k in range(3)]
    assert all(np.abs(tiles[0] - tile).sum() > 0 for tile in tiles[1:])  # a grey, a yellow leg
    labels = sheet[72:]
    assert labels.min() < 128  # each tile is named under it
