"""Studies from Python: ``Client.create_study`` stores the plan the command stores (the command
then finds it unchanged), ``run_study`` runs it to the same stored results as `antmorph study
run`, and ``studies``/``study`` read what `study list` and `study show --json` print."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from conftest import TINY_STUDY, digest

import antmorph

SETTINGS = {"popsize": 8, "episode_steps": 30, "generations": 5, "hidden": (8, 8)}
"""TINY_STUDY's --set values, typed."""

STUDY = {
    "seeds": [0, 1],
    "models": ["abcd", "evolve-merge"],
    "protocol": "tiny",
    "morphologies": ["standard", "FL-0.35"],
    "episodes": 2,
    "episode_steps": 30,
    "settings": SETTINGS,
    "merge_at": (2, 3),
}
"""TINY_STUDY as keyword arguments of Client.create_study."""


@pytest.fixture(scope="module")
def by_command(tmp_path_factory) -> Path:
    """The tiny study created and run by the commands (no figures), serially."""
    from conftest import invoke

    where = tmp_path_factory.mktemp("cli")
    db = where / "runs.db"
    report = ["--report-dir", where / "report", "--no-figures"]
    created = invoke("study", "create", "tiny", *TINY_STUDY, *report, "--db", db)
    assert created.exit_code == 0, created.stderr
    ran = invoke("study", "run", "tiny", "--executor", "serial", "--quiet", "--db", db)
    assert ran.exit_code == 0, ran.stderr
    return db


def test_a_study_created_and_run_from_python_is_the_commands_study(by_command, tmp_path, cli):
    path = tmp_path / "py.db"
    with antmorph.open(path, write=True, create=True) as db:
        planned = db.create_study(
            "tiny", "quick", report_dir=tmp_path / "report", figures=False, **STUDY
        )
        assert planned["state"].eq("PENDING").all() and len(planned) == 13
        assert db.studies().loc["tiny", "pending"] == 13
    again = cli(
        "study",
        "create",
        "tiny",
        *TINY_STUDY,
        "--report-dir",
        tmp_path / "report",
        "--no-figures",
        "--db",
        path,
    )
    assert again.exit_code == 0 and "exists, unchanged" in again.stderr, again.stderr

    with antmorph.open(path, write=True) as db:
        tasks = db.run_study("tiny", executor="serial")
        assert tasks["state"].eq("DONE").all()
        assert db.studies().loc["tiny", "done"] == 13
        with antmorph.open(by_command) as theirs:
            assert db.runs()["name"].tolist() == theirs.runs()["name"].tolist()
            for name in db.runs()["name"]:
                assert db.export(name, content_only=True) == theirs.export(name, content_only=True)
            shown = json.loads(cli("study", "show", "tiny", "--json", "--db", path).stdout)
            columns = ["key", "kind", "state", "run", "progress", "depends", "cost_steps"]
            ours = [
                {c: None if c == "run" and pd.isna(v) else v for c, v in row.items()}
                for row in tasks[columns].to_dict("records")
            ]
            assert ours == [{c: t[c] for c in columns} for t in shown["tasks"]]
        assert db.run_study("tiny", executor="serial")["state"].eq("DONE").all()  # nothing left


def test_study_list_json_is_the_studies_frame_for_scripts(by_command, cli):
    """`study list --json` prints what ``studies()`` returns, one object per study, so a script
    can follow a study's training (generations_done of generations_total) without parsing a
    table; the table says the same counts."""
    listed = cli("study", "list", "--json", "--db", by_command)
    assert listed.exit_code == 0, listed.stderr
    rows = json.loads(listed.stdout)
    with antmorph.open(by_command) as db:
        frame = db.studies()
    assert [row["study"] for row in rows] == frame["study"].tolist() == ["tiny"]
    (row,) = rows
    assert row["seeds"] == [0, 1] and row["models"] == ["abcd", "evolve-merge"]
    assert (row["tasks"], row["done"], row["pending"]) == (13, 13, 0)
    assert (
        row["generations_done"] == row["generations_total"] == frame.loc["tiny"].generations_total
    )
    assert row["generations_total"] > 0 and row["grid"] == {}
    table = cli("study", "list", "--db", by_command, env={"COLUMNS": "120"})
    assert table.exit_code == 0 and "13/13" in table.stdout and "abcd,evolve-merge" in table.stdout


def test_study_calls_refuse_bad_input_and_change_no_byte(by_command, tmp_path):
    import shutil

    from antmorph.exec.base import available_cores
    from antmorph.exec.factory import WORKERS_PER_CORE_LIMIT

    too_many = WORKERS_PER_CORE_LIMIT * available_cores() + 1  # past the limit on any machine

    path = tmp_path / "runs.db"
    shutil.copyfile(by_command, path)
    before = digest(path)
    with antmorph.open(path, write=True) as db:
        refusals = [
            (lambda: db.create_study("tiny", "quick", seeds=[5]), "another plan"),
            (lambda: db.create_study("x", "huge"), "unknown scale"),
            (lambda: db.create_study("x", "quick", seeds=0), "positive integer"),
            (lambda: db.create_study("x", "quick", models=["nope"]), "unknown preset"),
            (lambda: db.create_study("x", "quick", settings={"popsize": 3}), "even"),
            (
                lambda: db.create_study("x", "quick", settings={"merge_at": (2,)}),
                "set by merge_at,",
            ),
            (lambda: db.create_study("x", "quick", report_dir=path / "x"), "not a directory"),
            (lambda: db.run_study("tiny", executor="threads"), "unknown executor"),
            (lambda: db.run_study("tiny", workers=too_many), f"workers={too_many}"),
            (lambda: db.run_study("tiny", concurrent=0), "positive integer"),
        ]
        for refused, message in refusals:
            with pytest.raises(ValueError, match=message):
                refused()
    assert digest(path) == before
    with antmorph.open(path) as reader, pytest.raises(ValueError, match="write=True"):
        reader.run_study("tiny")
    assert digest(path) == before


def test_study_run_without_ray_is_one_line_before_any_task_fails(by_command, tmp_path, cli):
    """Before: `study run --executor ray` where Ray is not installed claimed a task and failed it
    (the executor was made inside the task's slot); now one line, and the study is untouched."""
    import importlib.util
    import shutil

    from conftest import assert_one_error_line

    path = tmp_path / "runs.db"
    shutil.copyfile(by_command, path)
    with antmorph.open(path, write=True) as db:
        db.create_study("other", "quick", seeds=1, models=["static"], settings=SETTINGS)
    before = digest(path)
    found = importlib.util.find_spec

    def without_ray(name, *args):
        return None if name == "ray" else found(name, *args)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(importlib.util, "find_spec", without_ray)
        refused = cli("study", "run", "other", "--executor", "ray", "--db", path)
        assert_one_error_line(refused, "the ray executor needs Ray: pip install 'antmorph[ray]'")
        with antmorph.open(path, write=True) as db, pytest.raises(ValueError, match="needs Ray"):
            db.run_study("other", executor="ray")
    assert digest(path) == before
