"""Managing runs through the real command line: rm, rename, tag, note, and the runs filters."""

from __future__ import annotations

import contextlib
import json
import os
import time

import numpy as np
import pytest
from conftest import antmorph_here, digest
from stores import database_url  # noqa: F401  (the backend fixture)

from antmorph.evolution.es import ESState
from antmorph.store import GenerationRecord, MergeRecord, RunStatus, RunStore


def antmorph(*args: str, db: str, check: bool = True, stdin: str | None = None):
    """In this process (tests/conftest.py), listings 200 columns wide; the live runs below are
    real processes."""
    return antmorph_here(*args, db=db, check=check, input=stdin, columns=200)


def state(generation: int, size: int = 20) -> bytes:
    mean = np.full(size, float(generation))
    return ESState(
        mean, np.zeros(size), np.zeros(size), generation, 0.1, 0.1, generation + 1
    ).to_bytes()


def make_runs(db_url: str) -> dict[str, int]:
    """parent (a merge at generation 1) ← child (its branch), other, busy (RUNNING, held by this
    process), in a real database."""
    rng = np.random.default_rng(0)
    with RunStore(db_url) as db:
        ids = {}
        ids["parent"] = db.create_run(
            name="parent",
            config={"generations": 3},
            seed=1,
            initial_assignment=np.arange(8) % 4,
            preset="demo",
        )
        for g in range(3):
            merge = (
                None
                if g != 1
                else MergeRecord(
                    rng.normal(size=(4, 5)),
                    rng.normal(size=(2, 5)),
                    np.arange(8) % 2,
                    0.5,
                    np.array([2, 2]),
                )
            )
            db.record_generation(
                ids["parent"],
                GenerationRecord(g, rng.normal(size=4), 0.1, 0.1, 4, 10, 0.0),
                state(g),
                merge=merge,
            )
        db.set_status(ids["parent"], RunStatus.FINISHED)
        [event] = db.merge_events(ids["parent"])
        ids["child"] = db.create_run(
            name="child",
            config={"generations": 3},
            seed=1,
            initial_assignment=np.arange(8) % 2,
            preset="demo",
            branched_from_merge_id=event.id,
        )
        db.record_generation(
            ids["child"], GenerationRecord(2, rng.normal(size=4), 0.1, 0.1, 2, 10, 0.0), state(2)
        )
        db.set_status(ids["child"], RunStatus.FINISHED)
        ids["other"] = db.create_run(
            name="other",
            config={"generations": 2},
            seed=2,
            initial_assignment=None,
            preset="static",
        )
        for g in range(2):
            db.record_generation(
                ids["other"],
                GenerationRecord(g, rng.normal(size=4) + 5, 0.1, 0.1, 0, 10, 0.0),
                state(g),
            )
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
        f"deleted run {ids['parent']} (parent)",
        f"deleted run {ids['child']} (child)",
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


def test_rm_rename_tag_and_note_print_what_they_did_as_json(tmp_path):
    """For scripts: each prints one JSON value, the names as stored, and changes what it says."""
    db = str(tmp_path / "runs.db")
    ids = make_runs(db)

    def as_json(*args: str, stdin: str | None = None):
        return json.loads(antmorph(*args, "--json", db=db, stdin=stdin).stdout)

    renamed = as_json("rename", "other", "static «s2»")
    assert renamed == {
        "id": ids["other"],
        "old_name": "other",
        "name": "static «s2»",
        "tags": [],
        "note": None,
    }
    labels = {key: value for key, value in renamed.items() if key != "old_name"}
    assert as_json("tag", "static «s2»", "b", "a") == {**labels, "tags": ["a", "b"]}
    assert as_json("tag", str(ids["other"]), "--untag", "b") == {**labels, "tags": ["a"]}
    assert as_json("note", "child", "two rules")["note"] == "two rules"
    assert as_json("note", "child") == {
        "id": ids["child"],
        "name": "child",
        "tags": [],
        "note": "two rules",
    }
    hostile = "red \x9b31m, reversed \u202e, tag \U000e0001, DEL \x7f «kept»"
    printed = antmorph("note", "child", hostile, "--json", db=db).stdout
    assert json.loads(printed)["note"] == hostile  # the same value to a parser ...
    assert "«kept»" in printed and not any(c in printed for c in "\x9b\u202e\U000e0001\x7f")
    assert "\\u009b31m" in printed  # ... and to a terminal, text it shows, not a sequence
    assert as_json("note", "child", "--clear")["note"] is None
    assert as_json("rm", "parent", stdin="y\n") == [
        {"id": ids["parent"], "name": "parent"},
        {"id": ids["child"], "name": "child"},
    ]
    names = [run["name"] for run in json.loads(antmorph("runs", "--json", db=db).stdout)]
    assert names == ["static «s2»", "busy"]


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
        again = store.create_run(
            name="again", config={"generations": 3}, seed=1, initial_assignment=np.arange(8) % 4
        )
        merge = MergeRecord(
            np.ones((4, 5)), np.ones((2, 5)), np.arange(8) % 2, 0.5, np.array([2, 2])
        )
        new_event = store.record_generation(
            again, GenerationRecord(0, np.ones(4), 0.1, 0.1, 4, 10, 0.0), state(0), merge=merge
        )
        new_batch = store.record_evaluation(again, 0, [episode], max_steps=5)
        assert again > max(ids.values())
        assert new_event > event.id and new_batch > batch
        with store._engine.connect() as connection:
            sessions = connection.execute(sa.text("SELECT run_id FROM run_sessions")).scalars()
            assert sorted(sessions) == sorted([ids["other"], again])  # rm took its sessions
    listed = json.loads(cli("runs", "--json", "--db", db).stdout)
    assert [(run["id"], run["name"]) for run in listed] == [
        (ids["other"], "other"),
        (again, "again"),
    ]
    gone = cli("show", str(ids["busy"]), "--db", db)
    assert gone.exit_code == 1 and f"no run with id {ids['busy']}" in gone.stderr


# -- a run held by a live process: real processes, driven by what the database shows ----------


def test_resume_of_a_finished_run_is_refused_and_changes_nothing(tmp_path, cli):
    from conftest import assert_one_error_line

    db = tmp_path / "runs.db"
    quick = [
        "--preset",
        "demo",
        "--generations",
        "2",
        "--popsize",
        "4",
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
    assert cli("run", *quick, "--name", "x", "--db", db).exit_code == 0
    before = digest(db)
    for ref in ("x", "1"):
        refused = cli("resume", ref, "--executor", "serial", "--db", db)
        assert_one_error_line(
            refused, "run 1 (x) is FINISHED; nothing to resume (branch or evaluate it)"
        )
    assert digest(db) == before


@pytest.mark.e2e
def test_a_live_run_is_never_deleted_and_its_last_line_has_its_current_name(tmp_path, cli):
    """rm is refused while a run's process holds it: before its first commit, just after a
    resume, while its workers stop after the last generation; a rename meanwhile shows in the
    command's last line."""
    import signal

    from conftest import assert_one_error_line
    from processes import (
        SLOW,
        committed,
        finish,
        resume,
        run_row,
        running,
        start,
        stop,
        wait_until,
        workers,
    )

    db = tmp_path / "runs.db"
    # 8 generations: the resume has 7 to run, so the moment just after it takes the run (before
    # its first commit) lasts long enough to be caught even on a machine so loaded that a
    # generation takes seconds (with 3, a resume once finished both before the poll saw it)
    first = start(
        "run", *SLOW, "--generations", "8", "--executor", "serial", "--name", "busy2", db=db
    )
    wait_until(lambda: run_row(db), first, "the run's row")  # created with its holder
    stop(first.pid)
    try:
        assert committed(db) == 0
        assert_one_error_line(
            cli("rm", "busy2", "--yes", "--db", db),
            "is running",
            f"process {first.pid} on this host",
        )
    finally:
        resume(first.pid)
    wait_until(lambda: committed(db) >= 1, first, "a committed generation")
    stop(first.pid)  # so that the count below is the one the Ctrl-C lands on
    at = committed(db)
    first.send_signal(signal.SIGINT)
    resume(first.pid)
    interrupted = finish(first)
    # under heavy load this run once finished with exit 0 (Ctrl-C late or lost; not reproduced in
    # 40 runs of the same steps outside pytest): the message says where the Ctrl-C landed
    assert interrupted.returncode == 130, f"Ctrl-C at {at} of 8 generations: {interrupted.stderr}"
    assert run_row(db)[2] == "INTERRUPTED"
    before = committed(db)

    again = start("resume", "busy2", "--workers", "2", db=db)
    wait_until(lambda: run_row(db)[2:] == ("RUNNING", again.pid), again, "its new holder")
    stop(again.pid)
    try:
        stored = committed(db)
        assert_one_error_line(cli("rm", "1", "--yes", "--db", db), "is running")
        assert cli("rename", "busy2", "renamed", "--db", db).exit_code == 0
    finally:
        resume(again.pid)
    assert stored == before  # nothing committed yet by the resume

    # The last generation committed: the run stays RUNNING, and so undeletable, while any of
    # its workers is alive. Stopped here by SIGSTOP, they make the master wait (a second each,
    # then it kills them); the master is let into that wait, then stopped again for the check,
    # so that the run cannot finish between the look at its row and the rm (under load that
    # second once ran out there, and rm rightly deleted a FINISHED run).
    wait_until(lambda: committed(db) == 8, again, "the last generation")
    stop(again.pid)
    pool = workers(again.pid)
    for worker in pool:
        # a worker may have ended already: the master can be stopping its pool when SIGSTOP
        # lands, and a worker that is gone holds nothing up
        with contextlib.suppress(ProcessLookupError):
            stop(worker)
    resume(again.pid)
    time.sleep(0.3)  # under the second the master gives a stopped worker
    stop(again.pid)
    try:
        if any(running(worker) for worker in pool):
            assert run_row(db)[2] == "RUNNING"
            assert_one_error_line(cli("rm", "renamed", "--yes", "--db", db), "is running")
        resume(again.pid)
        state = wait_until(
            lambda: run_row(db)[2] != "RUNNING" and run_row(db)[2], again, "the end of the run"
        )
        assert state == "FINISHED" and not any(running(worker) for worker in pool)
    finally:
        resume(again.pid)
        for worker in pool:
            if running(worker):
                os.kill(worker, signal.SIGKILL)
    result = finish(again)
    assert result.returncode == 0, result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith("run 1 (renamed) finished")


@pytest.mark.e2e
def test_a_run_deleted_under_its_holder_stops_it_with_one_line(tmp_path):
    """Only by hand (rm refuses): the row deleted behind the holder's back with raw SQL."""
    import sqlite3

    from conftest import assert_one_error_line
    from processes import SLOW, committed, finish, resume, start, stop, wait_until

    db = tmp_path / "runs.db"
    process = start(
        "run", *SLOW, "--generations", "4", "--executor", "serial", "--name", "busy2", db=db
    )
    wait_until(lambda: committed(db) >= 1, process, "a committed generation")
    stop(process.pid)
    try:
        stored = committed(db)
        with sqlite3.connect(db) as connection:  # foreign keys off: the row alone goes
            connection.execute("DELETE FROM runs WHERE name = 'busy2'")
    finally:
        resume(process.pid)
    result = finish(process)
    assert_one_error_line(
        result, "run 1 (busy2) was deleted while it trained; nothing more is stored"
    )
    assert committed(db) == stored
