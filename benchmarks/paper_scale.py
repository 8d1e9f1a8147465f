"""Issue 33's paper-scale runs, as they stand: progress, curves, and scores of kept checkpoints.

    python benchmarks/paper_scale.py --db /root/antmorph-paper/paper.db --out docs/paper-scale \
        [--log /root/antmorph-paper/abcd-s0.log ...] [--score]

Reads the database read-only (``antmorph.open``) while the runs train and writes into ``--out``:

- ``progress.json``: per run, generations stored of its total, the last and best population
  mean and the last max, env steps, and the hours from its start to its last commit (stops
  between sessions included);
- ``training_curves.png``: population mean and max against generation (and against env steps
  on a second x axis), the merges marked with their rule counts;
- with ``--score``: each kept checkpoint at a multiple of 200 generations scored under ``quick``
  (31 bodies × 10 episodes × 1,000 steps; `antmorph evaluate RUN --generation G`), skipped when
  stored already, and ``checkpoints.json``: per checkpoint its original and novel score and the
  metres walked per 1,000 steps on the standard body (when it first stands, first walks).

Prints ``RESULT`` lines (generations per run, population means) for the closing notes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import antmorph  # noqa: E402

SCORE_EVERY = 200
PROTOCOL = "quick"


def progress(db, runs) -> dict:
    out = {}
    for _, row in runs.iterrows():
        curve = db.generations(row["name"])
        end = row["ended_at"] if pd.notna(row["ended_at"]) else row["heartbeat_at"]
        out[row["name"]] = {
            "id": int(row["id"]),
            "state": row["state"],
            "preset": row["preset"],
            "generations_done": int(len(curve)),
            "generations": int(row["generations"]),
            "last_population_mean": _float(curve["fitness_mean"].iloc[-1]) if len(curve) else None,
            "best_population_mean": _float(curve["fitness_mean"].max()) if len(curve) else None,
            "last_population_max": _float(curve["fitness_max"].iloc[-1]) if len(curve) else None,
            "env_steps": int(curve["env_steps"].sum()) if len(curve) else 0,
            # since the first start (started_at is the latest session's), and the training's own
            "hours_since_start": round((end - row["created_at"]).total_seconds() / 3600.0, 2),
            "training_hours": round(float(curve["wall_time_s"].sum()) / 3600.0, 2),
        }
    return out


def _float(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


def curves(db, runs, out: Path, scored: dict | None = None) -> Path:
    """Population mean and max per generation, one line style per run, merges dotted; the ES
    mean's score on the standard body at each scored checkpoint (``scored``: checkpoints.json)
    as points: the mean itself is not played every generation, only kept checkpoints are."""
    fig, ax = plt.subplots(figsize=(10, 5), constrained_layout=True)
    for i, name in enumerate(runs["name"]):
        curve = db.generations(name)
        if not len(curve):
            continue
        style = ("-", "--", ":")[i % 3]
        (line,) = ax.plot(curve["generation"], curve["fitness_mean"], style, label=f"{name}: mean")
        ax.plot(curve["generation"], curve["fitness_max"], style, alpha=0.35,
                color=line.get_color(), label=f"{name}: max")  # fmt: skip
        points = sorted(
            (int(g), rows[0]["original"]) for g, rows in (scored or {}).get(name, {}).items()
        )
        if points:
            ax.plot(*zip(*points), "o", color=line.get_color(), markeredgecolor="black",
                    label=f"{name}: ES mean, standard body ({PROTOCOL})")  # fmt: skip
        for _, merge in db.merges(name).iterrows():
            ax.axvline(merge["generation"] + 0.5, color=line.get_color(), lw=0.8, ls=":")
            ax.annotate(f"{merge['rules_after']:,} rules", (merge["generation"], 0.02),
                        xycoords=("data", "axes fraction"), rotation=90, fontsize=7)  # fmt: skip
    ax.set_xlabel("generation (population 500, 1,000-step training episodes)")
    ax.set_ylabel("training fitness (1,000-step episodes)")
    ax.set_title(
        "Paper-scale runs, seed 0: population fitness as stored; ES mean at kept checkpoints"
    )
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(alpha=0.3)
    path = out / "training_curves.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def score_checkpoints(db_path: str, db, runs) -> dict:
    scored = {}
    for name in runs["name"]:
        done = len(db.generations(name))
        for generation in range(SCORE_EVERY - 1, done, SCORE_EVERY):
            command = [
                sys.executable, "-m", "antmorph", "evaluate", name, "--generation", str(generation),
                "--protocol", PROTOCOL, "--workers", "2", "--json", "--db", db_path,
            ]  # fmt: skip
            result = subprocess.run(command, capture_output=True, text=True)
            if result.returncode != 0:
                print(f"evaluate {name} {generation}: {result.stderr.strip()}", file=sys.stderr)
                continue
            scored.setdefault(name, {})[str(generation)] = json.loads(result.stdout)
    return scored


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--score", action="store_true")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    db = antmorph.open(args.db)
    runs = db.runs()
    state = progress(db, runs)
    (args.out / "progress.json").write_text(json.dumps(state, indent=1) + "\n")
    kept = args.out / "checkpoints.json"
    if args.score:
        kept.write_text(json.dumps(score_checkpoints(args.db, db, runs), indent=1) + "\n")
    curves(db, runs, args.out, json.loads(kept.read_text()) if kept.exists() else None)
    for name, run in state.items():
        print(
            f"RESULT {name} generations={run['generations_done']}/{run['generations']} "
            f"population_mean={run['last_population_mean']} best={run['best_population_mean']} "
            f"hours_since_start={run['hours_since_start']} training_hours={run['training_hours']}"
        )


if __name__ == "__main__":
    main()
