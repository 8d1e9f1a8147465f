"""Real antmorph processes for the liveness and interruption tests, driven by events: what the
database shows (a run's row, its committed generations, its state), which processes exist
(/proc), and which libraries a process has loaded (/proc/PID/maps). Nothing waits for a guessed
time; every wait has a generous deadline, so a hang fails instead of blocking the suite.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

DEADLINE_S = 300.0
"""How long any event may take before the test fails (a stalled process, not a slow machine)."""

SLOW = [
    "--preset",
    "demo",
    "--popsize",
    "4",
    "--episode-steps",
    "400",
    "--set",
    "n_rules=16",
    "--merge-at",
    "none",
    "--quiet",
]
"""A run whose generation takes a good fraction of a second: time to act between its commits."""


def command_of(*args: object) -> list[str]:
    """``python -m antmorph ARGS``: this interpreter, whatever PATH holds."""
    return [sys.executable, "-m", "antmorph", *map(str, args)]


def antmorph(
    *args: object,
    db: object = None,
    check: bool = False,
    input: str | None = None,
    env: dict[str, str] | None = None,
    columns: int | None = None,
    timeout: float = 600,
    **popen,
) -> subprocess.CompletedProcess:
    """``python -m antmorph ARGS [--db DB]`` in a fresh interpreter, output captured: the one
    CLI-subprocess helper of the tests. Only for what needs a real process (a signal, a kill, a
    second process, a terminal, a fresh interpreter's imports, a resource limit); everything
    else takes the in-process ``cli`` fixture of tests/conftest.py.

    ``check``: fail unless the exit status is 0. ``env``: the whole environment (default: this
    process's). ``columns``: the terminal width rich assumes (``$COLUMNS``).
    """
    command = [*command_of(*args)] if db is None else [*command_of(*args, "--db", db)]
    environment = dict(os.environ if env is None else env)
    if columns is not None:
        environment["COLUMNS"] = str(columns)
    result = subprocess.run(
        command,
        capture_output=True,
        text=True,
        input=input,
        timeout=timeout,
        env=environment,
        **popen,
    )
    if check and result.returncode != 0:
        raise AssertionError(f"antmorph {' '.join(command[3:])} failed:\n{result.stderr}")
    return result


def default_sigint() -> None:
    """In the child before it runs antmorph: SIGINT as a terminal's process gets it (default
    disposition, not blocked), whatever the test process has inherited or set; a signal
    disposition of SIG_IGN or a blocked mask would pass to the child and make Ctrl-C do nothing
    (seen once on an xdist worker, root cause not found)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def start(*args: str, db: Path, **popen) -> subprocess.Popen:
    popen.setdefault("preexec_fn", default_sigint)
    return subprocess.Popen(
        command_of(*args, "--db", db),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )


def finish(process: subprocess.Popen) -> subprocess.CompletedProcess:
    stdout, stderr = process.communicate(timeout=DEADLINE_S)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def wait_until(event: Callable[[], object], process: subprocess.Popen | None, what: str):
    """Poll until ``event()`` is true (and return it); fail if ``process`` ends first."""
    deadline = time.time() + DEADLINE_S
    while not (value := event()):
        if process is not None and process.poll() is not None:
            raise AssertionError(f"the process ended before {what}: {process.communicate()}")
        assert time.time() < deadline, f"no {what} after {DEADLINE_S:.0f} s"
        time.sleep(0.002)
    return value


def query(db: Path, sql: str, *parameters) -> list[tuple]:
    """Rows of a read-only query; none while the file or its schema does not exist yet."""
    if not db.exists():
        return []
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30) as connection:
            return connection.execute(sql, parameters).fetchall()
    except sqlite3.OperationalError:
        return []


def run_row(db: Path) -> tuple | None:
    """(id, name, status, holder_pid) of the database's one run, or None before it exists."""
    rows = query(db, "SELECT id, name, status, holder_pid FROM runs ORDER BY id")
    return rows[0] if rows else None


def committed(db: Path) -> int:
    rows = query(db, "SELECT count(*) FROM generations")
    return rows[0][0] if rows else 0


def parent_of(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (pool workers are the forkserver's children)."""
    parents = {
        int(p.name): parent_of(int(p.name)) for p in Path("/proc").iterdir() if p.name.isdigit()
    }
    found, frontier = [], [pid]
    while frontier:
        above = frontier.pop()
        below = [child for child, parent in parents.items() if parent == above]
        found += below
        frontier += below
    return found


def workers(master: int) -> list[int]:
    """The master's pool workers: the children of its forkserver."""
    servers = [p for p in descendants(master) if b"forkserver" in command_line(p)]
    return [p for p in descendants(master) if parent_of(p) in servers]


def command_line(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def running(pid: int) -> bool:
    """Alive (a zombie has ended; only its exit status is left)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def has_loaded(pid: int, library: str) -> bool:
    """Whether the process has mapped a shared library whose path contains ``library``."""
    try:
        return library in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def gone_within(pids: list[int], seconds: float = 10.0) -> float | None:
    """Seconds until none of ``pids`` runs, or None if some still run after ``seconds``."""
    started = time.perf_counter()
    while any(running(pid) for pid in pids):
        if time.perf_counter() - started > seconds:
            return None
        time.sleep(0.002)
    return time.perf_counter() - started


def stop(pid: int) -> None:
    os.kill(pid, signal.SIGSTOP)


def resume(pid: int) -> None:
    os.kill(pid, signal.SIGCONT)
