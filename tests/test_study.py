"""`antmorph study` through the real command line: a tiny study (2 models × 2 seeds, 5
generations of 8, two merges and so one branch per Evolve & Merge run, 2 bodies × 2 episodes of
30 steps) run uninterrupted, SIGKILLed at random moments and restarted, split between two
processes on SQLite and on PostgreSQL, and on a real two-node Ray cluster; every one must leave
the same content, run by run, as the uninterrupted study. Real processes, real databases.
"""

from __future__ import annotations

import hashlib
import json
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from stores import BACKENDS, drop_postgres_database, empty_postgres_database

from antmorph.report.export import export_run
from antmorph.store import RunStore
from antmorph.study.tasks import StudyStore

TINY = [
    "--scale", "quick", "--seeds", "0,1", "--models", "abcd,evolve-merge", "--protocol", "tiny",
    "--morphologies", "standard,FL-0.35", "--episodes", "2", "--episode-steps", "30",
    "--set", "popsize=8", "--set", "episode_steps=30", "--set", "generations=5",
    "--set", "hidden=8,8", "--merge-at", "2,3",
]  # fmt: skip
TASKS = 13  # 4 runs, 2 branches, 6 evaluations, 1 report
SCHEMA3 = Path(__file__).parent / "data" / "schema3.sqlite"


def antmorph(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "antmorph", *args], capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "antmorph", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def create(db: str, name: str, *extra: str, report: Path | None = None) -> None:
    """The tiny study; its report goes next to a SQLite file (or to ``report``), never into
    the directory the tests run in."""
    where = report or Path(db).parent / f"{name}-report"
    result = antmorph("study", "create", name, "--db", db, *TINY, "--report-dir", str(where),
                      *extra)  # fmt: skip
    assert result.returncode == 0, result.stderr


def contents(db: str, name: str) -> dict[str, dict]:
    """Every run of the study as `antmorph export --content-only` has it, by run name less the
    study's name."""
    with RunStore(db, create=False) as store, StudyStore(db) as studies:
        info = studies.get(name)
        names = [t.spec["name"] for t in info.tasks if t.kind in ("run", "branch")]
        return {n[len(name):]: export_run(store, n, content_only=True) for n in names}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted study on the process pool, with its report and figures."""
    directory = tmp_path_factory.mktemp("reference")
    db = str(directory / "study.db")
    create(db, "ref", report=directory / "report")
    result = antmorph("study", "run", "ref", "--db", db, "--workers", "2", "--log-format", "json")
    assert result.returncode == 0, result.stderr
    return db, contents(db, "ref"), directory / "report"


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
                    merged = next(m for m in store.merge_events(parent.id)
                                  if m.generation == task.spec["merge_generation"] - 1)
                    assert task.started_at >= merged.recorded_at
                else:
                    assert task.started_at >= other.finished_at, (task.key, key)
    assert len(runs) == 6 and all(r["generations"] for r in runs.values())
    assert all(runs[f"-evolve-merge-s{s}-176rules"]["run"]["config"]["merge_at"] == []
               for s in (0, 1))  # fmt: skip
    table = (report / "table1.txt").read_text()
    assert "Table 1" in table and "176 rules" in table
    assert json.loads((report / "report.json").read_text())["rows"]
    assert sorted(p.suffix for p in (report / "figures").iterdir())[0] == ".png"


def test_sigkill_at_random_moments_then_restart_gives_the_uninterrupted_content(
    reference, tmp_path
):
    _, expected, _ = reference
    db = str(tmp_path / "study.db")
    create(db, "ref", "--no-figures")
    rng = random.Random(12)
    kills = 0
    while True:
        process = start("study", "run", "ref", "--db", db, "--executor", "serial", "--quiet")
        try:
            process.wait(timeout=rng.uniform(2.5, 5.5) if kills < 5 else 600)
        except subprocess.TimeoutExpired:
            process.send_signal(signal.SIGKILL)
            process.wait()
            kills += 1
            continue
        assert process.returncode == 0, process.stderr.read()
        break
    assert kills >= 2
    assert contents(db, "ref") == expected
    with StudyStore(db) as studies:
        info = studies.get("ref")
        assert info.done
        assert max(t.attempts for t in info.tasks) > 1  # some task was taken over after a kill


@pytest.mark.parametrize("backend", BACKENDS)
def test_two_concurrent_study_runs_never_take_the_same_task(backend, reference, tmp_path):
    _, expected, _ = reference
    db = str(tmp_path / "study.db") if backend == "sqlite" else empty_postgres_database()
    try:
        create(db, "ref", "--no-figures", report=tmp_path / "report")
        processes = [start("study", "run", "ref", "--db", db, "--executor", "serial",
                           "--log-format", "json") for _ in range(2)]  # fmt: skip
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
        result = antmorph("study", "run", "ref", "--db", db, "--executor", "ray",
                          "--ray-address", cluster.address, "--concurrent-runs", "2",
                          "--quiet")  # fmt: skip
        assert result.returncode == 0, result.stderr
    finally:
        cluster.shutdown()
    assert contents(db, "ref") == expected


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_bad_studies_are_one_line_and_leave_the_database_as_it_was(tmp_path):
    db = tmp_path / "study.db"
    create(str(db), "mine", "--no-figures")
    sqlite3.connect(db).close()  # fold the WAL into the file: the digest covers everything
    before = digest(db)
    cases = [
        (["create", "x", *TINY, "--protocol", "nonsense", "--morphologies", "", ],
         "names no body"),
        (["create", "x", "--protocol", "nonsense"], "unknown evaluation protocol 'nonsense'"),
        (["create", "x", "--models", "abcd,nonsense"], "unknown preset 'nonsense'"),
        (["create", "x", "--seeds", "0,1,0"], "repeats 0"),
        (["create", "x", "--models", "abcd,abcd"], "repeats abcd"),
        (["create", "mine", *TINY, "--seeds", "0,1,2", "--report-dir", str(tmp_path)],
         "exists"),
        (["create", "x", "--scale", "huge"], "huge"),
        (["create", "x", "--set", "popsize=3"], "popsize must be even"),
        (["show", "nothing"], "no study named 'nothing'"),
        (["run", "nothing"], "no study named 'nothing'"),
    ]
    for args, fragment in cases:
        result = antmorph("study", args[0], *args[1:], "--db", str(db))
        assert result.returncode != 0, (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.stderr)
        assert fragment in lines[0], (args, lines[0])
        assert digest(db) == before, args
    again = antmorph("study", "create", "mine", "--db", str(db), *TINY, "--no-figures",
                     "--report-dir", str(tmp_path / "mine-report"))  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert digest(db) == before  # the same plan again: nothing to write
    missing = tmp_path / "missing.db"
    result = antmorph("study", "create", "x", "--db", str(missing), "--models", "nonsense")
    assert result.returncode == 1 and not missing.exists()


def test_study_plan_estimates_and_stores_the_throughput_it_measured(tmp_path):
    db = str(tmp_path / "study.db")
    create(db, "mine")
    result = antmorph("study", "plan", "mine", "--db", db, "--measure-seconds", "0.3", "--json",
                      "--cores", "2,64")  # fmt: skip
    assert result.returncode == 0, result.stderr
    estimate = json.loads(result.stdout)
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
        500, 1600, 1000, 5)  # fmt: skip
    assert paper.merge_at == (600, 800, 1000, 1200, 1400) and paper.protocol.name == "paper"
    assert quick.merge_at == (30, 40, 50, 60, 70) and quick.seeds == 3


def test_a_schema3_database_upgrades_to_studies_with_nothing_lost(tmp_path):
    from antmorph import store

    path = tmp_path / "old.db"
    shutil.copyfile(SCHEMA3, path)
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as raw:
        tables = [r[0] for r in raw.execute("SELECT name FROM sqlite_master WHERE type='table'")]
        before = {t: raw.execute(f"SELECT * FROM {t} ORDER BY 1").fetchall() for t in tables
                  if t != "antmorph_meta"}  # fmt: skip
    with pytest.raises(store.SchemaTooOldError, match="antmorph db upgrade"):
        RunStore(path, create=False)
    assert store.upgrade(path) == (3, store.SCHEMA_VERSION)
    fresh = tmp_path / "fresh.db"
    RunStore(fresh).close()
    from test_store import table_layout

    assert table_layout(path) == table_layout(fresh)
    with sqlite3.connect(path) as raw:
        after = {t: raw.execute(f"SELECT * FROM {t} ORDER BY 1").fetchall() for t in before}
        assert raw.execute("SELECT count(*) FROM studies").fetchone() == (0,)
    assert after == before
    with RunStore(path, create=False) as db:
        assert db.check() == []
        assert db.get_run("heb-s3").tags == ("paper", "seed-3")
        assert db.get_run("static-s1").note == "a static baseline"
    later = antmorph("study", "create", "later", "--db", str(path), "--scale", "quick",
                     "--report-dir", str(tmp_path / "later-report"))  # fmt: skip
    assert later.returncode == 0, later.stderr  # an upgraded database takes studies
