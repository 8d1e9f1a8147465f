"""Does a dashboard polling a run slow the run? The same small training run, alone and with
`antmorph dashboard` beside it whose run page and runs list are polled as an open browser tab
polls them (the run's curves every second, the list every two), on SQLite and, with
``--postgres URL`` (a server's database, emptied first), on PostgreSQL.

Prints ``RESULT dashboard_slowdown_ratio=…`` per backend: generations per second with the
dashboard over generations per second alone (1.0: no slowdown; issue 34 asks ≥ 0.98). Each
arm is run ``--repeats`` times, alternating, and the medians are compared. The run uses the
serial executor (one core trains), so the dashboard has the rest of a 2-core machine, as on a
workstation where someone watches a run; on a shared or loaded machine the ratio is noise
plus the machine's other work, not a verdict.

    python benchmarks/bench_dashboard.py [--generations 30] [--repeats 3] [--postgres URL]
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

RUN = ["--preset", "demo", "--popsize", "8", "--episode-steps", "200", "--executor", "serial",
       "--quiet"]  # fmt: skip
MERGE = ["--merge-at", "10"]  # one merge in each measured run: its K-Means too


def antmorph(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "antmorph", *args], check=True, capture_output=True, text=True,
        **kwargs,
    )  # fmt: skip


class Poller(threading.Thread):
    """A browser tab's polls: the run's curves after the last generation seen, every second;
    the runs list every two seconds."""

    def __init__(self, base: str) -> None:
        super().__init__(daemon=True)
        self.base, self.stop, self.polls = base, threading.Event(), 0

    def get(self, path: str) -> bytes:
        with urllib.request.urlopen(self.base + path, timeout=30) as answer:
            return answer.read()

    def run(self) -> None:
        last, run_id, tick = -1, None, 0
        while not self.stop.wait(1.0):
            try:
                if run_id is None:
                    listed = json.loads(self.get("/api/runs?state=RUNNING"))
                    run_id = listed[-1]["id"] if listed else None
                if run_id is not None:
                    got = json.loads(self.get(f"/api/runs/{run_id}/curves?after={last}"))
                    last = got["last"]
                if tick % 2 == 0:
                    self.get("/runs/rows")
                self.polls += 1
            except OSError:
                pass  # the database not there yet: the next tick
            tick += 1


def one_run(db: str, generations: int, name: str, watched: bool) -> float:
    """Generations per second of one run (its own stored wall times: the training, not the
    process's start-up), with or without a polled dashboard beside it."""
    server = poller = None
    if watched:
        server = subprocess.Popen(
            [sys.executable, "-m", "antmorph", "dashboard", "--db", db, "--port", "0"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )  # fmt: skip
        address = re.search(r"(http://\S+)", server.stdout.readline()).group(1).rstrip("/")
        poller = Poller(address)
        poller.start()
    try:
        antmorph("run", *RUN, *MERGE, "--generations", str(generations), "--name", name, "--db", db)
    finally:
        if poller is not None:
            poller.stop.set()
            poller.join()
        if server is not None:
            server.send_signal(signal.SIGINT)
            server.wait(timeout=60)
    import antmorph as library

    with library.open(db) as view:
        seconds = float(view.generations(name)["wall_time_s"].sum())
    return generations / seconds


def measure(db: str, generations: int, repeats: int, label: str) -> None:
    antmorph(
        "run", *RUN, "--generations", "2", "--merge-at", "none", "--name", "warm-up", "--db", db
    )
    alone, watched = [], []
    for i in range(repeats):
        alone.append(one_run(db, generations, f"alone-{i}", watched=False))
        watched.append(one_run(db, generations, f"watched-{i}", watched=True))
    a, w = statistics.median(alone), statistics.median(watched)
    print(f"{label}: generations/s alone {[round(x, 2) for x in alone]}, "
          f"with the dashboard {[round(x, 2) for x in watched]}")  # fmt: skip
    print(f"RESULT backend={label} alone_gen_per_s={a:.3f} watched_gen_per_s={w:.3f} "
          f"dashboard_slowdown_ratio={w / a:.3f}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--postgres", metavar="URL", help="an empty PostgreSQL database too")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as directory:
        measure(str(Path(directory) / "bench.db"), args.generations, args.repeats, "sqlite")
    if args.postgres:
        measure(args.postgres, args.generations, args.repeats, "postgresql")
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(
        f"measured at {started}; machine load (1, 5, 15 min): {Path('/proc/loadavg').read_text()}"
    )


if __name__ == "__main__":
    main()
