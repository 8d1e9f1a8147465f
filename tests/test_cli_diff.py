"""`antmorph diff A B`: the settings that decide results first, those that decide nothing apart,
then seeds and provenance of two runs; runs and presets as sides; one `error:` line for a
mistake; the database byte for byte as it was.

Tiny real runs (one generation of 4, 20 steps), made once for the module; a test that changes
the database works on a copy.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest
from conftest import assert_one_error_line, digest, invoke

pytestmark = pytest.mark.xdist_group("test_cli_diff")  # `stored`, built once

TINY = [
    "--preset",
    "demo",
    "--generations",
    "1",
    "--episode-steps",
    "20",
    "--set",
    "n_rules=16",
    "--merge-at",
    "none",
    "--executor",
    "serial",
    "--quiet",
]
DEMO_DESCRIPTION = "Evolve & Merge in miniature (1,536 → 768 → 384 rules), minutes on 2 cores"


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    """Run 1 'base' (seed 0, population 4), 2 'again' (seed 1, else the same), 3 'wide'
    (population 6, σ 0.05, a description of its own) and 4 'sparse' (base with snapshots every 5
    generations and a description: nothing that decides results). Made with one source commit,
    so that their provenance is alike even should someone commit meanwhile; folded into one
    file, so that its bytes are the database."""
    from antmorph.store import provenance

    db = tmp_path_factory.mktemp("diff") / "runs.db"
    runs = [
        ("base", "--popsize", "4"),
        ("again", "--popsize", "4", "--seed", "1"),
        ("wide", "--popsize", "6", "--set", "sigma_init=0.05", "--set", "description=wide"),
        ("sparse", "--popsize", "4", "--set", "checkpoint_every=5", "--set", "description=s"),
    ]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(provenance, "_git_state", lambda: {"commit": "a" * 40, "dirty": False})
        for name, *settings in runs:
            invoke("run", *TINY, *settings, "--name", name, "--db", db, check=True)
    sqlite3.connect(db).close()
    return db


def diff_json(*refs: str, db: Path) -> dict:
    result = invoke("diff", *refs, "--json", "--db", db)
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


def settings(rows: list[dict]) -> list[str]:
    return [row["setting"] for row in rows]


def test_settings_that_decide_results_come_first_and_the_others_apart(stored):
    found = diff_json("base", "wide", db=stored)
    assert found["deciding"] == [
        {"setting": "popsize", "a": 4, "b": 6},
        {"setting": "sigma_init", "a": 0.1, "b": 0.05},
    ]
    assert found["other"] == [{"setting": "description", "a": DEMO_DESCRIPTION, "b": "wide"}]
    assert found["seed"] == [] and found["provenance"] == [] and found["resumed"] == []
    assert found["same_model"] is False and found["differs"] is True
    a, b = found["sides"]["a"], found["sides"]["b"]
    assert (a["kind"], a["id"], a["name"], b["kind"], b["id"]) == ("run", 1, "base", "run", 3)
    assert a["model"]["key"] != b["model"]["key"]

    text = invoke("diff", "base", "wide", "--db", stored, env={"COLUMNS": "200"}).stdout
    lines = text.splitlines()
    assert lines[0].startswith("A: run 1 'base' (preset demo, seed 0, FINISHED): model ")
    assert lines[1].startswith("B: run 3 'wide' (preset demo, seed 0, FINISHED): model ")
    order = [text.index(word) for word in ("deciding results", "popsize", "sigma_init")]
    order += [text.index(word) for word in ("deciding nothing", "description")]
    assert order == sorted(order)
    assert "│ popsize    │ 4   │ 6    │" in text
    assert "seed" not in text.split("deciding nothing")[1]  # the seeds are equal: no third table
    assert lines[-1].startswith("different models: A is ")
    assert lines[-1].endswith("their runs are two Table 1 rows")


def test_two_seeds_of_one_model_are_the_same_model(stored):
    found = diff_json("base", "again", db=stored)
    assert found["deciding"] == [] and found["other"] == []
    assert found["seed"] == [{"setting": "seed", "a": 0, "b": 1}]
    assert found["provenance"] == []  # one install, one (patched) source commit
    assert found["same_model"] is True
    assert found["sides"]["a"]["model"] == found["sides"]["b"]["model"]
    text = invoke("diff", "base", "again", "--db", stored, env={"COLUMNS": "200"}).stdout
    assert "deciding results" not in text and "deciding nothing" not in text
    assert "the runs: seed" in text and "│ seed    │ 0 │ 1 │" in text
    assert text.splitlines()[-1].startswith("same model ")
    assert "their runs pool into one Table 1 row" in text


def test_settings_that_decide_nothing_leave_the_model_alone(stored):
    found = diff_json("base", "sparse", db=stored)
    assert found["deciding"] == [] and found["seed"] == []
    assert found["other"] == [
        {"setting": "checkpoint_every", "a": 10, "b": 5},
        {"setting": "description", "a": DEMO_DESCRIPTION, "b": "s"},
    ]
    assert found["same_model"] is True


def test_a_run_against_its_preset_and_two_presets_without_a_database(stored, tmp_path):
    found = diff_json("base", "demo", db=stored)
    assert found["sides"]["b"] | {"model": None} == {
        "ref": "demo",
        "kind": "preset",
        "id": None,
        "name": "demo",
        "preset": "demo",
        "seed": None,
        "state": None,
        "parent_run_id": None,
        "branched_from_merge_id": None,
        "model": None,
    }
    assert found["deciding"] == [
        {"setting": "n_rules", "a": 16, "b": 1536},
        {"setting": "generations", "a": 1, "b": 30},
        {"setting": "popsize", "a": 4, "b": 40},
        {"setting": "episode_steps", "a": 20, "b": 300},
        {"setting": "merge_at", "a": [], "b": [10, 20]},
    ]
    assert found["other"] == [] and found["seed"] == [] and found["provenance"] == []
    assert found["sides"]["a"]["model"]["label"] == "demo*"
    assert found["sides"]["b"]["model"]["label"] == "demo"
    text = invoke("diff", "base", "demo", "--db", stored, env={"COLUMNS": "200"}).stdout
    assert text.splitlines()[1].startswith("B: preset demo: model ")
    assert "│ merge_at      │ none │ 10,20 │" in text

    missing = tmp_path / "none.db"
    presets = diff_json("demo", "demo-hml", db=missing)
    assert presets["deciding"] == [{"setting": "training_protocol", "a": "antbullet", "b": "hml"}]
    assert settings(presets["other"]) == ["preset", "description"]
    assert not missing.exists()
    assert_one_error_line(invoke("diff", "demo", "base", "--db", missing), "no antmorph database")


def test_a_preset_and_a_run_started_from_it_unchanged_are_one_model(stored, tmp_path):
    """The preset's model is computed as a run's (one definition): a run whose stored config is
    the preset's own is the preset's model."""
    from antmorph.evolution.presets import PRESETS

    db = tmp_path / "runs.db"
    shutil.copyfile(stored, db)
    config = json.dumps(PRESETS["demo"].to_dict())
    with sqlite3.connect(db) as raw:
        raw.execute("UPDATE runs SET config = ? WHERE name = 'base'", (config,))
    raw.close()
    found = diff_json("base", "demo", db=db)
    assert found["same_model"] is True and found["deciding"] == [] and found["other"] == []
    assert found["differs"] is False
    text = invoke("diff", "base", "demo", "--db", db, env={"COLUMNS": "200"}).stdout
    assert text.splitlines()[-1].startswith("no differences: A and B are alike; model ")


def test_a_runs_name_wins_over_a_presets(stored, tmp_path):
    db = tmp_path / "runs.db"
    shutil.copyfile(stored, db)
    assert invoke("rename", "base", "demo", "--db", db).exit_code == 0
    found = diff_json("demo", "again", db=db)
    assert found["sides"]["a"]["kind"] == "run" and found["sides"]["a"]["id"] == 1
    assert found["deciding"] == []  # the run, not the preset: popsize 4 as again's
    text = invoke("diff", "demo", "again", "--db", db, env={"COLUMNS": "200"}).stdout
    assert "the run, not the preset of that name" in text.splitlines()[0]


def test_the_same_run_twice_has_no_differences(stored):
    result = invoke("diff", "base", "1", "--db", stored, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 3 and lines[0][3:] == lines[1][3:]
    assert lines[2].startswith("no differences: A and B are the same run; model ")
    found = diff_json("base", "1", db=stored)
    assert found["differs"] is False and found["same_model"] is True


def test_the_json_object_has_stable_fields(stored):
    found = diff_json("wide", "demo-hml", db=stored)
    assert list(found) == [
        "sides",
        "same_model",
        "differs",
        "deciding",
        "other",
        "seed",
        "provenance",
        "resumed",
    ]
    for side in found["sides"].values():
        assert set(side["model"]) == {"key", "short", "label"}
    for group in ("deciding", "other", "seed", "provenance"):
        assert all(list(row) == ["setting", "a", "b"] for row in found[group])
    assert "training_protocol" in settings(found["deciding"])
    assert settings(found["other"]) == ["preset", "description"]


def test_provenance_of_two_runs_and_a_resume_under_other_software(stored, tmp_path):
    """Another numpy for the start of 'again', and a resume of 'base' under it (hand-written
    session records: a FINISHED run cannot be resumed)."""
    db = tmp_path / "runs.db"
    shutil.copyfile(stored, db)
    with sqlite3.connect(db) as raw:
        raw.execute(
            "UPDATE run_sessions SET provenance = json_set(provenance, '$.versions.numpy', "
            "'9.9.9', '$.hostname', 'lab2') WHERE run_id = 2"
        )
        raw.execute(
            "INSERT INTO run_sessions (run_id, kind, generation, recorded_at, provenance) "
            "SELECT run_id, 'resume', 1, recorded_at + 60, json_set(provenance, "
            "'$.versions.numpy', '9.9.9') FROM run_sessions WHERE run_id = 1"
        )
    raw.close()
    found = diff_json("base", "again", db=db)
    assert settings(found["provenance"]) == ["numpy", "hostname"]
    numpy, host = found["provenance"]
    assert numpy["b"] == "9.9.9" and numpy["a"] not in ("9.9.9", None)
    assert host == {"setting": "hostname", "a": host["a"], "b": "lab2"} and host["a"] != "lab2"
    assert found["same_model"] is True  # provenance is no part of a model
    [resumed] = found["resumed"]
    assert (resumed["side"], resumed["kind"], resumed["generation"]) == ("a", "resume", 1)
    assert resumed["changes"] == [f"numpy {numpy['a']} -> 9.9.9"]
    text = invoke("diff", "base", "again", "--db", db, env={"COLUMNS": "200"}).stdout
    assert text.index("│ seed ") < text.index("│ numpy ") < text.index("│ hostname ")
    assert "A (run 1 'base'): its resume at generation 1 (" in text
    assert f"than its start: numpy {numpy['a']} -> 9.9.9" in text


def test_a_branch_shows_its_parent_model_and_merge_point(trained_copy):
    branch = ["--from-merge", "1", "--generations", "3", "--name", "br", "--executor", "serial"]
    branch.append("--quiet")  # the parent's 2 generations would repeat the parent
    branched = invoke("branch", *branch, "--db", trained_copy)
    assert branched.exit_code == 0, branched.stderr
    found = diff_json("mine", "br", db=trained_copy)
    parent = found["sides"]["a"]["model"]["short"]
    assert found["deciding"][:2] == [
        {"setting": "parent model", "a": None, "b": parent},
        {"setting": "branch point", "a": None, "b": {"after generation": 0, "rules": 8}},
    ]
    assert "merge_at" in settings(found["deciding"][2:])
    assert found["sides"]["b"]["branched_from_merge_id"] == 1
    text = invoke("diff", "mine", "br", "--db", trained_copy, env={"COLUMNS": "200"}).stdout
    assert "branch of run 1 'mine' at merge event 1" in text.splitlines()[1]
    assert "│ branch point " in text and "after generation 0, rules 8" in text


def test_mistakes_and_damage_are_one_line_and_leave_the_file_as_it_was(stored, tmp_path):
    before = digest(stored)
    cases = [
        (("nope", "base"), ["A: no run with name 'nope'", "nor is it a preset"]),
        (("base", "dmeo"), ["B: no run with name 'dmeo'", "did you mean demo?"]),
        (("base", "99"), ["B: no run with id 99"]),
        (("base", "１"), ["ASCII digits"]),
    ]
    for refs, fragments in cases:
        assert_one_error_line(invoke("diff", *refs, "--db", stored), *fragments)
    assert digest(stored) == before

    damaged = tmp_path / "damaged.db"
    shutil.copyfile(stored, damaged)
    with sqlite3.connect(damaged) as raw:
        raw.execute("UPDATE runs SET config = substr(config, 1, 20) WHERE name = 'wide'")
    raw.close()
    before = digest(damaged)
    result = invoke("diff", "base", "wide", "--db", damaged)
    assert_one_error_line(result, "run 3 (wide): stored config is not valid JSON")
    assert digest(damaged) == before

    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"not a database at all\n" * 100)
    assert_one_error_line(invoke("diff", "base", "wide", "--db", garbage))
    assert garbage.read_bytes() == b"not a database at all\n" * 100


def test_a_backup_copy_stays_byte_for_byte(stored, tmp_path):
    """A `db backup` copy is not in WAL mode: a read-write connection would switch it, changing
    its bytes; diff reads it read-only and leaves no -wal beside it."""
    copy = tmp_path / "copy.db"
    assert invoke("db", "backup", copy, "--db", stored).exit_code == 0
    before = digest(copy)
    assert diff_json("base", "wide", db=copy)["deciding"]
    assert digest(copy) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.db"]


def test_help_explains_with_an_example():
    result = invoke("diff", "--help")
    assert result.exit_code == 0
    assert "antmorph diff mine demo" in result.stdout and "--json" in result.stdout
    listed = invoke("--help").stdout
    assert "diff " in listed and "The settings that differ between A and B" in listed
