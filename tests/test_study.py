"""`antmorph study` through the real command line: a tiny study (2 models × 2 seeds, 5
generations of 8, two merges and so one branch per Evolve & Merge run, 2 bodies × 2 episodes of
30 steps) run uninterrupted, SIGKILLed at random moments and restarted, split between two
processes on SQLite and on PostgreSQL, and on a real two-node Ray cluster; every one must leave
the same content, run by run, as the uninterrupted study. Real processes, real databases.
"""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import sqlite3
import subprocess
import threading
import time
from pathlib import Path

import processes
import pytest
from conftest import TINY_STUDY as TINY
from conftest import TRAINED_RUN, assert_one_error_line, digest
from stores import BACKENDS, drop_postgres_database, empty_postgres_database

from antmorph.report.export import export_run
from antmorph.store import RunOfAStudyError, RunStore
from antmorph.store.studies import StudyStore

TASKS = 13  # 4 runs, 2 branches, 6 evaluations, 1 report


def antmorph(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return processes.antmorph(*args, timeout=timeout)


def start(*args: str) -> subprocess.Popen:
    """A real study process (tests/processes.py), for the kills and the concurrent runs."""
    return subprocess.Popen(
        processes.command_of(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def create(db: str, name: str, *extra: str, report: Path | None = None) -> None:
    """The tiny study; its report goes next to a SQLite file (or to ``report``), never into
    the directory the tests run in."""
    where = report or Path(db).parent / f"{name}-report"
    result = antmorph(
        "study", "create", name, "--db", db, *TINY, "--report-dir", str(where), *extra
    )
    assert result.returncode == 0, result.stderr


def contents(db: str, name: str) -> dict[str, dict]:
    """Every run of the study as `antmorph export --content-only` has it, by run name less the
    study's name."""
    with RunStore(db, create=False) as store, StudyStore(db) as studies:
        info = studies.get(name)
        names = [t.spec["name"] for t in info.tasks if t.kind in ("run", "branch")]
        return {n[len(name) :]: export_run(store, n, content_only=True) for n in names}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted study on the process pool, with its report and figures."""
    directory = tmp_path_factory.mktemp("reference")
    db = str(directory / "study.db")
    create(db, "ref", report=directory / "report")
    result = antmorph("study", "run", "ref", "--db", db, "--workers", "2", "--log-format", "json")
    assert result.returncode == 0, result.stderr
    return db, contents(db, "ref"), directory / "report"


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.xdist_group("study_reference")  # shares the module's `reference`
def test_an_uninterrupted_study_runs_every_task_after_its_dependencies(reference):
    db, runs, report = reference
    with StudyStore(db) as studies, RunStore(db, create=False) as store:
        info = studies.get("ref")
        assert info.done and len(info.tasks) == TASKS
        by_key = {t.key: t for t in info.tasks}
        for task in info.tasks:
            assert task.attempts == 1
            for key in task.depends:
                other = by_key[key]
                if task.kind == "branch":  # from the merge, not the end of its parent
                    parent = store.get_run(other.spec["name"])
                    merged = next(
                        m
                        for m in store.merge_events(parent.id)
                        if m.generation == task.spec["merge_generation"] - 1
                    )
                    assert task.started_at >= merged.recorded_at
                else:
                    assert task.started_at >= other.finished_at, (task.key, key)
    assert len(runs) == 6 and all(r["generations"] for r in runs.values())
    assert all(
        runs[f"-evolve-merge-s{s}-176rules"]["run"]["config"]["merge_at"] == [] for s in (0, 1)
    )
    table = (report / "table1.txt").read_text()
    assert "Table 1" in table and "176 rules" in table
    assert json.loads((report / "report.json").read_text())["rows"]
    assert sorted(p.suffix for p in (report / "figures").iterdir())[0] == ".png"


def progress(db: str) -> int:
    """Rows the study has committed so far: generations and evaluation episodes."""
    if not Path(db).exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30) as connection:
            return sum(
                connection.execute(f"SELECT count(*) FROM {table}").fetchone()[0]
                for table in ("generations", "evaluations")
            )
    except sqlite3.OperationalError:
        return 0


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.xdist_group("study_reference")  # shares the module's `reference`
def test_sigkill_at_random_moments_then_restart_gives_the_uninterrupted_content(
    reference, tmp_path
):
    """Each kill lands at a random commit of the study (a generation or an evaluation row),
    plus a random fraction of a second into the work after it: the kill points are events, so
    a faster machine moves them in time but not in the study."""
    reference_db, expected, _ = reference
    total = progress(reference_db)
    db = str(tmp_path / "study.db")
    create(db, "ref", "--no-figures")
    rng = random.Random(12)
    points = sorted(rng.sample(range(1, total), 5))
    for point in points:
        process = start("study", "run", "ref", "--db", db, "--executor", "serial", "--quiet")
        deadline = time.time() + 300
        while progress(db) < point and process.poll() is None:
            assert time.time() < deadline, f"the study made no progress to commit {point}"
            time.sleep(0.002)
        assert process.poll() is None, process.communicate()  # the study ended too soon
        time.sleep(rng.uniform(0.0, 0.3))
        process.send_signal(signal.SIGKILL)
        process.wait()
    process = start("study", "run", "ref", "--db", db, "--executor", "serial", "--quiet")
    _, stderr = process.communicate(timeout=600)
    assert process.returncode == 0, stderr
    assert contents(db, "ref") == expected
    with StudyStore(db) as studies:
        info = studies.get("ref")
        assert info.done
        assert max(t.attempts for t in info.tasks) > 1  # some task was taken over after a kill


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.xdist_group("study_reference")  # shares the module's `reference`
def test_two_concurrent_study_runs_never_take_the_same_task(backend, reference, tmp_path):
    _, expected, _ = reference
    db = str(tmp_path / "study.db") if backend == "sqlite" else empty_postgres_database()
    try:
        create(db, "ref", "--no-figures", report=tmp_path / "report")
        processes = [
            start("study", "run", "ref", "--db", db, "--executor", "serial", "--log-format", "json")
            for _ in range(2)
        ]
        taken = []
        for process in processes:
            _, stderr = process.communicate(timeout=600)
            assert process.returncode == 0, stderr
            records = [json.loads(line) for line in stderr.splitlines() if line.startswith("{")]
            taken.append({r["task"] for r in records if r["event"] == "task_started"})
        assert taken[0].isdisjoint(taken[1]) and all(taken)
        assert len(taken[0] | taken[1]) == TASKS
        with StudyStore(db) as studies:
            assert all(t.attempts == 1 and t.state == "DONE" for t in studies.get("ref").tasks)
        assert contents(db, "ref") == expected
    finally:
        if backend == "postgresql":
            drop_postgres_database(db)


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.ray
@pytest.mark.xdist_group("study_reference")  # shares the module's `reference`
def test_a_study_on_a_two_node_ray_cluster_equals_the_process_pool(reference, tmp_path):
    ray_cluster_utils = pytest.importorskip("ray.cluster_utils")
    _, expected, _ = reference
    db = str(tmp_path / "study.db")
    create(db, "ref", "--no-figures")
    cluster = ray_cluster_utils.Cluster(
        initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False}
    )
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        result = antmorph(
            "study",
            "run",
            "ref",
            "--db",
            db,
            "--executor",
            "ray",
            "--ray-address",
            cluster.address,
            "--concurrent-runs",
            "2",
            "--quiet",
        )
        assert result.returncode == 0, result.stderr
    finally:
        cluster.shutdown()
    assert contents(db, "ref") == expected


def test_bad_studies_are_one_line_and_leave_the_database_as_it_was(tmp_path):
    from conftest import antmorph_here

    db = tmp_path / "study.db"
    create(str(db), "mine", "--no-figures")
    sqlite3.connect(db).close()  # fold the WAL into the file: the digest covers everything
    before = digest(db)
    cases = [
        (
            [
                "create",
                "x",
                *TINY,
                "--protocol",
                "nonsense",
                "--morphologies",
                "",
            ],
            "names no body",
        ),
        (["create", "x", "--protocol", "nonsense"], "unknown evaluation protocol 'nonsense'"),
        (["create", "x", "--models", "abcd,nonsense"], "unknown preset 'nonsense'"),
        (["create", "x", "--seeds", "0,1,0"], "repeats 0"),
        (["create", "x", "--models", "abcd,abcd"], "repeats abcd"),
        (["create", "mine", *TINY, "--seeds", "0,1,2", "--report-dir", str(tmp_path)], "exists"),
        (["create", "x", "--scale", "huge"], "huge"),
        (["create", "x", "--set", "popsize=3"], "popsize must be even"),
        (["show", "nothing"], "no study named 'nothing'"),
        (["run", "nothing"], "no study named 'nothing'"),
    ]
    for args, fragment in cases:
        result = antmorph_here("study", args[0], *args[1:], "--db", str(db))
        assert result.returncode != 0, (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.stderr)
        assert fragment in lines[0], (args, lines[0])
        assert digest(db) == before, args
    again = antmorph_here(
        "study",
        "create",
        "mine",
        "--db",
        str(db),
        *TINY,
        "--no-figures",
        "--report-dir",
        str(tmp_path / "mine-report"),
    )
    assert again.returncode == 0, again.stderr
    assert digest(db) == before  # the same plan again: nothing to write
    missing = tmp_path / "missing.db"
    result = antmorph_here("study", "create", "x", "--db", str(missing), "--models", "nonsense")
    assert result.returncode == 1 and not missing.exists()


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> tuple[str, dict]:
    """The tiny study with its plan measured once: the database and `study plan --json`."""
    db = str(tmp_path_factory.mktemp("planned") / "study.db")
    create(db, "mine")
    result = antmorph(
        "study", "plan", "mine", "--db", db, "--measure-seconds", "0.3", "--json", "--cores", "2,64"
    )
    assert result.returncode == 0, result.stderr
    return db, json.loads(result.stdout)


@pytest.mark.xdist_group("study_planned")  # shares the module's `planned`
def test_the_same_study_from_elsewhere_is_unchanged_and_keeps_its_report_directory(
    cli, tmp_path, monkeypatch
):
    """A report directory is where results go, not what they are: `study create` again from
    another directory (the default ./NAME-report moves with it) or with another --report-dir is
    the same study, stored once; its report stays where it was created, and the command says so."""
    db, first = tmp_path / "study.db", tmp_path / "first"
    made = cli("study", "create", "s", "--db", db, *TINY, "--report-dir", first, "--no-figures")
    assert made.exit_code == 0 and f"1 report into {first})" in made.stderr, made.stderr
    sqlite3.connect(db).close()
    before = digest(db)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    for where in ([], ["--report-dir", tmp_path / "second"]):
        again = cli("study", "create", "s", "--db", db, *TINY, *where, "--no-figures")
        assert again.exit_code == 0, again.stderr
        said = again.stderr.splitlines()
        assert (
            said[0] == f"warning: study s exists: its report goes to {first}, where it was created"
        )
        assert "exists, unchanged" in said[1] and f"1 report into {first})" in said[1]
        sqlite3.connect(db).close()
        assert digest(db) == before
    other = cli("study", "create", "s", "--db", db, *TINY, "--seeds", "0,2", "--no-figures")
    assert other.exit_code == 1 and "another plan (seeds" in other.stderr


def test_study_plan_estimates_and_stores_the_throughput_it_measured(planned):
    db, estimate = planned
    assert estimate["total_steps"] == 4 * 5 * 8 * 30 + 2 * 3 * 8 * 30 + 6 * 4 * 30
    assert set(estimate["throughput"]["steps_per_s"]) == {"hebbian:8-8"}
    assert estimate["wall_hours"]["2"] >= estimate["wall_hours"]["64"] > 0
    again = json.loads(antmorph("study", "plan", "mine", "--db", db, "--json").stdout)
    assert again["throughput"] == estimate["throughput"]  # measured once, stored
    listing = antmorph("study", "list", "--db", db)
    assert listing.returncode == 0 and "mine" in listing.stdout and "0/13" in listing.stdout


def test_the_scales_keep_the_paper_and_scale_its_merges():
    from antmorph.study import get_scale

    paper, quick = get_scale("paper"), get_scale("quick")
    assert (paper.popsize, paper.generations, paper.episode_steps, paper.seeds) == (
        500,
        1600,
        1000,
        5,
    )
    assert paper.merge_at == (600, 800, 1000, 1200, 1400) and paper.protocol.name == "paper"
    assert quick.merge_at == (30, 40, 50, 60, 70) and quick.seeds == 3


def test_study_create_help_states_each_scales_budget_as_the_scale_sets_it(cli):
    """The help is each Scale's ``shows``, written by hand: its figures must be the scale's own
    fields, so a scale whose budget changes cannot keep a help text that describes the old one."""
    from antmorph.study import SCALES

    text = " ".join(cli("study", "create", "--help").stdout.split())
    ends = [f". {name}: " for name in list(SCALES)[1:]] + [" --seeds "]
    for scale, end in zip(SCALES.values(), ends, strict=True):
        start = text.index(f" {scale.name}: ", text.index("--scale"))
        said = text[start : text.index(end, start)]
        budget = f"{scale.generations:,} generations of {scale.popsize} × {scale.episode_steps:,}"
        assert f"{budget} steps" in said and f"protocol {scale.protocol.name}" in said, said
        assert f"× {scale.seeds} seeds" in said
    merges = "/".join(str(g) for g in SCALES["medium"].merge_at)
    assert f"merges at {merges}" in text


# -- estimates and progress ------------------------------------------------------------------------

ONE_RUN = [
    "--scale",
    "quick",
    "--seeds",
    "1",
    "--models",
    "abcd",
    "--protocol",
    "one",
    "--morphologies",
    "standard",
    "--episodes",
    "1",
    "--episode-steps",
    "15",
    "--set",
    "popsize=4",
    "--set",
    "episode_steps=15",
    "--set",
    "generations=2",
    "--set",
    "hidden=4,4",
    "--no-figures",
]


@pytest.mark.xdist_group("study_planned")  # shares the module's `planned`
def test_study_plan_counts_merges_and_es_updates_and_says_where_and_under_what_load(planned):
    db, estimate = planned
    measured = estimate["throughput"]
    # hidden 8, 8: 352 connections, one rule each; merges after 2 and 3 generations of 8
    assert set(measured["merge_s"]) == {"352x5", "176x5"}
    assert set(measured["tell_s"]) == {"8x1760", "8x880", "8x440"}
    assert all(s > 0 for s in [*measured["merge_s"].values(), *measured["tell_s"].values()])
    assert estimate["merge_hours"] > 0 and estimate["update_hours"] > 0
    one_run = (
        sum(measured["merge_s"].values())
        + 2 * measured["tell_s"]["8x1760"]
        + measured["tell_s"]["8x880"]
        + 2 * measured["tell_s"]["8x440"]
    )
    assert estimate["critical_path_hours"] * 3600 > one_run  # a run's merges lie on its path
    assert estimate["wall_hours"]["64"] == estimate["critical_path_hours"]
    assert measured["cpus"] == os.cpu_count() and len(measured["load"]) == 3
    assert measured["host"] == socket.gethostname() and estimate["measured_elsewhere"] is None
    text = antmorph("study", "plan", "mine", "--db", db)
    assert text.returncode == 0, text.stderr
    assert f"measured on {socket.gethostname()} ({os.cpu_count()} CPUs" in text.stdout
    assert "load average" in text.stdout and "K-Means per merge" in text.stdout
    assert "ES update per generation" in text.stdout and "of which ES updates" in text.stdout


def test_study_plan_measures_a_cma_es_study_by_cma_es_updates_not_openes_ones(cli, tmp_path):
    """Before: a study of `--set optimizer=cma` runs was planned with OpenES's tell (0.015 s at
    1,920 parameters and population 500, where CMA-ES's ask + tell takes about 4 s)."""
    db = tmp_path / "study.db"
    cma = [*ONE_RUN, "--models", "evolve-merge", "--merge-at", "1"]
    cma += ["--set", "optimizer=cma", "--report-dir", tmp_path / "r"]
    assert cli("study", "create", "cma", "--db", db, *cma).exit_code == 0
    result = cli("study", "plan", "cma", "--db", db, "--measure-seconds", "0.2", "--json")
    assert result.exit_code == 0, result.stderr
    estimate = json.loads(result.stdout)
    # hidden 4, 4: 160 connections, one ABCD rule (5 parameters) each, halved by the merge
    assert set(estimate["throughput"]["tell_s"]) == {"cma:4x800", "cma:4x400"}
    assert estimate["update_hours"] > 0
    text = cli("study", "plan", "cma", "--db", db)
    assert "CMA-ES pop 4 x 800 parameters" in text.stdout, text.stdout


def test_study_run_logs_each_tasks_generations_and_remeasures_on_another_machine(cli, tmp_path):
    db = tmp_path / "study.db"
    made = cli("study", "create", "one", "--db", db, *ONE_RUN, "--report-dir", tmp_path / "r")
    assert made.exit_code == 0, made.stderr
    planned = cli("study", "plan", "one", "--db", db, "--measure-seconds", "0.2")
    assert planned.exit_code == 0, planned.stderr
    with StudyStore(db) as studies:
        stored = studies.get("one").throughput
        studies.set_throughput("one", {**stored, "host": "elsewhere", "measured_at": 0.0})
    result = cli("study", "run", "one", "--db", db, "--executor", "serial", "--log-format", "text")
    assert result.exit_code == 0, result.stderr
    lines = result.stderr.splitlines()
    assert any("run/abcd/s0 1/2 generations (its first generation here" in line for line in lines)
    assert any("task 0/3 running 1 task run/abcd/s0 started" in line for line in lines)
    assert any(
        f"on another machine (host elsewhere (here {socket.gethostname()}))" in line
        for line in lines
    ), result.stderr
    assert any("estimate for the 3 tasks left" in line for line in lines), result.stderr
    with StudyStore(db) as studies:
        again = studies.get("one").throughput
    assert again["host"] == socket.gethostname() and again["measured_at"] > 0


def test_a_run_of_a_study_keeps_its_name_and_others_can_be_renamed(cli, tmp_path):
    """Before: `rename` of a study's run succeeded; `study run` then trained a new run under the
    planned name, and `study report` no longer found the first one."""
    db = tmp_path / "study.db"
    made = cli("study", "create", "one", "--db", db, *ONE_RUN, "--report-dir", tmp_path / "r")
    assert made.exit_code == 0, made.stderr
    ran = cli("study", "run", "one", "--db", db, "--executor", "serial", "--quiet")
    assert ran.exit_code == 0, ran.stderr
    # no thread of the run left holding the file: its heartbeat's close, landing after `before`
    # below, folded the log into the file and changed its bytes (a flaky failure here)
    assert "study-heartbeat" not in {thread.name for thread in threading.enumerate()}
    assert cli("runs", "--db", db).exit_code == 0  # a reader folds the study's WAL in first
    before = digest(db)
    line = assert_one_error_line(
        cli("rename", "one-abcd-s0", "mine", "--db", db), "is task run/abcd/s0 of study 'one'"
    )
    assert "tag or note it instead" in line and digest(db) == before
    with pytest.raises(RunOfAStudyError), RunStore(db) as store:
        store.rename_run("one-abcd-s0", "mine")
    cli("run", "--preset", "demo", *TRAINED_RUN, "--name", "loose", "--db", db, check=True)
    assert cli("rename", "loose", "free", "--db", db).exit_code == 0


def test_the_study_eta_follows_the_recent_rate_after_a_slow_start():
    """Ten minutes for the first 1 % (a merge, numba's compile), then 0.1 % of the work per
    10 s: half an hour later the ETA is that of the present rate, not of the average since the
    start (which stayed a quarter too long)."""
    from antmorph.cli.study import _events
    from antmorph.evolution.loop import GenerationReport
    from antmorph.store.studies import TaskInfo

    class Reporter:
        completed = 0

        def update(self, completed, remaining_s=None, **values):
            self.remaining_s = remaining_s

        def note(self, *args, **kwargs):
            pass

        warn = note

    generations = 100_000
    task = TaskInfo(
        1,
        "run/abcd/s0",
        "run",
        {"config": {"generations": generations}},
        10**6,
        "RUNNING",
        1,
        None,
        1,
        None,
        None,
        None,
        (),
    )
    info = type("Info", (), {"tasks": (task,)})()
    now = [0.0]
    reporter = Reporter()
    events, _ = _events(reporter, info, clock=lambda: now[0])
    events("started", task)

    def commit(generation):
        events(
            "generation",
            task,
            GenerationReport(1, generation, generations, 0.0, 0.0, 0, 100, 1.0, 0, None),
        )

    now[0] = 600.0
    commit(0)
    commit(999)  # 1 % after ten minutes
    for step in range(1, 181):  # then 0.1 % every 10 s for half an hour
        now[0] = 600.0 + 10 * step
        commit(999 + 100 * step)
    truth = (1 - 0.01 - 0.18) / 0.001 * 10
    assert abs(reporter.remaining_s - truth) < 0.1 * truth, (reporter.remaining_s, truth)


def test_study_report_before_the_end_shows_the_runs_there_and_before_any_says_so(cli, tmp_path):
    """`study report` works done or not: before any run exists it is one line and changes
    nothing (not even the report directory); once one run is there, it reports that run only."""
    from conftest import assert_one_error_line

    db = tmp_path / "s.db"
    assert (
        cli(
            "study",
            "create",
            "s",
            "--db",
            db,
            "--scale",
            "quick",
            "--models",
            "static",
            "--seeds",
            "0,1",
            "--set",
            "popsize=4",
            "--set",
            "generations=2",
            "--set",
            "episode_steps=15",
            "--no-figures",
        ).exit_code
        == 0
    )
    before = digest(db)
    refused = cli("study", "report", "s", "--db", db, "--out", tmp_path / "early")
    assert_one_error_line(refused, "no run of study 's' has started yet")
    assert digest(db) == before and not (tmp_path / "early").exists()
    ran = cli(
        "run",
        "--db",
        db,
        "--preset",
        "static",
        "--set",
        "popsize=4",
        "--set",
        "generations=2",
        "--set",
        "episode_steps=15",
        "--seed",
        "0",
        "--name",
        "s-static-s0",
        "--executor",
        "serial",
        "--quiet",
    )
    assert ran.exit_code == 0, ran.stderr
    written = cli("study", "report", "s", "--db", db, "--out", tmp_path / "partial")
    assert written.exit_code == 0, written.stderr
    table = (tmp_path / "partial" / "table1.txt").read_text()
    assert "s-static-s0" in table and "s-static-s1" not in table
