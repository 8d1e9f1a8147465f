"""Sweeps: `study create --grid NAME=V1,V2 …` makes every combination of the values a model of
its own (its runs, evaluations and report row, named by its settings), planned, costed and run
as any study, and compared in its report; `Client.create_study(grid=…)` is the same study.
Real SQLite files, real MuJoCo episodes, the real command line (in this process)."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest
from conftest import assert_one_error_line, digest, invoke

import antmorph
from antmorph.store.studies import StudyStore

BASE = [
    "--scale",
    "quick",
    "--models",
    "abcd",
    "--seeds",
    "3",
    "--protocol",
    "tiny",
    "--morphologies",
    "standard,FL-0.35",
    "--episodes",
    "2",
    "--episode-steps",
    "30",
    "--set",
    "episode_steps=30",
    "--set",
    "generations=3",
    "--set",
    "hidden=8,8",
    "--no-figures",
]
GRID = ["--grid", "sigma_init=0.05,0.1", "--grid", "popsize=4,8"]
POINTS = [
    ("0.05", "4"),
    ("0.05", "8"),
    ("0.1", "4"),
    ("0.1", "8"),
]
"""The grid's combinations in the order the plan holds them: the first --grid slowest."""

SCHEMA4 = Path(__file__).parent / "data" / "schema4.sqlite"


def create(db: Path, name: str, *extra: str):
    report = ["--report-dir", str(db.parent / f"{name}-report")]
    return invoke("study", "create", name, *BASE, *report, *extra, "--db", db)


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> Path:
    """The 2 × 2 grid × 3 seeds of αABCD, created, planned and run to its report, serially."""
    db = tmp_path_factory.mktemp("grid") / "runs.db"
    created = create(db, "sweep", *GRID)
    assert created.exit_code == 0, created.stderr
    assert "12 runs: 2 × 2 grid points" in created.stderr, created.stderr
    ran = invoke("study", "run", "sweep", "--executor", "serial", "--quiet", "--db", db)
    assert ran.exit_code == 0, ran.stderr
    return db


def test_every_combination_is_a_model_of_its_own_with_its_runs_and_row(swept):
    with StudyStore(swept) as studies:
        info = studies.get("sweep")
    assert info.settings["grid"] == {"sigma_init": [0.05, 0.1], "popsize": [4, 8]}
    runs = [t for t in info.tasks if t.kind == "run"]
    assert [t.key for t in runs] == [
        f"run/abcd-sigma_init={s}-popsize={p}/s{seed}" for s, p in POINTS for seed in range(3)
    ]
    for task in runs:
        config = task.spec["config"]
        point = f"sigma_init={config['sigma_init']}-popsize={config['popsize']}"
        assert task.spec["name"].startswith(f"sweep-abcd-{point}-s")
    report = json.loads((swept.parent / "sweep-report" / "report.json").read_text())
    rows = report["rows"]
    assert len(rows) == 4 and len({row["model_id"] for row in rows}) == 4
    assert [row["label"] for row in rows] == [
        f"abcd* · sigma_init={s} · popsize={p}" for s, p in POINTS
    ]
    assert all(len(row["runs"]) == 3 for row in rows)


def test_the_report_compares_the_rows_one_grid_setting_apart(swept):
    report = json.loads((swept.parent / "sweep-report" / "report.json").read_text())
    pairs = {(c["a"], c["b"]) for c in report["grid"]}
    label = "abcd* · sigma_init={} · popsize={}".format
    assert pairs == {
        (label("0.05", "8"), label("0.05", "4")),  # popsize, at each σ
        (label("0.1", "8"), label("0.1", "4")),
        (label("0.1", "4"), label("0.05", "4")),  # σ, at each popsize
        (label("0.1", "8"), label("0.05", "8")),
    }
    assert sorted({c["metric"] for c in report["grid"]}) == ["novel", "original"]
    assert all(c["family"] == "grid" and c["family_size"] == 8 for c in report["grid"])
    assert all(c["p_value"] is not None for c in report["grid"])  # 3 runs a side: a test
    text = (swept.parent / "sweep-report" / "table1.txt").read_text()
    assert "The grid's comparisons: rows one setting apart (sigma_init, popsize)" in text


def test_a_grid_point_can_be_a_declared_comparison(swept, tmp_path):
    """A sweep declares its primary comparisons between grid points, named as the study names
    its models; a side that is a model alone (a row per point there) is refused."""
    wanted = "abcd-sigma_init=0.05-popsize=8>abcd-sigma_init=0.1-popsize=8:novel"
    made = create(tmp_path / "new.db", "declared", *GRID, "--primary", wanted)
    assert made.exit_code == 0, made.stderr
    with StudyStore(tmp_path / "new.db") as studies:
        stored = studies.get("declared").settings["primary"]
    assert stored == [["abcd-sigma_init=0.05-popsize=8", "abcd-sigma_init=0.1-popsize=8", "novel"]]
    reported = invoke("report", "--protocol", "tiny", "--primary", wanted, "--json", "--db", swept)
    [compared] = json.loads(reported.stdout)["primary"]
    assert "sigma_init=0.05" in compared["a"] and "sigma_init=0.1" in compared["b"]
    assert "popsize=8" in compared["a"] and "popsize=8" in compared["b"]
    assert len(compared["a_values"]) == len(compared["b_values"]) == 3
    assert compared["family"] == "primary" and compared["family_size"] == 1
    refused = create(
        tmp_path / "other.db", "x", *GRID, "--primary", "abcd-sigma_init=0.1-popsize=4>abcd:novel"
    )
    assert_one_error_line(refused, "--primary: 'abcd' is no grid point", "abcd-sigma_init=0.05")
    assert not (tmp_path / "other.db").exists()


def test_a_grid_study_is_planned_and_costed_point_by_point(swept):
    result = invoke("study", "plan", "sweep", "--measure-seconds", "0.2", "--json", "--db", swept)
    assert result.exit_code == 0, result.stderr
    estimate = json.loads(result.stdout)
    training = 3 * 3 * 30 * (4 + 4 + 8 + 8)  # seeds × generations × steps × each point's popsize
    assert estimate["steps"]["run"] == training
    assert estimate["steps"]["evaluate"] == 12 * 4 * 30
    tells = set(estimate["throughput"]["tell_s"])
    assert {key.split("x")[0] for key in tells} == {"4", "8"}  # each population's ES update
    listed = invoke("study", "list", "--db", swept, env={"COLUMNS": "120"})
    assert "abcd (2 × 2 grid)" in listed.stdout, listed.stdout


def test_the_same_grid_again_changes_nothing_and_python_makes_the_same_study(swept, tmp_path):
    path = tmp_path / "runs.db"
    shutil.copyfile(swept, path)
    sqlite3.connect(path).close()
    before = digest(path)
    report = swept.parent / "sweep-report"  # the report task's directory is part of the plan
    again = invoke(
        "study", "create", "sweep", *BASE, *GRID, "--report-dir", str(report), "--db", path
    )
    assert again.exit_code == 0 and "exists, unchanged" in again.stderr, again.stderr
    assert digest(path) == before
    fresh = tmp_path / "py.db"
    with antmorph.open(fresh, write=True, create=True) as db:
        db.create_study(
            "sweep",
            "quick",
            models=["abcd"],
            seeds=3,
            protocol="tiny",
            morphologies=["standard", "FL-0.35"],
            episodes=2,
            episode_steps=30,
            settings={"episode_steps": 30, "generations": 3, "hidden": (8, 8)},
            grid={"sigma_init": [0.05, 0.1], "popsize": [4, 8]},
            report_dir=report,
            figures=False,
        )
    with StudyStore(fresh) as ours, StudyStore(path) as theirs:
        assert ours.get("sweep").plan_hash == theirs.get("sweep").plan_hash
        assert ours.get("sweep").settings == theirs.get("sweep").settings


def test_a_study_without_a_grid_keeps_the_hash_an_older_antmorph_stored():
    """tests/data/schema4.sqlite holds a study created by an antmorph before grids, from
    `study create tiny-study --scale quick --seeds 0,1 --models static --set popsize=4 --set
    generations=2 --set episode_steps=15 --no-figures` in /work/main: the same plan now has the
    same hash, so the command finds it unchanged."""
    from antmorph.study import build_plan, get_scale

    with sqlite3.connect(SCHEMA4) as connection:
        ((stored, settings),) = connection.execute("SELECT plan_hash, settings FROM studies")
    scale = get_scale("quick")
    plan = build_plan(
        "tiny-study",
        scale,
        seeds=[0, 1],
        models=["static"],
        protocol=scale.protocol,
        overrides={"popsize": 4, "generations": 2, "episode_steps": 15},
        report_dir=json.loads(settings)["report_dir"],
        figures=False,
    )
    assert plan.hash == stored
    assert "grid" not in plan.settings


@pytest.mark.parametrize(
    ("grid", "fragment"),
    [
        (["--grid", "sigmma_init=0.05,0.1"], "unknown setting 'sigmma_init' (did you mean sigma"),
        (["--grid", "popsize=8,x"], "popsize takes an integer"),
        (["--grid", "popsize=8,"], "popsize= is empty"),
        (["--grid", "popsize=3,8"], "popsize must be even"),
        (["--grid", "popsize=8,8"], "--grid popsize repeats 8"),
        (["--grid", "sigma_init=0.1,0.10"], "--grid sigma_init repeats 0.1"),
        (["--grid", "popsize"], "--grid takes NAME=V1,V2"),
        (["--grid", "popsize=4", "--grid", "popsize=8"], "--grid popsize is given twice"),
        (["--grid", "generations=2,4"], "generations is both in --set and in --grid"),
        (["--grid", "merge_at=1,2"], "--grid merge_at: use --merge-at"),
        (["--grid", "model=static,abcd"], "--grid model: use --models"),
        (["--grid", "checkpoint_every=1,2"], "decides no result"),
        (["--grid", "popsize=4,8", "--primary", "abcd>static:novel"], "'abcd' is no grid point"),
        (
            ["--grid", "popsize=" + ",".join(str(2 * n) for n in range(2, 40))]
            + ["--grid", "sigma_init=" + ",".join(str(n / 100) for n in range(1, 40))],
            "the grid has 1,482 combinations",
        ),
    ],
)
def test_a_bad_grid_is_one_line_and_leaves_the_database_as_it_was(tmp_path, grid, fragment):
    db = tmp_path / "runs.db"
    made = create(db, "first", "--grid", "popsize=4,8")
    assert made.exit_code == 0, made.stderr
    sqlite3.connect(db).close()
    before = digest(db)
    assert_one_error_line(create(db, "second", *grid), fragment)
    assert digest(db) == before


def test_a_bad_grid_from_python_is_refused_and_changes_no_byte(tmp_path):
    path = tmp_path / "runs.db"
    assert create(path, "first", "--grid", "popsize=4,8").exit_code == 0
    sqlite3.connect(path).close()
    before = digest(path)
    with antmorph.open(path, write=True) as db:
        for grid, error, message in [
            ({"popsize": "4,8"}, TypeError, "list of values"),
            ({"popsize": [4, 8.5]}, ValueError, "popsize"),
            ({"sigmma_init": [0.1]}, ValueError, "unknown setting"),
        ]:
            with pytest.raises(error, match=message):
                db.create_study("x", "quick", models=["abcd"], grid=grid)
    assert digest(path) == before


def test_a_grid_point_that_is_the_presets_own_still_names_its_settings():
    """The report names every row of a sweep by its grid settings, the unstarred one too (the
    general labels would call it plain ``abcd`` beside ``abcd*``)."""
    from antmorph.evolution.presets import get_preset
    from antmorph.report.build import name_by_grid
    from antmorph.report.identity import ModelIdentity, deciding_config
    from antmorph.report.scores import ModelRow

    own = deciding_config(get_preset("abcd").to_dict())
    other = {**own, "sigma_init": 0.05}
    rows = [
        ModelRow(ModelIdentity("a" * 64, "abcd", own, own), "abcd"),
        ModelRow(ModelIdentity("b" * 64, "abcd", other, own), "abcd*"),
    ]
    name_by_grid(rows, {"sigma_init": [0.1, 0.05]})
    assert [row.label for row in rows] == ["abcd · sigma_init=0.1", "abcd* · sigma_init=0.05"]


def test_the_papers_comparisons_stay_within_a_grid_point(tmp_path):
    """αABCD against the static network at each σ, never one σ's αABCD against another's
    static network (before, the report took the first row of each)."""
    db = tmp_path / "runs.db"
    grid = ["--grid", "sigma_init=0.05,0.1", "--set", "popsize=4"]
    created = create(db, "two", "--models", "static,abcd", *grid)
    assert created.exit_code == 0, created.stderr
    ran = invoke("study", "run", "two", "--executor", "serial", "--quiet", "--db", db)
    assert ran.exit_code == 0, ran.stderr
    report = json.loads((tmp_path / "two-report" / "report.json").read_text())
    pairs = sorted({(c["a"], c["b"]) for c in report["comparisons"]})
    assert pairs == [
        (f"abcd* · sigma_init={s}", f"static* · sigma_init={s}") for s in ("0.05", "0.1")
    ]
    assert {(c["a"], c["b"]) for c in report["grid"]} == {
        (f"{model}* · sigma_init=0.1", f"{model}* · sigma_init=0.05")
        for model in ("abcd", "static")
    }
