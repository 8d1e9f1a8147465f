"""What docs/medium.md reads: the medium study's Table 1, the paper's comparisons, the figures,
whether the ant walks, where the time went, and the checks, from the study's database.

    python benchmarks/medium_study.py --db COPY.db --log study.log --out docs/medium

The study itself is `antmorph study create medium --scale medium` and `antmorph study run
medium --workers 2` (docs/study.md); this script trains nothing. ``--db`` is a copy of the
study's database made with `antmorph db backup` (and `antmorph db upgrade`d when the study ran
on an older release); the script only reads it. ``--log`` is the study's text log (`study run
--log-format text`), where the time per task comes from. Each step is an `antmorph` command in
its own process, as a user would type it, and writes into ``--out``:

- ``db_check.txt``: `antmorph db check`;
- ``table1.txt``, ``report.json`` and the report's figures: `antmorph report` under the study's
  protocol (``--protocol``, default quick);
- ``compare-A-vs-B.json``: `antmorph compare` of each reduced rule set (6,144 … 384 rules)
  against αABCD, and of αABCD against the static network, on the original, the novel and the
  worst-novel-body score;
- ``walking.json``: on the standard body, each run's distance per evaluation episode (the
  stored progress term × 0.0165 s: the potential is the distance over the control step);
- ``time.json``: wall time per task and per task kind, from the log (a gap of more than
  ``GAP_S`` between two of its lines is a stop and counts for nothing);
- ``verify.json``: `antmorph verify` of every seed-0 run and branch (3 generations each, every
  merge, 3 episodes);
- ``summary.md``: the tables docs/medium.md is written from, with the quick study's Table 1
  (``--quick``, docs/reproduction/report.json) and the paper's beside.

Every figure it prints is also a ``RESULT`` line.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections import defaultdict
from datetime import datetime
from pathlib import Path

import numpy as np
from future_directions import antmorph  # one `antmorph` command in its own process

GAP_S = 120.0
"""Two log lines further apart than this: the study was stopped in between (it writes a line
at least every 30 s while a task runs)."""

PAPER = {
    # Table 1 of Pedersen & Risi (GECCO 2021): parameters, orig. score, novel score (mean ± std).
    "static": (12288, (3513, 221), (2095, 442)),
    "small-static": (1536, (3040, 170), (923, 387)),
    "noisy-0.05": (12288, (3283, 213), (2172, 395)),
    "noisy-0.1": (12288, (3020, 126), (2256, 226)),
    "rules-500": (2500, (2185, 92), (1931, 90)),
    "abc": (36864, (1731, 158), (1462, 206)),
    "abcd": (61440, (2528, 52), (2173, 126)),
    "6144": (30720, (2649, 13), (2259, 100)),
    "3072": (15360, (2631, 21), (2244, 123)),
    "1536": (7680, (2631, 27), (2323, 90)),
    "768": (3840, (2580, 33), (2286, 157)),
    "384": (1920, (2516, 44), (2267, 186)),
}
"""The paper's rows, keyed as :func:`row_key` names the study's."""


def row_key(row: dict, client) -> str:
    """A Table 1 row's key in PAPER: the rule count of a branch and of Evolve & Merge itself (384
    at the paper's and the medium scale), else its runs' preset."""
    if row.get("branch"):
        return str(row["branch"][2])
    run = row["runs"][0]["id"]
    preset = client.run(run).preset
    if preset == "evolve-merge":
        return str(client.generations(run)["rule_count"].iloc[-1])
    return preset


def walking(client, report: dict, protocol: str) -> dict:
    """Per row: each counted run's mean distance (m) per episode on the standard body."""
    from antmorph.env.physics import CONTROL_TIMESTEP

    walked = {}
    for row in report["rows"]:
        per_run = []
        for run in row["runs"]:
            episodes = client.evaluations(run["id"], protocol=protocol)
            standard = episodes[episodes["morphology"] == "standard"]
            per_run.append(float((standard["progress"] * CONTROL_TIMESTEP).mean()))
        walked[row_key(row, client)] = per_run
    return walked


def task_times(log: Path) -> dict:
    """Wall seconds per task from the study's text log, stops left out."""
    line = re.compile(r"^(\S+ \S+) study \S+ (started|done|task) (\S+)")
    seconds: dict[str, float] = defaultdict(float)
    running, last = None, None
    for text in log.read_text().splitlines():
        match = line.match(text)
        if not match:
            continue
        at = datetime.fromisoformat(match[1]).timestamp()
        if running is not None and last is not None and at - last <= GAP_S:
            seconds[running] += at - last
        last = at
        if match[2] == "started":
            running = match[3]
        elif match[2] == "done":
            running = None
    kinds: dict[str, float] = defaultdict(float)
    for task, spent in seconds.items():
        kinds[_kind(task)] += spent
    return {"tasks": dict(seconds), "kinds": dict(kinds)}


def _kind(task: str) -> str:
    if task.startswith("evaluate/"):
        return "evaluate"
    if task.startswith("branch/"):
        return "branch"
    if task.startswith("run/"):
        return f"run/{task.split('/')[1]}"
    return task


def _cell(values: list[float] | dict, digits: int = 1) -> str:
    if isinstance(values, dict):
        mean, std, n = values["mean"], values["std"], values["n"]
    else:
        mean, std, n = np.mean(values), np.std(values, ddof=1), len(values)
    if mean is None:
        return "-"
    return f"{mean:,.{digits}f} ± {std:,.{digits}f}" + ("" if n == 5 else f" (n={n})")


def summary(
    report: dict,
    keys: list[str],
    comparisons: dict,
    walked: dict,
    times: dict,
    cores: int,
    quick: dict | None = None,
) -> str:
    """The tables of docs/medium.md. ``quick`` is the quick study's report (``report --json``,
    committed as docs/reproduction/report.json): its rows sit beside those of the same label.
    Core-hours are the cores the study held (``cores``: its ``--workers`` ×
    ``--concurrent-runs``) × wall time, an upper bound on what it used: the workers idle while
    the master updates the ES or merges."""
    quick_rows = {row["label"]: row for row in quick["rows"]} if quick else {}
    lines = [
        "| model | parameters | medium: orig. | medium: novel | medium: worst novel body "
        "| quick: orig. | quick: novel | paper: orig. | paper: novel "
        "| distance on the standard body (m / 1,000 steps) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row, key in zip(report["rows"], keys, strict=True):
        paper = ("-", "-")
        if key in PAPER:  # a study at another scale has other rule counts
            _, original, novel = PAPER[key]
            paper = (f"{original[0]:,} ± {original[1]}", f"{novel[0]:,} ± {novel[1]}")
        small = quick_rows.get(row["label"])
        beside = ("-", "-") if small is None else (_cell(small["original"]), _cell(small["novel"]))
        lines.append(
            f"| {row['label']} | {row['parameters']:,} | {_cell(row['original'])} | "
            f"{_cell(row['novel'])} | {_cell(row['worst_novel'])} | {beside[0]} | {beside[1]} | "
            f"{paper[0]} | {paper[1]} | {_cell(walked[key], 2)} |"
        )
    lines += [
        "",
        "| A vs B | score | difference of means [95% CI] | Mann–Whitney p | Cliff's δ |",
        "|---|---|---|---|---|",
    ]
    for pair, compared in comparisons.items():
        for c in compared["comparisons"]:  # fewer than 3 runs a side: no interval, no test
            ci = "" if c["ci_low"] is None else f" [{c['ci_low']:+.1f}, {c['ci_high']:+.1f}]"
            p = "-" if c["p_value"] is None else f"{c['p_value']:.3g}"
            delta = "-" if c["cliffs_delta"] is None else f"{c['cliffs_delta']:+.2f}"
            lines.append(f"| {pair} | {c['metric']} | {c['difference']:+.1f}{ci} | {p} | {delta} |")
    lines += ["", "| task kind | wall time (h) | core-hours held |", "|---|---|---|"]
    for kind, spent in sorted(times["kinds"].items()):
        lines.append(f"| {kind} | {spent / 3600:.2f} | {spent * cores / 3600:.2f} |")
    total = sum(times["kinds"].values())
    lines.append(f"| all | {total / 3600:.2f} | {total * cores / 3600:.2f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", type=Path, required=True, help="a copy of the study's database")
    parser.add_argument("--log", type=Path, required=True, help="the study's text log")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--protocol", default="quick", help="the study's evaluation protocol")
    parser.add_argument(
        "--quick",
        type=Path,
        default=Path(__file__).parent.parent / "docs" / "reproduction" / "report.json",
        help="the quick study's report --json, whose rows go beside",
    )
    parser.add_argument("--workers", default="2", help="for verify")
    parser.add_argument(
        "--cores",
        type=int,
        default=2,
        help="cores the study held (its --workers × --concurrent-runs)",
    )
    args = parser.parse_args()
    db, out, protocol = args.db.resolve(), args.out.resolve(), args.protocol
    out.mkdir(parents=True, exist_ok=True)
    started = time.time()

    checked = antmorph(db, "db", "check", check=False)
    (out / "db_check.txt").write_text(checked.stdout + checked.stderr)
    report_text = antmorph(db, "report", "--protocol", protocol)
    (out / "table1.txt").write_text(report_text.stdout)
    report = json.loads(antmorph(db, "report", "--protocol", protocol, "--json").stdout)
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    antmorph(db, "report", "--protocol", protocol, "--plots", str(out))

    import antmorph as am

    client = am.open(db)
    keys = [row_key(row, client) for row in report["rows"]]
    by_key = dict(zip(keys, report["rows"], strict=True))
    reduced = sorted((k for k in keys if k.isdigit()), key=int, reverse=True)
    pairs = [(k, "abcd") for k in reduced] + [("abcd", "static")]
    comparisons = {}
    for a, b in pairs:
        if a not in by_key or b not in by_key:
            continue
        ids = [by_key[a]["model_id"][:12], by_key[b]["model_id"][:12]]
        compared = json.loads(
            antmorph(db, "compare", *ids, "--protocol", protocol, "--json").stdout
        )
        comparisons[f"{a} vs {b}"] = compared
        (out / f"compare-{a}-vs-{b}.json").write_text(json.dumps(compared, indent=1) + "\n")

    quick = json.loads(args.quick.read_text()) if args.quick.exists() else None
    walked = walking(client, report, protocol)
    (out / "walking.json").write_text(json.dumps(walked, indent=1) + "\n")
    times = task_times(args.log)
    (out / "time.json").write_text(json.dumps(times, indent=1) + "\n")

    seed0 = [run["name"] for row in report["rows"] for run in row["runs"] if run["seed"] == 0]
    sample = ["verify", *seed0, "--episodes", "3", "--workers", args.workers, "--json", "-q"]
    verified = antmorph(db, *sample, check=False)
    (out / "verify.json").write_text(verified.stdout)
    (out / "summary.md").write_text(
        summary(report, keys, comparisons, walked, times, args.cores, quick)
    )

    for pair, compared in comparisons.items():
        for c in compared["comparisons"]:
            p = "nan" if c["p_value"] is None else f"{c['p_value']:.3g}"
            name = pair.replace(" ", "-")
            print(f"RESULT {name}-{c['metric']} difference={c['difference']:.2f} p={p}")
    for key, per_run in walked.items():
        print(f"RESULT walk-{key} metres_per_episode={np.mean(per_run):.2f}")
    wall_hours = sum(times["kinds"].values()) / 3600
    print(f"RESULT wall_hours={wall_hours:.2f} core_hours_held={wall_hours * args.cores:.2f}")
    print(f"RESULT db_check_rc={checked.returncode} verify_rc={verified.returncode}")
    print(f"done in {(time.time() - started) / 60:.1f} min", flush=True)


if __name__ == "__main__":
    main()
