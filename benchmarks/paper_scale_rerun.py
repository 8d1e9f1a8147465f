"""Issue 33's runs trained again after the machine that held them was lost, checked against what
the lost runs published: does the rerun store the same numbers, to the last bit?

    python benchmarks/paper_scale_rerun.py --db /root/antmorph-paper/paper.db \
        --published docs/paper-scale [--scored /root/antmorph-paper/out/checkpoints.json] \
        --out docs/paper-scale/rerun.json

The lost database is gone, but docs/paper-scale keeps numbers it held at full precision:

- each generation's population mean, max and env steps of ``abcd-s0`` for generations 0–66
  (``pybullet_run.json``'s ``port_*`` columns) and 1,000–1,040 (``pybullet_from999.json``);
- ``abcd-s0``'s population mean averaged over each window of 25 generations from 600 to 1,199
  (``diag.json``'s column of the run the diagnostic branched from);
- what ``progress.json`` says of each run, over the generations the lost one had, once the
  rerun has them all (its last and best population mean, its last max, its env steps in all);
- each kept checkpoint's ES mean (``drift.json``: its norm, largest magnitude and the root
  mean square of each rule column) of ``abcd-s0`` and ``em-s0``;
- each kept checkpoint's optimizer state as ``es_signal.adam`` describes it (``signal.json`` of
  ``abcd-s0``, ``signal_em.json`` of ``em-s0``: Adam's m/√v, the next step, σ and the learning
  rate, the σ history the state remembers), a check of Adam's moments where ``drift.json``
  checks the mean;
- each kept checkpoint's score under ``quick`` (``checkpoints.json``: original and novel),
  compared with ``--scored``, the same file written by ``paper_scale.py --score --out`` for the
  rerun's database (kept outside docs/ until the rerun has passed the lost runs).

Same config and seed give the same stored results (docs/design.md), so every number compared
must be equal: ``rerun.json`` counts the equal and the different ones per source, and lists the
first few that differ. Prints ``RESULT`` lines.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from es_signal import adam, stored_run
from paper_scale import _window_mean, curve_numbers, drift

import antmorph

GENERATION_SOURCES = {"pybullet_run.json": "abcd-s0", "pybullet_from999.json": "abcd-s0"}
GENERATION_FIELDS = {"port_mean": "fitness_mean", "port_max": "fitness_max",
                     "port_env_steps": "env_steps"}  # fmt: skip
SIGNAL_SOURCES = {"signal.json": "abcd-s0", "signal_em.json": "em-s0"}
DRIFT_FIELDS = ("norm", "max_abs", "rule_column_rms")
SCORE_FIELDS = ("original", "novel")


def _tally(pairs: list[tuple[str, object, object]]) -> dict:
    """Equal and different counts of (what, published, rerun) pairs; the first 5 that differ."""
    different = [
        {"what": what, "published": published, "rerun": rerun}
        for what, published, rerun in pairs
        if published != rerun
    ]
    equal = len(pairs) - len(different)
    return {"compared": len(pairs), "equal": equal, "different": different[:5]}


def generations(db, published: Path) -> dict:
    out = {}
    for source, run in GENERATION_SOURCES.items():
        curve = None if db.runs(name=run).empty else db.generations(run).set_index("generation")
        pairs = []
        for row in json.loads((published / source).read_text())["rows"]:
            g = int(row["generation"])
            if curve is None or g not in curve.index:
                continue  # not trained again yet
            for theirs, ours in GENERATION_FIELDS.items():
                value = curve.at[g, ours]
                value = int(value) if ours == "env_steps" else float(value)
                pairs.append((f"{run} generation {g} {ours}", row[theirs], value))
        out[source] = _tally(pairs)
    return out


def windows(db, published: Path) -> dict:
    """``diag.json``'s window means of the run its branch left, each once the rerun has all
    of its window's generations."""
    lost = json.loads((published / "diag.json").read_text())
    run = lost["parent"]
    curve = None if db.runs(name=run).empty else db.generations(run)
    pairs = []
    for row in lost["windows"]:
        first, last = row["generations"]
        if curve is None or curve["generation"].between(first, last).sum() != last - first + 1:
            continue  # not trained again yet
        mean = _window_mean(curve, (first, last))
        pairs.append((f"{run} generations {first}-{last} mean", row[run], mean))
    return _tally(pairs)


def progress(db, published: Path) -> dict:
    """``progress.json``'s numbers of each run, over as many generations as the lost one had,
    for each run the rerun has trained that far."""
    lost = json.loads((published / "progress.json").read_text())
    pairs = []
    for name, theirs in lost.items():
        if db.runs(name=name).empty:
            continue
        curve = db.generations(name)
        if len(curve) < theirs["own_generations"]:
            continue  # not as far yet
        ours = curve_numbers(curve.iloc[: theirs["own_generations"]])  # as far as the lost one
        pairs += [(f"{name} {field}", theirs[field], mine) for field, mine in ours.items()]
    return _tally(pairs)


def checkpoints(db, published: Path) -> dict:
    lost = json.loads((published / "drift.json").read_text())
    kept = drift(db, db.runs())
    ours = {name: {row["generation"]: row for row in rows} for name, rows in kept.items()}
    pairs = []
    for name, rows in lost.items():
        for row in rows:
            mine = ours.get(name, {}).get(row["generation"])
            if mine is None:
                continue
            for field in DRIFT_FIELDS:
                if field in row:
                    pairs.append((f"{name} {row['generation']} {field}", row[field], mine[field]))
    return _tally(pairs)


def optimizer(db, published: Path) -> dict:
    """``es_signal.adam``'s rows of each kept checkpoint both the lost run and the rerun hold
    (the lost files' last row is the checkpoint that was latest then: compared only where the
    rerun holds that generation too), every field."""
    out = {}
    for source, run in SIGNAL_SOURCES.items():
        lost = json.loads((published / source).read_text())[run]["adam"]
        ours = (
            {}
            if db.runs(name=run).empty
            else {r["generation"]: r for r in adam(stored_run(db, run))}
        )
        pairs = [
            (f"{run} {row['generation']} {field}", value, ours[row["generation"]][field])
            for row in lost
            if row["generation"] in ours
            for field, value in row.items()
            if field != "generation"
        ]
        out[source] = _tally(pairs)
    return out


def scores(published: Path, scored: Path) -> dict:
    lost = json.loads((published / "checkpoints.json").read_text())
    mine = json.loads(scored.read_text())
    pairs = []
    for name, kept in lost.items():
        for generation, [row] in kept.items():
            if generation in mine.get(name, {}):
                [ours] = mine[name][generation]
                for field in SCORE_FIELDS:
                    pairs.append((f"{name} {generation} {field}", row[field], ours[field]))
    return _tally(pairs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True, help="the rerun's database")
    parser.add_argument("--published", required=True, type=Path, help="docs/paper-scale")
    parser.add_argument("--scored", type=Path, help="paper_scale.py --score's checkpoints.json")
    parser.add_argument("--out", required=True, type=Path)
    args = parser.parse_args()
    with antmorph.open(args.db) as db:
        report = {
            "runs": {
                str(row["name"]): int(row["generations_done"]) for _, row in db.runs().iterrows()
            },
            "generations": generations(db, args.published),
            "windows": windows(db, args.published),
            "progress": progress(db, args.published),
            "checkpoints": checkpoints(db, args.published),
            "optimizer": optimizer(db, args.published),
        }
    if args.scored is not None and args.scored.exists():
        report["scores"] = scores(args.published, args.scored)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    tallies = {
        **report["generations"],
        "diag.json": report["windows"],
        "progress.json": report["progress"],
        "drift.json": report["checkpoints"],
        **report["optimizer"],
    }
    if "scores" in report:
        tallies["checkpoints.json"] = report["scores"]
    for source, tally in tallies.items():
        print(f"RESULT {source} compared={tally['compared']} equal={tally['equal']}")


if __name__ == "__main__":
    main()
