"""The paper's future directions at the demo's scale: CMA-ES against OpenES on the same merged
rule sets, and the reward-modulated and recurrent models beside αABCD and static, on the
paper's bodies and the harsher ones. Its outputs are what docs/future.md reads.

    nice -n 19 python benchmarks/future_directions.py --db /root/antmorph-future/future.db \\
        --out docs/future

Every step is an `antmorph` command in its own process (2 workers), so the script can be killed
at any moment and started again with the same command: a finished run is skipped, a stopped one
resumed, an evaluation continues where it stopped.

1. Parents: the demo (Evolve & Merge in miniature: 1,536 → 768 → 384 rules, merges after
   generations 10 and 20 of 30; 40 × 300-step episodes), seeds 0–4.
2. From each parent's last merge (384 rules, 1,920 parameters), two branches to generation 60
   with the same population and episode length, so the same budget in episodes: OpenES (the
   parent's own optimizer, continued) and CMA-ES (``--set optimizer=cma``, full covariance).
3. The demo's scale for every other model, seeds 0–4: αABCD (one rule per connection, no
   merge), the static network, the reward-modulated and the recurrent Hebbian networks (both
   with the demo's merges).
4. Every run evaluated under ``quick`` (the paper's 31 bodies × 10 episodes × 1,000 steps) and
   ``harsh-quick`` (the standard body and 14 harsher ones × 10 × 1,000).
5. ``antmorph report`` (JSON and figures) under each protocol, and ``antmorph compare`` of the
   pairs docs/future.md discusses, as JSON, into ``--out``.
6. The floors: ``antmorph evaluate --baseline zero,random`` under each protocol in a database
   of their own beside ``--db`` (so the study's Table 1 stays the models'), their report as
   ``floors-{protocol}.json``. ``benchmarks/future_evidence.py`` then reads ``--out``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

SEEDS = range(5)
SCALE = ["--generations", "30", "--popsize", "40", "--episode-steps", "300"]
"""The demo's own scale, given explicitly so that every model runs at it."""
BRANCH_GENERATIONS = 60
PROTOCOLS = ("quick", "harsh-quick")

MODELS = {
    "em": ["--preset", "demo"],
    "abcd": ["--preset", "abcd", *SCALE],
    "static": ["--preset", "static", *SCALE],
    "modulated": ["--preset", "modulated-demo"],
    "recurrent": ["--preset", "recurrent-demo"],
}
"""Run name prefix → how it is started (its seed and name are added)."""

COMPARISONS = [
    ("cma", "openes"),
    ("cma", "em"),
    ("modulated", "em"),
    ("recurrent", "em"),
    ("modulated", "abcd"),
    ("recurrent", "abcd"),
    ("abcd", "static"),
]


def antmorph(db: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "antmorph", *args, "--db", str(db)]
    print(time.strftime("%H:%M:%S"), "antmorph", " ".join(args), flush=True)
    done = subprocess.run(command, capture_output=True, text=True)
    if check and done.returncode != 0:
        raise SystemExit(f"failed: antmorph {' '.join(args)}\n{done.stderr}")
    return done


def runs(db: Path) -> dict[str, dict]:
    if not db.exists():
        return {}
    listed = antmorph(db, "runs", "--json", check=False)
    return {r["name"]: r for r in json.loads(listed.stdout or "[]")}


def train(db: Path, name: str, start: list[str]) -> None:
    """Start ``name``, or resume it if it stopped; nothing if it finished."""
    known = runs(db).get(name)
    if known is None:
        antmorph(db, "run", *start, "--name", name, "--workers", "2", "--quiet")
    elif known["status"] != "FINISHED":
        antmorph(db, "resume", name, "--workers", "2", "--quiet")


def last_merge(db: Path, name: str) -> int:
    """The id of the run's last merge event (``antmorph export`` lists them in order)."""
    import antmorph as library

    with library.open(db) as client:
        return int(client.merges(name)["merge_id"].iloc[-1])


def branch(db: Path, name: str, parent: str, optimizer: str) -> None:
    known = runs(db).get(name)
    if known is None:
        antmorph(
            db,
            "branch",
            "--from-merge",
            str(last_merge(db, parent)),
            "--generations",
            str(BRANCH_GENERATIONS),
            "--set",
            f"optimizer={optimizer}",
            "--name",
            name,
            "--workers",
            "2",
            "--quiet",
        )
    elif known["status"] != "FINISHED":
        antmorph(db, "resume", name, "--workers", "2", "--quiet")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    db, out = args.db.resolve(), args.out.resolve()
    started = time.time()
    for seed in SEEDS:
        train(db, f"em-s{seed}", [*MODELS["em"], "--seed", str(seed)])
        branch(db, f"openes-s{seed}", f"em-s{seed}", "openes")
        branch(db, f"cma-s{seed}", f"em-s{seed}", "cma")
    for prefix in ("abcd", "static", "modulated", "recurrent"):
        for seed in SEEDS:
            train(db, f"{prefix}-s{seed}", [*MODELS[prefix], "--seed", str(seed)])
    names = sorted(runs(db))
    for protocol in PROTOCOLS:
        antmorph(db, "evaluate", *names, "--protocol", protocol, "--workers", "2", "--quiet")
    out.mkdir(parents=True, exist_ok=True)
    for protocol in PROTOCOLS:
        report = antmorph(db, "report", "--protocol", protocol, "--json")
        (out / f"report-{protocol}.json").write_text(report.stdout)
        antmorph(db, "report", "--protocol", protocol, "--plots", str(out / protocol))
        for a, b in COMPARISONS:
            runs_a = [f"{a}-s{s}" for s in SEEDS]
            runs_b = [f"{b}-s{s}" for s in SEEDS]
            labels = _labels(json.loads(report.stdout), runs_a, runs_b)
            if labels is None:
                continue
            compared = antmorph(db, "compare", *labels, "--protocol", protocol, "--json")
            (out / f"compare-{protocol}-{a}-vs-{b}.json").write_text(compared.stdout)
    floors = db.with_name(db.stem + "-floors.db")
    for protocol in PROTOCOLS:
        antmorph(floors, "evaluate", "--baseline", "zero,random", "--protocol", protocol, "--quiet")
        report = antmorph(floors, "report", "--protocol", protocol, "--json")
        (out / f"floors-{protocol}.json").write_text(report.stdout)
    print(f"done in {(time.time() - started) / 60:.1f} min", flush=True)
    for path in sorted(out.glob("compare-*.json")):
        pair = path.stem.removeprefix("compare-")
        for c in json.loads(path.read_text())["comparisons"]:
            if c["metric"] == "novel":
                p = "nan" if c["p_value"] is None else f"{c['p_value']:.3g}"
                print(f"RESULT {pair} novel_difference={c['difference']:.2f} p={p}")


def _labels(report: dict, runs_a: list[str], runs_b: list[str]) -> list[str] | None:
    """The Table 1 labels of the rows holding these runs (one row each, or None)."""
    found = []
    for wanted in (runs_a, runs_b):
        rows = [r for r in report["rows"] if {x["name"] for x in r["runs"]} & set(wanted)]
        if len(rows) != 1:
            return None
        found.append(rows[0]["model_id"][:8])
    return found


if __name__ == "__main__":
    main()
