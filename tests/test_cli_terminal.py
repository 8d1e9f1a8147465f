"""The first screens a newcomer sees at 80 × 24 (issue 35) and the live views (issue 34): runs
and study show in a compact form that cuts no name, state or number; short default run names;
progress lines and JSON events that name the run by id and current name; the next step's
protocol fitted to the run; `runs --watch` and `study show --watch` in a real terminal."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from conftest import antmorph_here

import antmorph
from antmorph import RunInterruptedError

TINY = [
    "--generations",
    "3",
    "--popsize",
    "4",
    "--episode-steps",
    "20",
    "--set",
    "n_rules=16",
    "--merge-at",
    "1",
    "--executor",
    "serial",
]
"""A run with a merge after generation 0 (merge event 1), in a second."""
SETTINGS = {"generations": 3, "popsize": 4, "episode_steps": 20, "n_rules": 16, "merge_at": (1,)}
"""The same run through the API."""


def run(*args: object, db: Path, columns: int = 80):
    return antmorph_here(*args, db=db, columns=columns, check=True)


def records(stderr: str) -> list[dict]:
    return [json.loads(line) for line in stderr.splitlines()]


def interrupted(db: Path, name: str) -> None:
    """A run stopped by KeyboardInterrupt after generation 0: INTERRUPTED, one generation done."""

    def stop(report) -> None:
        if report.generation == 0:
            raise KeyboardInterrupt

    with antmorph.open(db, write=True, create=True) as client, pytest.raises(RunInterruptedError):
        client.train("demo", name=name, executor="serial", on_generation=stop, **SETTINGS)


# -- default names ---------------------------------------------------------------------------


def test_default_names_are_the_preset_and_seed_numbered_only_where_taken(tmp_path):
    """Before: demo-s0-20261223-224556, three lines of a name column at 80 columns."""
    db = tmp_path / "runs.db"
    for seed in (0, 0, 1, 0):
        run("run", "--preset", "demo", *TINY, "--seed", seed, "--quiet", db=db)
    names = [r["name"] for r in json.loads(run("runs", "--json", db=db).stdout)]
    assert names == ["demo-s0", "demo-s0-2", "demo-s1", "demo-s0-3"]
    run("rm", "demo-s0-2", "--yes", db=db)
    run("run", "--preset", "demo", *TINY, "--quiet", db=db)  # the first free one again
    assert json.loads(run("runs", "--json", db=db).stdout)[-1]["name"] == "demo-s0-2"


# -- progress names the run ------------------------------------------------------------------


def test_every_progress_line_names_the_run_by_id_and_name(tmp_path):
    """Before: `run --name big` labelled its lines `demo generation 0 done`, with the preset."""
    db = tmp_path / "runs.db"
    lines = run("run", "--preset", "demo", *TINY, "--name", "big", db=db).stderr.splitlines()
    generations = [line for line in lines if " generation " in line and " done (" in line]
    assert len(generations) == 3 and all(" run 1 (big) generation " in g for g in generations)
    merge = [line for line in lines if "merge after generation 0" in line]
    assert merge and " run 1 (big) merge after generation 0: 16 → 8 rules" in merge[0]
    # the format benchmarks and people grep: `generation N done (k/K) mean …`
    assert re.search(r" generation 2 done \(3/3\) mean \S+ max \S+ rules 8 ", generations[-1])


def test_json_events_of_a_branch_carry_the_run_id_and_name(tmp_path):
    """Before: a branch's events carried `"label": "branch 8 rules"` and nothing else."""
    db = tmp_path / "runs.db"
    run("run", "--preset", "demo", *TINY, "--name", "big", "--quiet", db=db)
    stderr = run(
        "branch", "--from-merge", 1, "--generations", 4, "--executor", "serial",
        "--log-format", "json", db=db,
    ).stderr  # fmt: skip
    events = records(stderr)
    assert {e["event"] for e in events} == {"progress", "finished"}
    for event in events:
        assert (event["run_id"], event["name"], event["label"]) == (
            2,
            "big-8rules",
            "run 2 (big-8rules)",
        )
    assert [e["generation"] for e in events if e["event"] == "progress"] == [1, 2, 3]


def test_a_resumed_run_and_its_evaluation_are_named_as_every_other_line(tmp_path):
    db = tmp_path / "runs.db"
    interrupted(db, "py")
    lines = run("resume", "py", "--executor", "serial", "--log-format", "text", db=db).stderr
    progress = [line for line in lines.splitlines() if " done (" in line]
    assert len(progress) == 2 and all(" run 1 (py) generation " in line for line in progress)
    evaluation = run(
        "evaluate", "py", "--protocol", "t", "--morphologies", "standard", "--episodes", 1,
        "--episode-steps", 5, "--executor", "serial", "--log-format", "json", db=db,
    ).stderr  # fmt: skip
    progress = [e for e in records(evaluation) if e["event"] == "progress"]
    assert progress and all((e["run_id"], e["name"]) == (1, "py") for e in progress)
    assert progress[-1]["label"] == "evaluate run 1 (py)"


def test_a_policy_from_elsewhere_is_named_by_its_run_once_it_has_one(tmp_path, monkeypatch):
    """`evaluate --policy`: the run that keeps its scores exists once the first chunk is stored;
    from then on each line names it, as a run's evaluation is named (and on a second call, which
    finds it, from the first line)."""
    (tmp_path / "still_policy.py").write_text(
        "import numpy as np\ndef act(obs):\n    return np.zeros(8)\n"
    )
    monkeypatch.chdir(tmp_path)
    db = tmp_path / "runs.db"
    protocol = ["--protocol", "t", "--morphologies", "standard", "--episode-steps", 5]
    for first in (None, 1):  # the second call finds the run, and has nothing left to play
        said = run("evaluate", "--policy", "still_policy:act", *protocol, "--episodes", 150,
                   "--log-format", "json", db=db).stderr  # fmt: skip
        progress = [e for e in records(said) if e["event"] == "progress"]
        assert progress[0].get("run_id") == first
        assert (progress[-1]["run_id"], progress[-1]["name"]) == (1, "act-s0")
        assert progress[-1]["label"] == "evaluate run 1 (act-s0)"


def test_a_run_renamed_while_it_trains_is_reported_under_its_new_name(tmp_path):
    """The name a progress line shows is the one the last commit read (`rename` in another
    process while the run trains): the next report says it."""
    db = tmp_path / "runs.db"
    seen = []

    def rename_after_generation_0(report) -> None:
        seen.append(report.name)
        if report.generation == 0:
            with antmorph.open(db, write=True) as other:
                other.rename(report.run_id, "renamed")

    with antmorph.open(db, write=True, create=True) as client:
        client.train(
            "demo", name="first", executor="serial", on_generation=rename_after_generation_0,
            **SETTINGS,
        )  # fmt: skip
    assert seen == ["first", "renamed", "renamed"]


def test_the_bar_shows_the_count_once_and_names_the_run(tmp_path):
    """Before: `3/3  generation 2`, two numbers a unit apart, under the preset's name."""
    stderr = antmorph_here(
        "run", "--preset", "demo", *TINY, "--name", "big", "--log-format", "bar",
        db=tmp_path / "runs.db", columns=80, check=True,
    ).stderr  # fmt: skip
    bar = [line for line in stderr.splitlines() if "3/3" in line and "eta" in line][-1]
    assert bar.startswith("run 1 (big)  ") and "  3/3  mean" in bar and "generation" not in bar
    assert len(bar) <= 80


# -- the next step ---------------------------------------------------------------------------


def test_the_hint_after_a_short_run_scores_it_under_quick_and_a_paper_run_under_paper(tmp_path):
    """Before: `next: antmorph evaluate 1` after the demo: the paper's 3,100 episodes, nine
    times its training."""
    from antmorph.cli.hints import fitting_protocol
    from antmorph.evolution.presets import PRESETS

    db = tmp_path / "runs.db"
    last = run("run", "--preset", "demo", *TINY, "--quiet", db=db).stderr.splitlines()[-1]
    assert last.endswith(f"next: antmorph evaluate 1 --protocol quick --db {db}"), last
    assert fitting_protocol(PRESETS["demo"].to_dict()) == "quick"
    assert fitting_protocol(PRESETS["evolve-merge"].to_dict()) == "paper"
    assert fitting_protocol(PRESETS["small-static"].to_dict()) == "paper"


def test_a_report_empty_under_its_protocol_names_the_one_with_evaluations(trained_copy):
    """Before: `report` after `evaluate --protocol quick` printed an empty Table 1 and a
    lineage, and nothing said that the scores were under another protocol."""
    db = trained_copy
    shown = " ".join(run("report", db=db).stdout.split())  # the line as read, unwrapped
    assert shown.endswith(
        "no run is scored under protocol paper; the runs have evaluations under tiny: "
        f"`antmorph report --protocol tiny --db {db}`"
    )
    assert "no run is scored" not in run("report", "--protocol", "tiny", db=db).stdout


# -- runs at 80 columns ----------------------------------------------------------------------


def test_runs_at_80_columns_cut_no_name_state_or_number(tmp_path):
    """Before: a boxed table that folded `demo-s0-20261223-224556` onto three lines and showed
    `INTERRUPT…`."""
    db = tmp_path / "runs.db"
    interrupted(db, "a-rather-long-run-name-of-a-study-s4")
    run("run", "--preset", "demo", *TINY, "--quiet", db=db)
    listing = run("runs", db=db).stdout.splitlines()
    head = listing[1].split()
    assert head[:3] == ["id", "state", "gens"] and head[-1] == "name", listing
    rows = {line.split()[0]: line for line in listing[2:4]}
    assert rows["1"].split()[1:3] == ["INTERRUPTED", "1/3"]
    assert rows["1"].endswith("  a-rather-long-run-name-of-a-study-s4")
    assert rows["2"].split()[1:3] == ["FINISHED", "3/3"] and rows["2"].endswith("  demo-s0")
    assert all(len(line) <= 80 for line in listing[1:]) and "…" not in "".join(listing)
    assert "┃" in run("runs", db=db, columns=160).stdout  # the boxed table where it fits


# -- study show at 80 × 24 -------------------------------------------------------------------


@pytest.fixture
def study_db(tmp_path) -> Path:
    """A study of 31 tasks (5 seeds of two models), one DONE, one FAILED, one RUNNING (claimed
    by this process, as `study run` claims them), the rest PENDING."""
    from conftest import TINY_STUDY

    from antmorph.store.studies import StudyStore

    db = tmp_path / "runs.db"
    args = [a if a != "0,1" else "0,1,2,3,4" for a in TINY_STUDY]
    run("study", "create", "big", *args, db=db)
    with StudyStore(db) as studies:
        study_id = studies.get("big").id
        studies.finish(studies.claim(study_id))
        studies.fail(studies.claim(study_id), "boom: the second task\nits traceback")
        studies.claim(study_id)
    return db


def test_study_show_fits_a_screen_with_the_tasks_that_need_an_eye(study_db):
    """Before: every task of 31 in a boxed table, ~60 lines at 80 columns."""
    lines = run("study", "show", "big", db=study_db).stdout.splitlines()
    assert len(lines) <= 24 and all(len(line) <= 80 for line in lines), lines
    assert lines[0] == "study big (quick scale, protocol tiny): 31 tasks", lines
    assert lines[1] == "28 PENDING, 1 RUNNING, 1 DONE, 1 FAILED"
    assert lines[2] == "done: runs 1/10, branches 0/5, evaluations 0/15, report 0/1"
    assert lines[3].split() == ["task", "state", "progress", "run", "holder"]
    rows = [line for line in lines[4:] if not line.startswith("(") and " failed: " not in line]
    states = [row.split()[1] for row in rows]
    assert states[:2] == ["FAILED", "RUNNING"] and set(states[2:]) == {"PENDING"}, lines
    assert "DONE" not in states  # counted above, not listed
    assert any(line.startswith("(not listed: ") and "1 DONE" in line for line in lines)
    assert lines[-1].endswith("failed: boom: the second task")
    every = run("study", "show", "big", "--all", db=study_db).stdout
    listed = [line.split()[1] for line in every.splitlines()[4:] if " failed: " not in line]
    assert len(listed) == 31 and listed.count("DONE") == 1


def test_study_show_state_filters(study_db):
    running = run("study", "show", "big", "--state", "running", db=study_db).stdout.splitlines()
    assert [line.split()[1] for line in running[4:]] == ["RUNNING"]
    pending = run("study", "show", "big", "--state", "PENDING", db=study_db).stdout
    assert pending.count(" PENDING ") == 28  # every one: a filter lists all it matches
    assert "no task is STALE" in run("study", "show", "big", "--state", "STALE", db=study_db).stdout
    shown = json.loads(
        run("study", "show", "big", "--json", "--state", "FAILED", db=study_db).stdout
    )
    assert [t["state"] for t in shown["tasks"]] == ["FAILED"] and shown["counts"]["PENDING"] == 28


# -- the live views, in a real terminal ------------------------------------------------------


def in_a_terminal(*args: object, keys: bytes, until: bytes) -> tuple[int, bytes, list]:
    """``python -m antmorph ARGS`` on a pseudo-terminal of 80 × 24: once its output holds
    ``until``, ``keys`` are typed; returns its exit status, everything it wrote, and the
    terminal's modes after it ended (a watch leaves them as it found them)."""
    import fcntl
    import os
    import pty
    import select
    import struct
    import sys
    import termios
    import time

    from processes import command_of, default_sigint

    deadline_s = 120.0  # a listing is a second's work: no end by then is a hang

    pid, master = pty.fork()
    if pid == 0:  # the child: a terminal of its own, as a shell would start it
        default_sigint()
        os.environ.update(TERM="xterm-256color", COLUMNS="80", LINES="24")
        os.execv(sys.executable, command_of(*args))
    fcntl.ioctl(master, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    before = termios.tcgetattr(master)
    out, typed, deadline = b"", False, time.time() + deadline_s
    while time.time() < deadline:
        if not typed and until in out:
            os.write(master, keys)
            typed = True
        if select.select([master], [], [], 1.0)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child has ended: its side of the terminal is closed
                break
            if not chunk:
                break
            out += chunk
    else:
        os.kill(pid, 9)
        raise AssertionError(f"no end after {deadline_s} s: {out[-2000:]!r}")
    after = termios.tcgetattr(master)
    _, status = os.waitpid(pid, 0)
    os.close(master)
    return os.waitstatus_to_exitcode(status), out, [before[3], after[3]]


@pytest.mark.parametrize("key", [b"q", b"\x03"], ids=["q", "ctrl-c"])
def test_runs_watch_redraws_in_place_and_leaves_on_q_or_ctrl_c(tmp_path, key):
    """Before: no --watch (a usage error). q, or Ctrl-C (the terminal's SIGINT), ends it with
    status 0 and no traceback, the terminal's modes as they were."""
    db = tmp_path / "runs.db"
    run("run", "--preset", "demo", *TINY, "--quiet", db=db)
    status, out, (before, after) = in_a_terminal(
        "runs", "--watch", "--interval", "0.5", "--db", db, keys=key, until=b"leaves"
    )
    text = out.decode()
    assert status == 0, text
    assert "demo-s0" in text and "q or Ctrl-C leaves" in text and "Traceback" not in text
    assert after == before  # echo and line editing back on


def test_study_show_watch_follows_the_study_in_a_terminal(study_db):
    status, out, _ = in_a_terminal(
        "study", "show", "big", "--watch", "--db", study_db, keys=b"q", until=b"leaves"
    )
    text = out.decode()
    assert status == 0 and "28 PENDING, 1 RUNNING" in text and "Traceback" not in text


def test_a_watch_whose_output_is_a_file_prints_it_again_until_stopped(tmp_path):
    """stdin and stdout not terminals (nohup, `> log`): the listing again every --interval,
    under its time, until SIGTERM or Ctrl-C; status 0."""
    import signal
    import subprocess

    from processes import command_of, default_sigint, wait_until

    db = tmp_path / "runs.db"
    run("run", "--preset", "demo", *TINY, "--quiet", db=db)
    log = tmp_path / "watch.log"
    with log.open("w") as out:
        watcher = subprocess.Popen(
            command_of("runs", "--watch", "--interval", "0.2", "--db", db),
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=default_sigint,
        )
        wait_until(lambda: log.read_text().count("\n-- ") >= 2, watcher, "a third listing")
        watcher.send_signal(signal.SIGINT)
        assert watcher.wait(timeout=60) == 0, watcher.stderr.read()
    listings = log.read_text().split("-- ")[1:]
    assert len(listings) >= 3 and all("demo-s0" in listing for listing in listings[:2])
    watcher = subprocess.Popen(
        command_of("runs", "--watch", "--interval", "0.2", "--db", db),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_until(lambda: watcher.stdout.readline().startswith("-- "), watcher, "a listing")
    watcher.terminate()
    assert watcher.wait(timeout=60) == 0
    assert "Traceback" not in watcher.stderr.read()


def test_watch_and_json_together_are_refused(cli, tmp_path):
    from conftest import assert_one_error_line

    db = tmp_path / "runs.db"
    run("run", "--preset", "demo", *TINY, "--quiet", db=db)
    assert_one_error_line(cli("runs", "--watch", "--json", "--db", db), "--json prints it once")
    assert_one_error_line(cli("runs", "--interval", "5", "--db", db), "give --watch too")
    missing = cli("study", "show", "nope", "--watch", "--db", db)  # refused before a listing
    assert_one_error_line(missing, "no study named 'nope'")
    assert missing.stdout == ""


def test_runs_of_a_model_or_a_study(cli, trained_copy):
    """`runs --model` and `--study` select as the notebooks' ``db.runs(model=, study=)`` do."""
    listed = cli("runs", "--model", "demo*", "--json", "--db", trained_copy)
    assert [r["name"] for r in json.loads(listed.stdout)] == ["mine"], listed.stderr
    hml = cli("runs", "--model", "demo-hml*", "--db", trained_copy, env={"COLUMNS": "80"}).stdout
    assert hml.splitlines()[-1].endswith("  other") and "mine" not in hml
    none = cli("runs", "--model", "zzzzzzz", "--db", trained_copy)
    assert "no run matches these filters (2 runs" in none.stdout


def test_a_study_runs_progress_names_each_run_it_trains(tmp_path):
    """A study's line at each task's first generation carries the run's id and name, as `run`'s
    own lines do."""
    from conftest import TINY_STUDY

    db = tmp_path / "runs.db"
    args = list(TINY_STUDY)
    args[args.index("0,1")], args[args.index("abcd,evolve-merge")] = "1", "abcd"  # one run
    run("study", "create", "one", *args, "--no-figures", "--report-dir", tmp_path / "r", db=db)
    stderr = run(
        "study", "run", "one", "--executor", "serial", "--log-format", "json", db=db
    ).stderr  # fmt: skip
    started = [e for e in records(stderr) if e["event"] == "task_progress"]
    names = {r["id"]: r["name"] for r in json.loads(run("runs", "--json", db=db).stdout)}
    assert started and all(names[e["run_id"]] == e["name"] for e in started), started
