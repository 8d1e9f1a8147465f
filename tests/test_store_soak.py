"""The soak test of issue 31: a study on the process pool, readers polling every half second (a
thread each for `runs`, `study show` and `db backup`), a side writer, and SIGKILLs of the study
at moments its own log chooses, each followed by a restart, on one SQLite file.

The checker: every commit a process logged as stored is in the file after each kill and at the
end; no read tore (every reader exits 0, and what it reads never goes back); each backup holds
every commit logged more than a second before it began; the file and every backup pass
``PRAGMA integrity_check`` and the final file ``antmorph db check``; and the study's runs equal an
undisturbed study's (``export --content-only``). The verdict depends on events, not on speed;
the counts it prints (``-s``) are in docs/database.md.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sqlite3
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import processes
import pytest
from conftest import TINY_STUDY

from antmorph.report.export import export_run
from antmorph.store import RunStore
from antmorph.store.studies import StudyStore

STUDY = [*TINY_STUDY, "--set", "generations=12", "--set", "episode_steps=60", "--merge-at", "4,8"]
KILL_AFTER = (2, 5, 8)
"""The study is SIGKILLed when its log has said this many tasks are done (counted over all its
processes), and restarted at once."""

SIDE = [
    "run", "--preset", "demo", "--generations", "120", "--popsize", "4", "--episode-steps", "40",
    "--set", "n_rules=16", "--merge-at", "none", "--name", "side", "--executor", "serial",
    "--log-format", "json",
]  # fmt: skip
DEADLINE_S = 600.0


@dataclass
class Log:
    """What the writers logged as stored, with when the line arrived here."""

    tasks: dict[str, float] = field(default_factory=dict)  # task key -> its task_done line
    side: dict[int, float] = field(default_factory=dict)  # generation -> its progress line
    lock: threading.Lock = field(default_factory=threading.Lock)

    def before(self, moment: float) -> tuple[set[str], set[int]]:
        with self.lock:
            return (
                {k for k, t in self.tasks.items() if t < moment},
                {g for g, t in self.side.items() if t < moment},
            )


def follow(process: subprocess.Popen, log: Log, *, side: bool) -> threading.Thread:
    def read() -> None:
        for line in process.stderr:
            with contextlib.suppress(ValueError):
                event = json.loads(line)
                with log.lock:
                    if side and event.get("event") == "progress":
                        log.side[event["generation"]] = time.monotonic()
                    elif not side and event.get("event") == "task_done":
                        log.tasks[event["task"]] = time.monotonic()

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread


def stored(db: Path) -> tuple[set[str], set[int]]:
    """The DONE tasks and the side run's generations in the file (or a backup) now."""
    with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)) as c:
        tasks = {k for (k,) in c.execute("SELECT key FROM study_tasks WHERE state = 'DONE'")}
        side = {
            g
            for (g,) in c.execute(
                "SELECT generation FROM generations JOIN runs ON runs.id = run_id "
                "WHERE runs.name = 'side'"
            )
        }
        assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok", db
    return tasks, side


def contents(db: Path, name: str) -> dict[str, dict]:
    with RunStore(db, create=False) as store, StudyStore(db) as studies:
        info = studies.get(name)
        names = [t.spec["name"] for t in info.tasks if t.kind in ("run", "branch")]
        return {n[len(name) :]: export_run(store, n, content_only=True) for n in names}


def create(db: Path, name: str) -> None:
    processes.antmorph(
        "study", "create", name, *STUDY, "--no-figures", "--report-dir", db.parent / "report",
        db=db, check=True,
    )  # fmt: skip


def start_study(db: Path, name: str) -> subprocess.Popen:
    return subprocess.Popen(
        processes.command_of(
            "study", "run", name, "--db", db, "--workers", "2", "--log-format", "json"
        ),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.e2e
@pytest.mark.slow
def test_a_study_killed_and_restarted_beside_readers_and_a_writer_loses_nothing(tmp_path):
    reference = tmp_path / "reference" / "study.db"
    reference.parent.mkdir()
    create(reference, "soak")
    processes.antmorph("study", "run", "soak", "--executor", "serial", "--quiet", db=reference,
                       check=True, timeout=DEADLINE_S)  # fmt: skip
    expected = contents(reference, "soak")

    db = tmp_path / "soak.db"
    create(db, "soak")
    log = Log()
    side = subprocess.Popen(
        processes.command_of(*SIDE, "--db", db),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    follow(side, log, side=True)
    stop = threading.Event()
    reads = {"runs": 0, "study show": 0, "backups": 0}
    problems: list[str] = []
    last_seen = {"done": 0, "side": 0}

    def poll(kind: str) -> None:
        count = 0
        while not stop.is_set():
            began = time.monotonic()
            if kind == "backups":
                copy = tmp_path / f"backup-{count}.db"
                result = processes.antmorph("db", "backup", copy, db=db, timeout=120)
                if result.returncode == 0:
                    tasks, generations = stored(copy)
                    logged_tasks, logged_generations = log.before(began - 1.0)
                    if not logged_tasks <= tasks or not logged_generations <= generations:
                        problems.append(
                            f"backup {count} misses {sorted(logged_tasks - tasks)} "
                            f"{sorted(logged_generations - generations)}"
                        )
                    copy.unlink()
            elif kind == "runs":
                result = processes.antmorph("runs", "--json", db=db, timeout=120)
                if result.returncode == 0:
                    side_rows = [r for r in json.loads(result.stdout) if r["name"] == "side"]
                    seen = side_rows[0]["generations_done"] if side_rows else 0
                    if seen < last_seen["side"]:
                        problems.append(f"runs went back: side at {seen} after {last_seen}")
                    last_seen["side"] = seen
            else:
                result = processes.antmorph("study", "show", "soak", "--json", db=db, timeout=120)
                if result.returncode == 0:
                    done = sum(t["state"] == "DONE" for t in json.loads(result.stdout)["tasks"])
                    if done < last_seen["done"]:
                        problems.append(f"study show went back: {done} after {last_seen}")
                    last_seen["done"] = done
            if result.returncode != 0:
                problems.append(f"{kind}: {result.stderr.strip()}")
            reads[kind] += 1
            count += 1
            stop.wait(0.5)

    pollers = [threading.Thread(target=poll, args=(kind,), daemon=True) for kind in reads]
    for poller in pollers:
        poller.start()
    kills = 0
    deadline = time.monotonic() + DEADLINE_S
    try:
        while True:
            study = start_study(db, "soak")
            reader = follow(study, log, side=False)
            target = KILL_AFTER[kills] if kills < len(KILL_AFTER) else None
            while study.poll() is None and (target is None or len(log.tasks) < target):
                assert time.monotonic() < deadline, "the study made no progress"
                time.sleep(0.01)
            if study.poll() is None:
                study.send_signal(signal.SIGKILL)
                study.wait(timeout=60)
                reader.join(timeout=60)
                kills += 1
                logged, _ = log.before(time.monotonic())
                assert logged <= stored(db)[0], f"kill {kills} lost {logged - stored(db)[0]}"
                continue
            reader.join(timeout=60)
            assert study.returncode == 0, study.returncode
            break
        assert side.wait(timeout=DEADLINE_S) == 0
    finally:
        stop.set()
        for poller in pollers:
            poller.join(timeout=DEADLINE_S)
        for process in (side, study):
            if process.poll() is None:
                process.kill()
    tasks, generations = stored(db)
    assert set(log.tasks) <= tasks and set(log.side) == generations == set(range(120))
    assert not problems, problems
    checked = processes.antmorph("db", "check", db=db)
    assert checked.returncode == 0, checked.stdout + checked.stderr
    assert contents(db, "soak") == expected
    assert kills == len(KILL_AFTER)
    print(
        f"soak: {kills} kills, {len(log.tasks)} tasks and {len(log.side)} side generations "
        f"logged, {reads['runs']} runs, {reads['study show']} study show, {reads['backups']} "
        "backups checked, none torn or stale"
    )
