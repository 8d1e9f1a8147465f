"""Managing runs through the real command line: rm, rename, tag, note, and the runs filters."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from stores import database_url  # noqa: F401  (the backend fixture)

from antmorph.es import ESState
from antmorph.store import GenerationRecord, MergeRecord, RunStatus, RunStore


def antmorph(*args: str, db: str, check: bool = True, stdin: str | None = None):
    result = subprocess.run(
        [sys.executable, "-m", "antmorph", *args, "--db", db], capture_output=True, text=True,
        timeout=600, input=stdin, env=dict(os.environ, COLUMNS="200"),
    )  # fmt: skip
    if check and result.returncode != 0:
        raise AssertionError(f"antmorph {' '.join(args)} failed:\n{result.stderr}")
    return result


def state(generation: int, size: int = 20) -> bytes:
    mean = np.full(size, float(generation))
    return ESState(mean, np.zeros(size), np.zeros(size), generation, 0.1, 0.1, generation + 1)\
        .to_bytes()


def make_runs(db_url: str) -> dict[str, int]:
    """parent (a merge at generation 1) ← child (its branch), other, busy (RUNNING, held by this
    process), in a real database."""
    rng = np.random.default_rng(0)
    with RunStore(db_url) as db:
        ids = {}
        ids["parent"] = db.create_run(
            name="parent", config={"generations": 3}, seed=1, initial_assignment=np.arange(8) % 4,
            preset="demo",
        )  # fmt: skip
        for g in range(3):
            merge = None if g != 1 else MergeRecord(
                rng.normal(size=(4, 5)), rng.normal(size=(2, 5)), np.arange(8) % 2, 0.5,
                np.array([2, 2]),
            )  # fmt: skip
            db.record_generation(ids["parent"], GenerationRecord(g, rng.normal(size=4), 0.1, 0.1,
                                 4, 10, 0.0), state(g), merge=merge)  # fmt: skip
        db.set_status(ids["parent"], RunStatus.FINISHED)
        [event] = db.merge_events(ids["parent"])
        ids["child"] = db.create_run(name="child", config={"generations": 3}, seed=1,
                                     initial_assignment=np.arange(8) % 2, preset="demo",
                                     branched_from_merge_id=event.id)  # fmt: skip
        db.record_generation(ids["child"], GenerationRecord(2, rng.normal(size=4), 0.1, 0.1, 2,
                             10, 0.0), state(2))  # fmt: skip
        db.set_status(ids["child"], RunStatus.FINISHED)
        ids["other"] = db.create_run(name="other", config={"generations": 2}, seed=2,
                                     initial_assignment=None, preset="static")  # fmt: skip
        for g in range(2):
            db.record_generation(ids["other"], GenerationRecord(g, rng.normal(size=4) + 5, 0.1,
                                 0.1, 0, 10, 0.0), state(g))  # fmt: skip
        db.set_status(ids["other"], RunStatus.INTERRUPTED)
        ids["busy"] = db.create_run(name="busy", config={}, seed=3, initial_assignment=None)
    return ids


def test_rm_refuses_running_asks_for_branches_and_leaves_others_bit_identical(
    database_url,  # noqa: F811
):
    db = database_url
    ids = make_runs(db)
    other = antmorph("export", "other", db=db).stdout
    busy = antmorph("rm", "busy", "--yes", db=db, check=False)
    assert busy.returncode == 1 and f"process {os.getpid()} on this host" in busy.stderr
    declined = antmorph("rm", "parent", db=db, check=False, stdin="n\n")
    assert declined.returncode == 1 and "'child'" in declined.stderr  # it asked, naming it
    names = [run["name"] for run in json.loads(antmorph("runs", "--json", db=db).stdout)]
    assert names == ["parent", "child", "other", "busy"]
    deleted = antmorph("rm", "parent", db=db, stdin="y\n")
    assert deleted.stdout.splitlines() == [
        f"deleted run {ids['parent']} (parent)", f"deleted run {ids['child']} (child)"
    ]
    names = [run["name"] for run in json.loads(antmorph("runs", "--json", db=db).stdout)]
    assert names == ["other", "busy"]
    assert antmorph("export", "other", db=db).stdout == other
    assert antmorph("db", "check", db=db).returncode == 0
    gone = antmorph("show", "parent", db=db, check=False)
    assert gone.returncode == 1 and "no run with name 'parent'" in gone.stderr


def test_rename_tag_note_and_the_runs_filters(tmp_path):
    db = str(tmp_path / "runs.db")
    ids = make_runs(db)
    antmorph("rename", "other", "static-s2", db=db)
    digits = antmorph("rename", "static-s2", "12", db=db, check=False)
    assert digits.returncode == 1 and "would read as a run id" in digits.stderr
    antmorph("tag", "parent", "paper", "seed-1", db=db)
    antmorph("tag", "child", "paper", db=db)
    antmorph("tag", "parent", "seed-1", "--untag", db=db)
    antmorph("note", str(ids["child"]), "the 2-rule branch [red]", db=db)
    assert antmorph("note", "child", db=db).stdout.strip() == "the 2-rule branch [red]"
    shown = antmorph("show", "child", db=db).stdout
    assert "note: the 2-rule branch [red]" in shown and "tags: paper" in shown

    def names(*filters: str) -> list[str]:
        listed = json.loads(antmorph("runs", "--json", *filters, db=db).stdout)
        return [run["name"] for run in listed]

    assert names("--tag", "paper") == ["parent", "child"]
    assert names("--state", "finished") == ["parent", "child"]
    assert names("--state", "INTERRUPTED", "--state", "RUNNING") == ["static-s2", "busy"]
    assert names("--preset", "static") == ["static-s2"]
    assert names("--name", "*ar*") == ["parent"]
    assert names("--sort", "best", "--limit", "1") == ["static-s2"]  # fitness + 5
    assert names("--sort", "name") == ["busy", "child", "parent", "static-s2"]
    [child] = json.loads(antmorph("runs", "--json", "--name", "child", db=db).stdout)
    assert child["tags"] == ["paper"] and child["parent_run_id"] == ids["parent"]
    assert child["note"] == "the 2-rule branch [red]"
    table = antmorph("runs", "--tag", "paper", db=db).stdout
    assert "parent" in table and "static-s2" not in table
    bad = antmorph("runs", "--state", "DONE", db=db, check=False)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr


pytestmark = pytest.mark.timeout(900)


def test_ids_a_user_saw_never_name_another_run_after_rm(database_url, cli):  # noqa: F811
    """Before schema 5, SQLite gave the largest id again once its row was gone: `rm` of the
    newest run, and the next run (its merge event, its evaluation batch) took its id."""
    import sqlalchemy as sa

    from antmorph.store import EvaluationEpisode

    db = database_url
    ids = make_runs(db)
    episode = EvaluationEpisode("standard", (0.4,) * 4, 0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 5, "walk")
    with RunStore(db) as store:
        store.set_status(ids["busy"], RunStatus.FINISHED)
        batch = store.record_evaluation(ids["busy"], 1, [episode], max_steps=5)
        [event] = store.merge_events(ids["parent"])
    for name in ("busy", "parent"):  # the newest run, then a run with a merge and a branch
        assert cli("rm", name, "--yes", "--db", db).exit_code == 0
    with RunStore(db) as store:
        again = store.create_run(name="again", config={"generations": 3}, seed=1,
                                 initial_assignment=np.arange(8) % 4)  # fmt: skip
        merge = MergeRecord(np.ones((4, 5)), np.ones((2, 5)), np.arange(8) % 2, 0.5,
                            np.array([2, 2]))  # fmt: skip
        new_event = store.record_generation(again, GenerationRecord(0, np.ones(4), 0.1, 0.1, 4,
                                            10, 0.0), state(0), merge=merge)  # fmt: skip
        new_batch = store.record_evaluation(again, 0, [episode], max_steps=5)
        with store._engine.connect() as connection:
            sessions = connection.execute(sa.text("SELECT run_id FROM run_sessions")).scalars()
            assert sorted(sessions) == sorted([ids["other"], again])  # rm took its sessions
    assert again > max(ids.values())
    assert new_event > event.id and new_batch > batch
    listed = json.loads(cli("runs", "--json", "--db", db).stdout)
    assert [(run["id"], run["name"]) for run in listed] == [(ids["other"], "other"),
                                                           (again, "again")]  # fmt: skip
    gone = cli("show", str(ids["busy"]), "--db", db)
    assert gone.exit_code == 1 and f"no run with id {ids['busy']}" in gone.stderr
