"""SQLite's file locks survive everything antmorph does in a process that holds them (issue 31).

POSIX advisory locks belong to a process and an inode: closing *any* descriptor of the database
file drops *all* the process's locks on it. A WAL connection's SHARED lock is what tells another
process's closing connection that it is not the last one; without it that process checkpoints
and deletes ``-wal`` and ``-shm`` under a live writer, whose later commits then go into an
unlinked log: invisible to others, lost on a kill, and a second writer corrupts the file.

These tests watch the lock itself from another process (``fcntl`` on SQLite's shared-lock byte
range) after each kind of second open, and what a user would see: a study with readers, a side
run and ``rm`` beside it, a SIGKILL after its log says tasks are done, a notebook holding a
write and a read client. Real processes, a real file; every wait is for an event.
"""

from __future__ import annotations

import ast
import contextlib
import fcntl
import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import processes
import pytest
from conftest import TINY_STUDY, digest

SHARED_FIRST, SHARED_SIZE = 0x40000000 + 2, 510
"""SQLite's shared-lock byte range on the database file (os_unix.c: PENDING_BYTE + 2, 510)."""

DEADLINE_S = 300.0


def holds_shared_lock(path: Path) -> bool:
    """Whether some other process holds a read lock on the file's shared range: this process
    cannot take a write lock over it. (A lock taken here is released at once; this process has
    no SQLite connection to the file, so closing the descriptor drops nothing that matters.)"""
    descriptor = os.open(path, os.O_RDWR)
    try:
        fcntl.lockf(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB, SHARED_SIZE, SHARED_FIRST)
    except OSError:
        return True
    else:
        fcntl.lockf(descriptor, fcntl.LOCK_UN, SHARED_SIZE, SHARED_FIRST)
        return False
    finally:
        os.close(descriptor)


def others_see_a_shared_lock(path: Path) -> bool:
    """:func:`holds_shared_lock` asked from a fresh process, for a holder that is this one (a
    process never conflicts with its own locks, and its probe's close would drop them)."""
    probe = (
        "import fcntl, os, sys\n"
        f"fd = os.open({str(path)!r}, os.O_RDWR)\n"
        f"try: fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB, {SHARED_SIZE}, {SHARED_FIRST})\n"
        "except OSError: sys.exit(3)\n"
    )
    return subprocess.run([sys.executable, "-c", probe]).returncode == 3


def python(script: str) -> subprocess.Popen:
    """A fresh interpreter running ``script``; it talks over stdin/stdout, a line at a time."""
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def expect(process: subprocess.Popen, word: str) -> str:
    line = process.stdout.readline().strip()
    assert line.startswith(word), (line, process.stderr.read() if process.poll() else "")
    return line


@pytest.fixture
def database(tmp_path) -> Path:
    """A real antmorph database in WAL mode with one short run in it."""
    db = tmp_path / "runs.db"
    processes.antmorph(
        "run", "--preset", "demo", "--generations", "2", "--popsize", "4",
        "--episode-steps", "20", "--set", "n_rules=16", "--merge-at", "none", "--quiet",
        "--executor", "serial", "--name", "older", db=db, check=True,
    )  # fmt: skip
    return db


SECOND_OPENS = {
    "RunStore": "RunStore(path, create=False).list_runs()",
    "StudyStore": "StudyStore(path).names()",
    "read-only client": "antmorph.open(path).runs()",
    "write client": "antmorph.open(path, write=True).runs()",
    "backup": "antmorph.open(path).backup(path.parent / 'copy.db')",
    "command's read-only open": "read_only(str(path))",
    "upgrade": "upgrade_database(database_url(path))",
}
"""Every way the package opens a database a second time in a process that holds it."""


@pytest.mark.e2e
@pytest.mark.parametrize("second", SECOND_OPENS, ids=list(SECOND_OPENS))
def test_a_second_open_in_the_holders_process_keeps_its_lock(database, second):
    holder = python(
        f"""
        import sys
        from pathlib import Path
        import antmorph
        from antmorph.cli.options import read_only
        from antmorph.store import RunStore
        from antmorph.store.engine import database_url
        from antmorph.store.schema import upgrade_database
        from antmorph.store.studies import StudyStore
        path = Path({str(database)!r})
        store = RunStore(path, create=False)
        store.list_runs()  # a read: its connection now holds SQLite's SHARED lock
        print("holding", flush=True)
        sys.stdin.readline()
        {SECOND_OPENS[second]}
        print("opened", flush=True)
        sys.stdin.readline()
        store.list_runs()
        """
    )
    try:
        expect(holder, "holding")
        assert holds_shared_lock(database)
        holder.stdin.write("\n")
        holder.stdin.flush()
        expect(holder, "opened")
        assert holds_shared_lock(database), f"{second} dropped the holder's lock"
    finally:
        holder.stdin.close()
        holder.wait(timeout=60)
    assert holder.returncode == 0, holder.stderr.read()


def study_tasks(db: Path) -> dict[str, str]:
    """Each task's state, as a fresh connection of another process sees the file now."""
    with contextlib.closing(
        sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    ) as connection:
        return dict(connection.execute("SELECT key, state FROM study_tasks"))


def generations_stored(db: Path) -> int:
    """Generation rows in the file, through a connection closed at once (one left open would
    hold a lock of this process's and hide what the tests look for)."""
    with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)) as c:
        return c.execute("SELECT count(*) FROM generations").fetchone()[0]


def run_ids(db: Path) -> dict[str, int]:
    with contextlib.closing(
        sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    ) as connection:
        return {name: id for id, name in connection.execute("SELECT id, name FROM runs")}


def start_study(db: Path, name: str) -> subprocess.Popen:
    """The tiny study at 12 generations of 60-step episodes (a few seconds a task, so that
    other processes act between its commits), on the serial executor, logging JSON lines."""
    processes.antmorph(
        "study", "create", name, *TINY_STUDY, "--set", "generations=12", "--set",
        "episode_steps=60", "--merge-at", "4,8", "--no-figures", "--report-dir",
        db.parent / "report", db=db, check=True,
    )  # fmt: skip
    return subprocess.Popen(
        processes.command_of(
            "study", "run", name, "--db", db, "--executor", "serial", "--log-format", "json"
        ),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def done_lines(study: subprocess.Popen):
    """Each task key as the study's `task_done` line for it arrives."""
    for line in study.stderr:
        try:
            event = json.loads(line)
        except ValueError:
            continue
        if event.get("event") == "task_done":
            yield event["task"]


def visible_within(db: Path, key: str, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while True:
        if study_tasks(db).get(key) == "DONE":
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)


def deleted_files(pid: int, db: Path) -> list[str]:
    """The process's open descriptors of the database's files that are no longer linked: a
    ``-wal`` or ``-shm`` another process deleted under it (``/proc/PID/fd``)."""
    found = []
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith(str(db)) and target.endswith(" (deleted)"):
                found.append(target)
    return found


READERS = [("study", "show"), ("runs",), ("db", "backup")]
"""Commands a user runs beside a study; each opens the file read-write and closes it, which is
what deletes the study's log when the study has lost its lock."""


def read_beside(db: Path, count: int, study: str) -> None:
    command = READERS[count % len(READERS)]
    args = {
        "study": [*command, study],
        "runs": list(command),
        "db": [*command, str(db.parent / f"backup-{count}.db")],
    }[command[0]]
    result = processes.antmorph(*args, db=db, timeout=120)
    assert result.returncode == 0, f"{' '.join(args)}: {result.stderr}"


SIDE_RUN = [
    "run", "--preset", "demo", "--generations", "3", "--popsize", "4", "--episode-steps", "30",
    "--set", "n_rules=16", "--merge-at", "none", "--name", "side", "--executor", "serial",
    "--quiet",
]  # fmt: skip


@pytest.mark.e2e
@pytest.mark.slow
def test_a_study_beside_readers_a_side_run_and_rm_keeps_every_commit(database):
    """The issue's reproduction: after each task the study's log calls done, another process
    finds it DONE in the file within a second and then runs `study show`, `runs` or `db
    backup`; after the first, a side `antmorph run` trains beside the study and `rm` deletes an
    older run. At the end the side run has its id, and the file passes SQLite's integrity check
    and `db check`."""
    study = start_study(database, "d3")
    side = None
    done: list[str] = []
    try:
        for key in done_lines(study):
            assert visible_within(database, key, 1.0), f"{key} done in the log, not in the file"
            done.append(key)
            if study.poll() is None:
                read_beside(database, len(done), "d3")
                assert not deleted_files(study.pid, database), "a reader deleted the study's log"
            if len(done) == 1:
                side = subprocess.Popen(
                    processes.command_of(*SIDE_RUN, "--db", database),
                    stderr=subprocess.PIPE,
                    text=True,
                )
                removed = processes.antmorph("rm", "older", "--yes", db=database, timeout=120)
                assert removed.returncode == 0, removed.stderr
        assert study.wait(timeout=DEADLINE_S) == 0
        assert side is not None and side.wait(timeout=DEADLINE_S) == 0, side.stderr.read()
    finally:
        for process in (study, side):
            if process is not None and process.poll() is None:
                process.kill()
    tasks = study_tasks(database)
    assert set(tasks.values()) == {"DONE"} and sorted(done) == sorted(tasks)
    ids = run_ids(database)
    assert "older" not in ids and "side" in ids
    with contextlib.closing(sqlite3.connect(f"file:{database}?mode=ro", uri=True)) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        side_rows = "SELECT count(*) FROM generations WHERE run_id = ?"
        assert connection.execute(side_rows, (ids["side"],)).fetchone()[0] == 3
    checked = processes.antmorph("db", "check", db=database)
    assert checked.returncode == 0, checked.stdout + checked.stderr


@pytest.mark.e2e
@pytest.mark.slow
def test_a_study_killed_after_its_log_says_k_tasks_are_done_keeps_k(database):
    """A reader beside the study after each task, then SIGKILL once the log says 3 are done:
    the file holds at least those 3."""
    study = start_study(database, "k")
    done = 0
    for _ in done_lines(study):
        done += 1
        if done == 3:
            break
        read_beside(database, done, "k")
        assert not deleted_files(study.pid, database), "a reader deleted the study's log"
    study.send_signal(signal.SIGKILL)
    study.wait(timeout=60)
    assert done == 3
    assert list(study_tasks(database).values()).count("DONE") >= 3


@pytest.mark.e2e
def test_a_notebook_with_a_write_and_a_read_client_keeps_its_commits_visible(database):
    """A Python process holding ``antmorph.open(db, write=True)`` and ``antmorph.open(db)`` at
    once (as a notebook does) trains; another process sees each generation as it is stored,
    the holder keeps its lock throughout, and the run's rows are all in the file after a
    SIGKILL of the notebook."""
    notebook = python(
        f"""
        import sys
        import antmorph
        db = {str(database)!r}
        lab, view = antmorph.open(db, write=True), antmorph.open(db)
        def stored(report):
            view.runs()  # the read-only client reads between the writer's commits
            print("stored", report.generation, flush=True)
            sys.stdin.readline()
        lab.train("demo", generations=6, popsize=4, episode_steps=20, n_rules=16, merge_at=(),
                  executor="serial", name="nb", on_generation=stored)
        print("finished", flush=True)
        """
    )
    try:
        for generation in range(4):
            assert expect(notebook, "stored").split()[1] == str(generation)
            assert holds_shared_lock(database)
            with contextlib.closing(
                sqlite3.connect(f"file:{database}?mode=ro", uri=True)
            ) as connection:
                rows = connection.execute(
                    "SELECT count(*) FROM generations JOIN runs ON runs.id = run_id "
                    "WHERE runs.name = 'nb'"
                ).fetchone()[0]
            assert rows == generation + 1
            notebook.stdin.write("\n")
            notebook.stdin.flush()
        expect(notebook, "stored")
        notebook.send_signal(signal.SIGKILL)
        notebook.wait(timeout=60)
    finally:
        if notebook.poll() is None:
            notebook.kill()
    with contextlib.closing(sqlite3.connect(f"file:{database}?mode=ro", uri=True)) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert (
            connection.execute(
                "SELECT count(*) FROM generations JOIN runs ON runs.id = run_id "
                "WHERE runs.name = 'nb'"
            ).fetchone()[0]
            == 5
        )


PACKAGE = Path(__file__).resolve().parents[1] / "antmorph"

FILE_OPENERS = {"open", "read_bytes", "read_text", "write_bytes", "write_text"}
"""Calls that open a file by path and close it: ``open``, ``os.open``, ``Path.open`` and
``Path``'s whole-file reads and writes; with ``np.load`` and ``shutil``'s copies below."""

NOT_A_DATABASE = {
    ("antmorph/store/engine.py", "read_header"): "the one reader of database files: it keeps "
    "its descriptor for the process's life",
    ("antmorph/atomic.py", "write_text"): "a new file beside the target, renamed over it",
    ("antmorph/cli/inspect.py", "export"): "the policy file being written, as a new file",
    ("antmorph/cli/main.py", "_silence_stdout"): "/dev/null",
    ("antmorph/cli/options.py", "read_config_file"): "the --config TOML file",
    ("antmorph/cli/study.py", "report"): "the report's table1.txt",
    ("antmorph/env/morphology.py", "_base_xml"): "the package's MJCF asset",
    ("antmorph/evolution/trained.py", "load_policy"): "a policy .npz the user names",
    ("antmorph/report/build.py", "write_report"): "the report's tables and JSON, new files",
    ("antmorph/store/liveness.py", "_boot_and_namespace"): "/proc",
    ("antmorph/store/liveness.py", "_start_identity"): "/proc",
    ("antmorph/store/provenance.py", "cpu_info"): "/proc",
    ("antmorph/study/cost.py", "_cpu_model"): "/proc",
}
"""Every function of the package that opens a file by path, and why that file is never a
database. A new one is either listed here, with its reason, or reads the database through
``antmorph.store.engine.read_header``."""


class _Openings(ast.NodeVisitor):
    """(module file, enclosing function) of each call in one module that opens a file by path."""

    def __init__(self, module: str) -> None:
        self.module, self.scopes, self.found = module, ["<module>"], set()

    def visit_FunctionDef(self, node: ast.AST) -> None:
        self.scopes.append(node.name)
        self.generic_visit(node)
        self.scopes.pop()

    visit_AsyncFunctionDef = visit_ClassDef = visit_FunctionDef  # noqa: N815 (ast's names)

    def visit_Call(self, node: ast.Call) -> None:
        text = ast.unparse(node.func)
        name = text.rsplit(".", 1)[-1]
        if name in FILE_OPENERS or text in ("np.load", "numpy.load") or text.startswith("shutil."):
            self.found.add((self.module, self.scopes[-1]))
        self.generic_visit(node)


def file_openings() -> set[tuple[str, str]]:
    """(module file, enclosing function) of every call in the package that opens a file."""
    found = set()
    for path in sorted(PACKAGE.rglob("*.py")):
        visitor = _Openings(str(path.relative_to(PACKAGE.parent)))
        visitor.visit(ast.parse(path.read_text()))
        found |= visitor.found
    return found


def test_no_function_opens_and_closes_a_database_file_but_read_header():
    """A plain ``open()``/``close()`` of a database file drops every SQLite lock the process
    holds on it; the package reads database files only through ``read_header``."""
    unexplained = sorted(file_openings() - set(NOT_A_DATABASE))
    assert not unexplained, (
        "these open files by path; read a database through antmorph.store.engine.read_header, "
        f"or list the function in NOT_A_DATABASE with why its file is never one: {unexplained}"
    )
    assert set(NOT_A_DATABASE) <= file_openings(), "NOT_A_DATABASE lists a function that is gone"


@pytest.mark.e2e
def test_a_read_only_client_reads_whole_snapshots_while_a_writer_starts(database, tmp_path):
    """``antmorph.open(path)`` on an idle WAL file (no ``-wal``: the last writer folded it in),
    then a writer starts in another process: every read and backup of the read-only client
    while it writes is whole (the client takes SQLite's read locks; it never reads the file
    ``immutable``, which let the writer's checkpoints tear its pages)."""
    import antmorph

    assert not Path(f"{database}-wal").exists()
    view = antmorph.open(database)
    with view.store.reading():
        assert list(view.runs()["name"]) == ["older"]
        assert others_see_a_shared_lock(database)  # a reader as SQLite knows them
    writer = processes.start(
        "run", *processes.SLOW, "--generations", "40", "--name", "w", db=database
    )
    try:
        before = generations_stored(database)
        processes.wait_until(lambda: generations_stored(database) >= before + 3, writer, "3")
        seen = 0
        for i in range(6):
            with view.store.reading():
                runs = view.runs()
                assert set(runs["name"]) == {"older", "w"}
                curve = view.generations("w")
            assert len(curve) >= seen  # a snapshot is never older than the one before
            seen = len(curve)
            copy = tmp_path / f"copy-{i}.db"
            view.backup(copy)
            with contextlib.closing(sqlite3.connect(copy)) as connection:
                assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
            processes.wait_until(
                lambda n=seen: generations_stored(database) > before + n, writer, "a commit"
            )
    finally:
        writer.kill()
        writer.wait()
        view.close()


@pytest.mark.e2e
def test_read_commands_leave_a_killed_runs_pending_log_as_it_is(database, tmp_path):
    """After a SIGKILL the run's last commits are in ``-wal`` only; ``verify``, ``diff`` and
    ``export`` read them there and leave the database file and its log byte for byte as they
    were (a read-write connection closing last would fold the log into the file)."""
    writer = processes.start(
        "run", *processes.SLOW, "--generations", "40", "--name", "k", db=database
    )
    before = generations_stored(database)
    processes.wait_until(lambda: generations_stored(database) >= before + 2, writer, "2")
    writer.kill()
    writer.wait()
    files = [database, Path(f"{database}-wal")]
    before = [digest(path) for path in files]
    assert Path(f"{database}-wal").stat().st_size > 0
    for command in (
        ("verify", "k", "--generations", "1", "--episodes", "1"),
        ("diff", "older", "k"),
        ("export", "k", "--content-only"),
    ):
        result = processes.antmorph(*command, db=database)
        assert result.returncode in (0, 1), result.stderr  # verify: 1 is a verdict, not a crash
        assert "Traceback" not in result.stderr
        assert [digest(path) for path in files] == before, command
