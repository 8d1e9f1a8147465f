"""Issue 33's paper-scale runs, trained to their end: each call continues where the last stopped.

    python benchmarks/paper_scale_run.py --db /root/antmorph-paper/paper.db [--workers 2]

Run it from the frozen install (benchmarks/paper_scale_freeze.sh makes one; docs/paper-scale.md
names its revision), so that every generation of the experiment comes from the same code. It
lowers its own priority to nice 19 (its workers inherit it) and trains, in this order:

1. αABCD ``abcd-s0`` (``--preset abcd --seed 0``) to its 600th generation, where it is stopped
   as Ctrl-C stops it (INTERRUPTED, resumable) once generation 599, a kept checkpoint, is
   committed;
2. Evolve & Merge ``em-s0``: ``branch abcd-s0 --from-generation 599 --merge-at
   600,800,1000,1200,1400``, the paper's Evolve & Merge 600 generations sooner
   (docs/training.md), to 1,600;
3. static ``static-s0`` (``--preset static --seed 0``) to 1,600;
4. ``abcd-s0`` resumed from 600 to 1,600.

Evolve & Merge goes before the rest of αABCD because αABCD's generations 600–1,599 were already
trained once, on the machine this experiment lost (docs/paper-scale.md): a run of the same
config and seed stores the same generations, so they add nothing new until the end, where
Table 1 needs them in the same database. Each step skips what is done and resumes what stopped
(a killed process's run resumes at once on the same host), so the same command continues the
whole experiment bit for bit after any stop. One plain line per committed generation goes to
stdout, and at the end, finished or stopped, one ``RESULT`` line per run (its state, generations
stored of its total, last population mean) for the closing notes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import antmorph
from antmorph.evolution.loop import GenerationReport, RunInterruptedError
from antmorph.evolution.presets import PAPER_MERGES

BRANCH_AT = PAPER_MERGES[0] - 1
"""Evolve & Merge continues αABCD from the checkpoint it kept after generation 599."""


class _StopAfter(KeyboardInterrupt):
    """Raised from the listener once the generation asked for is committed: the run then ends
    INTERRUPTED, exactly as Ctrl-C between two generations leaves it."""


def _printer(stop_after: int | None = None):
    def listener(report: GenerationReport) -> None:
        merged = f" merged to {report.merged_to} rules" if report.merged_to else ""
        print(
            f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} {report.name} "
            f"generation {report.generation + 1}/{report.total} mean {report.fitness_mean:.1f} "
            f"max {report.fitness_max:.1f} rules {report.rule_count} steps {report.env_steps} "
            f"{report.wall_time_s:.1f}s{merged}",
            flush=True,
        )
        if stop_after is not None and report.generation >= stop_after:
            raise _StopAfter

    return listener


def _state(db: antmorph.Client, name: str) -> tuple[str | None, int]:
    """The run's state and its committed generations (``None, 0``: not stored yet)."""
    rows = db.runs(name=name)
    if rows.empty:
        return None, 0
    row = rows.iloc[0]
    return str(row["state"]), int(row["generations_done"])


def _continue(db: antmorph.Client, name: str, workers: int, stop_after: int | None = None):
    print(f"resuming {name}", flush=True)
    return db.resume(name, workers=workers, on_generation=_printer(stop_after))


RUNS = ("abcd-s0", "em-s0", "static-s0")


def _results(db: antmorph.Client) -> None:
    """One ``RESULT`` line per run of the experiment that is stored."""
    for name in RUNS:
        rows = db.runs(name=name)
        if rows.empty:
            continue
        row = rows.iloc[0]
        last = db.generations(name)["fitness_mean"].iloc[-1] if row["generations_done"] else None
        print(
            f"RESULT {name} state={row['state']} "
            f"generations={row['generations_done']}/{row['generations']} population_mean={last}",
            flush=True,
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--db", required=True, help="the experiment's database (made if missing)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    os.nice(19 - os.nice(0))
    db = antmorph.open(args.db, write=True, create=not os.path.exists(args.db))
    print(f"antmorph {antmorph.__version__} from {os.path.dirname(antmorph.__file__)}", flush=True)
    try:
        return _train(db, args.workers)
    finally:  # finished or stopped: where each run stands
        _results(db)


def _train(db: antmorph.Client, workers: int) -> int:
    """The four steps of the module docstring, each skipped when done and resumed when stopped."""
    state, done = _state(db, "abcd-s0")
    try:
        if state is None:
            print("training abcd-s0", flush=True)
            stop = _printer(BRANCH_AT)
            db.train("abcd", seed=0, name="abcd-s0", workers=workers, on_generation=stop)
        elif done <= BRANCH_AT:
            _continue(db, "abcd-s0", workers, BRANCH_AT)
    except RunInterruptedError:
        if _state(db, "abcd-s0")[1] <= BRANCH_AT:
            raise  # a real Ctrl-C before the branch point: stop here, resumable
        print(f"abcd-s0 stopped after generation {BRANCH_AT} for the branch", flush=True)

    state, _ = _state(db, "em-s0")
    if state is None:
        print("branching em-s0 from abcd-s0 after generation 599", flush=True)
        db.branch_from_generation(
            "abcd-s0",
            BRANCH_AT,
            merge_at=PAPER_MERGES,
            name="em-s0",
            workers=workers,
            on_generation=_printer(),
        )
    elif state != "FINISHED":
        _continue(db, "em-s0", workers)

    state, _ = _state(db, "static-s0")
    if state is None:
        print("training static-s0", flush=True)
        db.train("static", seed=0, name="static-s0", workers=workers, on_generation=_printer())
    elif state != "FINISHED":
        _continue(db, "static-s0", workers)

    if _state(db, "abcd-s0")[0] != "FINISHED":
        _continue(db, "abcd-s0", workers)
    print("all three runs finished", flush=True)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except RunInterruptedError as stopped:
        print(f"interrupted: {stopped}", flush=True)
        sys.exit(130)
