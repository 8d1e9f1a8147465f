"""Issue 33's paper-scale runs, as they stand: progress, curves, and scores of kept checkpoints.

    python benchmarks/paper_scale.py --db /root/antmorph-paper/paper.db --out docs/paper-scale \
        [--score] [--final] [--antmorph /root/antmorph-paper/frozen/.venv/bin/antmorph]
        [--medium-db /root/medium-rerun/medium.db] [--diag-db /root/antmorph-diag/diag.db]

Reads the database read-only (``antmorph.open``) while the runs train and writes into ``--out``:

- ``progress.json``: per run, generations stored of its total, the last and best population
  mean and the last max, env steps, and the hours from its start to its last commit (stops
  between sessions included);
- ``training_curves.png``: population mean and max against generation (env steps on the top
  axis), the merges marked with their rule counts, the ES mean's scores at kept checkpoints;
- ``drift.json``: per kept checkpoint, where the ES mean is (its norm, each rule column's root
  mean square, its largest magnitude) and how far it moved from the one before;
- ``episode_dynamics.json``: one standard-body episode of each kept checkpoint at a multiple
  of 200 generations, its weights' growth and the share of saturated actions, window by window;
- with ``--engines`` (needs ``antmorph[parity]``: pybullet and gym 0.23.1): ``engines.json``,
  each scored checkpoint's ES mean played from 10 replay seeds on the port and on pybullet's
  AntBulletEnv-v0 with the same network code (benchmarks/parity_learning.py's episodes);
- with ``--medium-db``: ``env_steps.png``, the population means of these runs and of the
  medium study's runs of the same models against env steps. The study's database is gone, so
  its seed-0 runs are trained again into that database (same config and seed: the same stored
  generations; their `quick` scores are checked against docs/medium/report.json):
  `antmorph run --preset P --seed 0 --generations 320 --popsize 64 --episode-steps 500
  --merge-at M --name medium-P-s0` for P = abcd, static (M = none) and evolve-merge
  (M = 120,160,200,240,280);
- with ``--diag-db``: the diagnostic branch (a copy of the database whose one branch continues
  αABCD with other settings) beside the run it branched from: ``diag.json`` (both population
  means over 25-generation windows), ``diag.png`` (those curves, the ES means' scores, Adam's
  next step against σ from es_signal.py's ``signal.json``/``signal_diag.json``) and, with
  ``--score``, ``diag_checkpoints.json`` (the branch's kept checkpoints under ``quick``); and
  where it also holds αABCD trained under ``hml`` (a run of its own), ``hml.json``, ``hml.png``
  and, with ``--score``, ``hml_checkpoints.json``: its ES means beside ``abcd-s0``'s;
- with ``--score``: each kept checkpoint at a multiple of 200 generations scored under ``quick``
  (31 bodies × 10 episodes × 1,000 steps; `antmorph evaluate RUN --generation G`), skipped when
  stored already, and ``checkpoints.json``: per checkpoint its original and novel score and the
  metres walked per 1,000 steps on the standard body (when it first stands, first walks);
- with ``--final``, for the runs that have FINISHED: each scored under ``paper`` (31 bodies ×
  100 episodes × 1,000 steps; resumable: only missing episodes play), the zero and random
  baselines under it, then ``table1.txt``, ``report.json`` and the report's figures in
  ``report/`` (filmstrips of each run's standard and worst body among them), ``final.md``
  (each row beside the paper's Table 1), ``db_check.txt`` and ``verify.json`` (`antmorph
  verify`: 3 generations of each run and its last, every merge, 3 episodes; the last
  generation replays from the last kept state before it, up to 100 generations).

Scoring (``--score``, ``--final``) writes with ``--antmorph`` (default: this Python's), so that
the frozen install that trained the runs also scores them; everything else only reads.

Prints ``RESULT`` lines (generations per run, population means) for the closing notes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import antmorph  # noqa: E402
from antmorph.env import CONTROL_TIMESTEP, REWARD_TERMS  # noqa: E402

SCORE_EVERY = 200
PROTOCOL = "quick"
FINAL_PROTOCOL = "paper"

PAPER = {  # Table 1 of Pedersen & Risi (GECCO 2021): orig. score, novel score (mean ± std of 5)
    "abcd": ((2528, 52), (2173, 126)),
    "evolve-merge": ((2516, 44), (2267, 186)),  # the 384-rule row
    "static": ((3513, 221), (2095, 442)),
}


def curve_numbers(curve) -> dict:
    """What ``progress.json`` says of a stored curve: its last and best population mean, its
    last max and its env steps in all (``paper_scale_rerun.py`` compares them)."""
    if not len(curve):
        return {"last_population_mean": None, "best_population_mean": None,
                "last_population_max": None, "env_steps": 0}  # fmt: skip
    return {
        "last_population_mean": _float(curve["fitness_mean"].iloc[-1]),
        "best_population_mean": _float(curve["fitness_mean"].max()),
        "last_population_max": _float(curve["fitness_max"].iloc[-1]),
        "env_steps": int(curve["env_steps"].sum()),
    }


def progress(db, runs) -> dict:
    out = {}
    for _, row in runs.iterrows():
        curve = db.generations(row["name"])
        end = row["ended_at"] if pd.notna(row["ended_at"]) else row["heartbeat_at"]
        out[row["name"]] = {
            "id": int(row["id"]),
            "state": row["state"],
            "preset": row["preset"],
            # numbered as the run's generations: a branch's count its parent's before it
            "generations_done": int(curve["generation"].iloc[-1]) + 1 if len(curve) else 0,
            "own_generations": int(len(curve)),
            "generations": int(row["generations"]),
            **curve_numbers(curve),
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
    first = db.generations(runs["name"].iloc[0]) if len(runs) else None
    if first is not None and len(first) > 1:  # env steps, as the medium study's curves count
        generation = first["generation"].to_numpy(dtype=float)
        steps = first["env_steps"].cumsum().to_numpy(dtype=float)  # after each generation
        per = steps[-1] / (generation[-1] + 1)  # beyond the stored ones: the average rate
        generation = np.concatenate([[-1e4, -1], generation, [generation[-1] + 1e4]])
        steps = np.concatenate([[-1e4 * per, 0], steps, [steps[-1] + 1e4 * per]])
        top = ax.secondary_xaxis("top", functions=(
            lambda g: np.interp(g, generation, steps / 1e6),
            lambda m: np.interp(m, steps / 1e6, generation),
        ))  # fmt: skip
        top.set_xlabel(f"million env steps ({runs['name'].iloc[0]})")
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


def scored_checkpoints(db, runs) -> list[tuple[str, int]]:
    """(run, generation) of each checkpoint a run keeps itself at a multiple of SCORE_EVERY:
    a branch's own, not the parent's it started from (Evolve & Merge's 599 is αABCD's)."""
    return [
        (name, generation)
        for name, run_id in zip(runs["name"], runs["id"], strict=True)
        for generation in sorted(db.store.kept_checkpoints(int(run_id)))
        if (generation + 1) % SCORE_EVERY == 0
    ]


def score_checkpoints(db, db_path: str, runs, writer: list[str]) -> dict:
    """Each kept checkpoint at a multiple of SCORE_EVERY scored by ``writer`` (the frozen
    install: it plays the missing episodes), then read back by this one, whose ``--json``
    has the newer fields (the body effect's p, the low quantile), adding nothing."""
    scored = {}
    for name, generation in scored_checkpoints(db, runs):
        asked = ["evaluate", name, "--generation", str(generation), "--protocol", PROTOCOL,
                 "--workers", "2", "--db", db_path]  # fmt: skip
        played = subprocess.run([*writer, *asked, "-q"], capture_output=True, text=True)
        read = subprocess.run([sys.executable, "-m", "antmorph", *asked, "--json"],
                              capture_output=True, text=True)  # fmt: skip
        if played.returncode != 0 or read.returncode != 0:
            said = (played.stderr or read.stderr).strip()
            print(f"evaluate {name} {generation}: {said}", file=sys.stderr)
            continue
        [summary] = json.loads(read.stdout)
        assert summary["added"] == 0, "the reading played episodes the writer had not"
        scored.setdefault(name, {})[str(generation)] = [summary]
    return scored


def drift(db, runs) -> dict:
    """Where each kept checkpoint's ES mean is: its norm, the root mean square of each rule
    column (A, B, C, D and the learning rate η for a Hebbian run), the largest magnitude, and
    how far it moved from the kept checkpoint before, and the cosine between that step and
    the mean it started from (> 0: outward, the coefficients growing; a direction at random
    gives about ±1/sqrt(dimensions))."""
    out: dict[str, list[dict]] = {}
    for name, run_id in zip(runs["name"], runs["id"], strict=True):
        before = None
        for generation in db.store.kept_checkpoints(int(run_id)):
            try:
                policy = db.policy(name, generation=generation)
            except antmorph.ConfigError:  # a live run's latest state: the next one replaced it
                continue
            theta = np.asarray(policy.params, dtype=float)
            row = {"generation": generation, "norm": float(np.linalg.norm(theta)),
                   "max_abs": float(np.abs(theta).max())}  # fmt: skip
            table = getattr(policy, "rule_table", None)
            if table is not None:
                row["rule_column_rms"] = np.sqrt((np.asarray(table) ** 2).mean(axis=0)).tolist()
            if before is not None and before.shape == theta.shape:
                step = theta - before
                row["step_from_previous"] = float(np.linalg.norm(step))
                # outward (> 0) or inward; a direction at random: about ±1/sqrt(dimensions)
                row["cos_previous_mean_step"] = float(
                    before @ step / (np.linalg.norm(before) * np.linalg.norm(step) or 1.0)
                )
            before = theta
            out.setdefault(name, []).append(row)
    return out


def within_episode(db, runs, steps: int = 1000, window: int = 200) -> dict:
    """One standard-body episode (evaluation seed 0, through the Gymnasium environment) of the
    ES mean of each kept checkpoint at a multiple of SCORE_EVERY: its return and length, how
    large the network's weights have grown (largest magnitude, root mean square) after each
    ``window`` steps, and the share of actions at the tanh's limit (|a| > 0.99) in each window.
    A Hebbian rule with its constant term D changes every weight by about η·D each step, so
    unnormalised weights (the Ant's, as in the code the paper built on) grow with time."""
    import gymnasium as gym

    out: dict[str, dict] = {}
    for name, generation in scored_checkpoints(db, runs):
        policy = db.policy(name, generation=generation)
        env = gym.make(antmorph.ENV_ID)
        obs, _ = env.reset(seed=0)
        policy.reset()
        total, rows, saturated = 0.0, [], []
        for t in range(1, steps + 1):
            action = np.asarray(policy.act(obs))
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            saturated.append(float(np.mean(np.abs(action) > 0.99)))
            if t % window == 0 or terminated or truncated:
                w = policy.weights
                rows.append({"step": t, "max_abs_weight": float(np.abs(w).max()),
                             "rms_weight": float(np.sqrt(np.mean(w**2))),
                             "saturated_actions": float(np.mean(saturated))})  # fmt: skip
                saturated = []
            if terminated or truncated:
                break
        env.close()
        out.setdefault(name, {})[str(generation)] = {
            "return": total,
            "steps": t,
            "windows": rows,
        }
    return out


def on_both_engines(db, runs, seeds: int = 10, steps: int = 1000) -> dict:
    """The ES mean of each kept checkpoint at a multiple of SCORE_EVERY played on the port and
    on pybullet's AntBulletEnv-v0 from the same replay seeds, with the same network code
    (benchmarks/parity_learning.py's episodes): mean fitness (the training reward on the
    standard body) and its reward terms, falls, mean |action|. Needs pybullet and gym 0.23.1
    (``antmorph[parity]``)."""
    from parity_learning import BulletEpisode, PortEpisode

    out: dict[str, dict] = {}
    for name, generation in scored_checkpoints(db, runs):
        policy = db.policy(name, generation=generation)
        params = np.asarray(policy.params)
        engines = {
            "port": PortEpisode(policy.spec, steps, policy.port_version),
            "pybullet": BulletEpisode(policy.spec, steps),
        }
        row = {}
        for engine, episode in engines.items():
            played = [episode.run(params, seed) for seed in range(seeds)]
            row[engine] = {
                "fitness_mean": float(np.mean([p.fitness for p in played])),
                "fitness": [float(p.fitness) for p in played],
                "falls": int(sum(p.fell for p in played)),
                "saturation": float(np.mean([p.saturation for p in played])),
                # what the fitness is made of: each reward term's episode sum, averaged
                "terms": dict(
                    zip(REWARD_TERMS, np.mean([p.terms for p in played], axis=0).tolist())
                ),
            }
        out.setdefault(name, {})[str(generation)] = row
    return out


MODEL_COLOURS = {"abcd": "tab:blue", "evolve-merge": "tab:orange", "static": "tab:green"}


def _model_of(row) -> str:
    """abcd, evolve-merge or static, from what decides it (a runs() row's config columns)."""
    config = {"model": row["config.model"], "merge_at": row["config.merge_at"]}
    return _paper_row(config) or "other"


def _cumulative_steps(db, names: dict[int, str], row: dict) -> tuple[np.ndarray, np.ndarray]:
    """(env steps after each generation, population mean) of a run (a runs() row), counted
    from its parent's generation 0: a branch's curve starts where its parent's stood when it
    left (``names``: run id → name, where the parent is looked up)."""
    curve = db.generations(row["name"])
    steps = curve["env_steps"].cumsum().to_numpy(dtype=float)
    parent = row["parent_run_id"]
    if parent is not None and pd.notna(parent) and int(parent) in names and len(curve):
        before = db.generations(names[int(parent)])
        start = int(curve["generation"].iloc[0])
        steps += float(before.loc[before["generation"] < start, "env_steps"].sum())
    return steps, curve["fitness_mean"].to_numpy(dtype=float)


def against_env_steps(db, runs, medium, out: Path) -> Path:
    """Population mean against env steps (log scale) for the paper-scale runs (thick) and the
    medium study's runs of the same models (thin; ``medium``: a database of them, trained
    again from the study's configs and seeds, as the module's docstring says),
    each model one colour (a medium Evolve & Merge run is its αABCD run until its first merge).
    The medium runs' episodes last 500 steps, so their fitness is that of half an episode of
    the paper's: the axes compare budgets, not scores."""
    fig, ax = plt.subplots(figsize=(10, 5), constrained_layout=True)
    sources = [(db, runs, 2.0, "-", "paper scale")]
    if medium is not None:
        sources.append((medium, medium.runs(), 1.0, "--", "medium"))
    for source, frame, width, style, tag in sources:
        frame = frame[~frame["external"].astype(bool)]
        names = dict(zip(frame["id"].astype(int), frame["name"]))
        for row in frame.to_dict("records"):
            steps, mean = _cumulative_steps(source, names, row)
            if not len(steps):
                continue
            model = _model_of(row)
            episode = int(row["config.episode_steps"])
            ax.plot(steps, mean, style, lw=width, color=MODEL_COLOURS.get(model, "grey"),
                    label=f"{row['name']} ({tag}: pop {int(row['config.popsize'])}, "
                          f"{episode:,}-step episodes)")  # fmt: skip
    ax.set_xscale("log")
    ax.set_xlabel("env steps since generation 0 (a branch: since its parent's)")
    ax.set_ylabel("population mean fitness (per training episode)")
    ax.set_title("The medium study's budget against the paper's: the same models, seed 0")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3, which="both")
    path = out / "env_steps.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


WINDOW = 25  # generations per window of the diagnostic's table


def diagnostic(db, diag, out: Path, writer: list[str], diag_path: str, score: bool) -> Path:
    """The diagnostic branch (``--diag-db``: a copy of the paper's database holding a branch of
    αABCD) beside the run it branched from: ``diag_checkpoints.json`` (its own kept checkpoints
    at multiples of SCORE_EVERY under ``quick``, scored with ``--score``), ``diag.json`` (both
    population means over windows of WINDOW generations from the branch point) and ``diag.png``
    (the two curves, the ES means' scores, and Adam's next step against σ from es_signal.py's
    ``signal.json`` and ``signal_diag.json`` where they are in ``out``)."""
    runs = diag.runs()
    branches = runs[runs["parent_run_id"].notna()]
    if len(branches) != 1:
        raise SystemExit(f"error: --diag-db holds {len(branches)} branches; it takes one")
    name = str(branches["name"].iloc[0])
    parent = str(runs.loc[int(branches["parent_run_id"].iloc[0]), "name"])
    scored = _scored_beside(diag, diag_path, branches, writer, out / "diag_checkpoints.json", score)
    branch = diag.generations(name)
    original = db.generations(parent)  # the paper's database: the parent as it finished
    first = int(branch["generation"].iloc[0])
    last = int(branch["generation"].iloc[-1])
    windows = [
        {"generations": list(span), parent: _window_mean(original, span),
         name: _window_mean(branch, span)}
        for span in _spans(first, last)
    ]  # fmt: skip
    (out / "diag.json").write_text(json.dumps({
        "branch": name, "parent": parent, "first": first, "last": last, "window": WINDOW,
        "windows": windows,
    }, indent=1) + "\n")  # fmt: skip
    signal = {**_json(out / "signal.json"), **_json(out / "signal_diag.json")}
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 7), sharex=True, height_ratios=(3, 1.3),
                                      constrained_layout=True)  # fmt: skip
    for key, curve, color, label in (
        (parent, original, "tab:blue", f"{parent} (learning rate × 0.9999 a generation)"),
        (name, branch, "tab:red", f"{name} (× 0.999, as σ)"),
    ):
        shown = curve[curve["generation"] >= first - 2 * WINDOW]
        g, mean = shown["generation"], shown["fitness_mean"]
        top.plot(g, mean, color=color, alpha=0.25, lw=0.7)
        top.plot(g, mean.rolling(WINDOW, center=True).mean(), color=color,
                 label=f"{label}: population mean ({WINDOW}-generation average)")  # fmt: skip
        points = sorted((int(k), v[0]["original"]) for k, v in scored.get(key, {}).items()
                        if int(k) >= first - 2 * WINDOW)  # fmt: skip
        if points:
            top.plot(*zip(*points), "o", color=color, markeredgecolor="black",
                     label=f"{key}: ES mean, standard body ({PROTOCOL})")  # fmt: skip
        adam = signal.get(key, {}).get("adam", [])
        steps = sorted((a["generation"], a["step_over_sigma"]) for a in adam
                       if a["generation"] >= first - 1)  # fmt: skip
        if steps:
            bottom.plot(*zip(*steps), "o-", color=color, ms=4)
    top.axvline(first - 0.5, color="gray", lw=0.8, ls=":")
    top.annotate(" branch point", (first, 0.95), xycoords=("data", "axes fraction"), fontsize=8)
    top.set_ylabel("training fitness (1,000-step episodes)")
    top.set_title("The diagnostic branch: αABCD after 600 generations, learning rate decaying as σ")
    top.legend(fontsize=8, loc="lower left")
    top.grid(alpha=0.3)
    bottom.set_ylabel("Adam's next step / σ")
    bottom.set_xlabel("generation")
    bottom.grid(alpha=0.3)
    path = out / "diag.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def other_protocol(diag, out: Path, writer: list[str], diag_path: str, score: bool):
    """αABCD trained under `hml` (a run of its own in the diagnostic's database, not a branch)
    beside `abcd-s0`, trained under `antbullet`: ``hml_checkpoints.json`` (its kept checkpoints
    at multiples of SCORE_EVERY under ``quick``, scored with ``--score``), ``hml.json`` (its
    population mean over windows of WINDOW generations, also in metres per training episode:
    its fitness is progress only, Δdistance / CONTROL_TIMESTEP summed; the scored checkpoints
    of both runs) and ``hml.png`` (the ES means' walk on the standard body and their novel
    score at each scored checkpoint, the same evaluation whatever the training, and its
    population's metres per training episode). None when the database holds no such run."""
    runs = diag.runs()
    hml = runs[runs["parent_run_id"].isna() & (runs["config.training_protocol"] == "hml")]
    if not len(hml):
        return None
    if len(hml) != 1:
        raise SystemExit(f"error: --diag-db holds {len(hml)} hml runs; it takes one")
    name = str(hml["name"].iloc[0])
    compared = "abcd-s0"
    scored = _scored_beside(diag, diag_path, hml, writer, out / "hml_checkpoints.json", score)
    curve = diag.generations(name)
    windows = []
    for span in _spans(0, int(curve["generation"].iloc[-1])) if len(curve) else ():
        mean = _window_mean(curve, span)
        windows.append({"generations": list(span), "population_mean": mean,
                        "metres_per_episode": mean * CONTROL_TIMESTEP})  # fmt: skip
    picked = ("original", "novel", "worst_novel", "walked_m_per_1000_steps")
    both = {
        key: {g: {k: rows[0][k] for k in picked} for g, rows in scored.get(key, {}).items()}
        for key in (compared, name)
    }
    (out / "hml.json").write_text(json.dumps({
        "run": name, "compared_with": compared, "window": WINDOW, "windows": windows,
        "scored": both,
    }, indent=1) + "\n")  # fmt: skip
    fig, (walk, novel, trained) = plt.subplots(3, 1, figsize=(9, 8), sharex=True,
                                               constrained_layout=True)  # fmt: skip
    for key, color, label in ((compared, "tab:blue", "antbullet"), (name, "tab:green", "hml")):
        points = sorted((int(g), v) for g, v in both[key].items())
        if points:
            g = [p[0] for p in points]
            walk.plot(g, [p[1]["walked_m_per_1000_steps"] for p in points], "o-", color=color,
                      label=f"{key} (trained under {label})")  # fmt: skip
            novel.plot(g, [p[1]["novel"] for p in points], "o-", color=color, label=key)
    walk.axhline(4.0, color="gray", lw=0.8, ls=":")
    walk.annotate(" walks (4 m)", (0.0, 4.0), xycoords=("axes fraction", "data"), fontsize=8)
    walk.set_ylabel("ES mean: m per 1,000 steps\n(standard body)")
    walk.set_title(f"αABCD under the two training episodes: the ES means under {PROTOCOL}")
    walk.legend(fontsize=8, loc="upper right")
    novel.set_ylabel("ES mean: novel score\n(30 bodies, by distance)")
    if len(curve):
        metres = curve["fitness_mean"] * CONTROL_TIMESTEP
        trained.plot(curve["generation"], metres, color="tab:green", alpha=0.25, lw=0.7)
        trained.plot(curve["generation"], metres.rolling(WINDOW, center=True).mean(),
                     color="tab:green", label=f"{name}: population mean ({WINDOW}-generation "
                     "average)")  # fmt: skip
        trained.legend(fontsize=8, loc="lower right")
    trained.set_ylabel("metres per training\nepisode (hml)")
    trained.set_xlabel("generation (population 500, 1,000-step training episodes)")
    for ax in (walk, novel, trained):
        ax.grid(alpha=0.3)
    path = out / "hml.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _spans(first: int, last: int) -> list[tuple[int, int]]:
    """The whole windows of WINDOW generations from ``first`` up to ``last``."""
    return [(at, at + WINDOW - 1) for at in range(first, last + 2 - WINDOW, WINDOW)]


def _window_mean(curve, span: tuple[int, int]) -> float:
    """A stored curve's population mean averaged over the generations of ``span``."""
    return float(curve.loc[curve["generation"].between(*span), "fitness_mean"].mean())


def _scored_beside(diag, diag_path: str, runs, writer: list[str], kept: Path, score: bool) -> dict:
    """The diagnostic database's ``runs`` scored into ``kept`` (with ``score``; else as kept
    last time), together with the paper's runs' ``checkpoints.json`` beside it in ``out``."""
    if score:
        kept.write_text(json.dumps(score_checkpoints(diag, diag_path, runs, writer), indent=1)
                        + "\n")  # fmt: skip
    return {**_json(kept.parent / "checkpoints.json"), **_json(kept)}


def _json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def final(db_path: str, runs, writer: list[str], out: Path, protocol: str) -> list[str]:
    """The end of the experiment, for the runs that have finished; the RESULT lines it adds."""
    finished = [r.name for r in runs.itertuples() if r.state == "FINISHED"]
    if not finished:
        return ["RESULT final=none_finished"]

    def command(*args: str, tool: list[str] | None = None, check: bool = True):
        line = [*(tool or [sys.executable, "-m", "antmorph"]), *args, "--db", db_path]
        print(" ".join(line), file=sys.stderr, flush=True)
        wide = os.environ | {"COLUMNS": "160"}  # Table 1 as text, not cut to 80 columns
        done = subprocess.run(line, capture_output=True, text=True, env=wide)
        if check and done.returncode != 0:
            raise SystemExit(f"failed: {' '.join(line)}\n{done.stderr}")
        return done

    for name in finished:
        command("evaluate", name, "--protocol", protocol, "--workers", "2", "-q", tool=writer)
    command("evaluate", "--baseline", "zero,random", "--protocol", protocol, "-q")
    (out / "table1.txt").write_text(command("report", "--protocol", protocol).stdout)
    report = json.loads(command("report", "--protocol", protocol, "--json").stdout)
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    # into report/: the report's own training_curves.png must not overwrite curves()'s
    command("report", "--protocol", protocol, "--plots", str(out / "report"))
    checked = command("db", "check", check=False)
    (out / "db_check.txt").write_text(checked.stdout + checked.stderr)
    verified = command("verify", *finished, "--episodes", "3", "--workers", "2", "--json", "-q",
                       check=False)  # fmt: skip
    (out / "verify.json").write_text(verified.stdout)
    lines = ["| model | runs | original score | novel score | worst novel body | paper: original, "
             "novel (mean ± std of 5) |", "|---|---|---|---|---|---|"]  # fmt: skip
    results = []
    for row in report["rows"]:
        paper = PAPER.get(_paper_row(row.get("config") or {}))
        told = (
            ""
            if paper is None
            else f"{paper[0][0]:,} ± {paper[0][1]}, {paper[1][0]:,} ± {paper[1][1]}"
        )
        cells = [_mean(row, "original"), _mean(row, "novel"), _mean(row, "worst_novel")]
        lines.append(
            f"| {row['label']} | {len(row['runs'])} | " + " | ".join(cells) + f" | {told} |"
        )
        results.append(
            f"RESULT final-{row['label'].replace(' ', '_')} "
            + " ".join(
                f"{k}={c.replace(',', '')}"
                for k, c in zip(("original", "novel", "worst_novel"), cells)
            )
        )
    (out / "final.md").write_text("\n".join(lines) + "\n")
    return [*results, f"RESULT db_check_rc={checked.returncode} verify_rc={verified.returncode}"]


def _paper_row(config: dict) -> str:
    """Which of the paper's rows a report row is: by what decides it, not by its label."""
    if "model" not in config:  # an external model: a baseline
        return ""
    if config["model"] == "static":
        return "static"
    return "evolve-merge" if config.get("merge_at") else "abcd"


def _mean(row: dict, metric: str) -> str:
    value = row.get(metric, {})
    value = value.get("mean") if isinstance(value, dict) else value
    return "n/a" if value is None else f"{value:,.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--score", action="store_true")
    parser.add_argument("--final", action="store_true")
    parser.add_argument("--final-protocol", default=FINAL_PROTOCOL, help="(a smaller one to try)")
    parser.add_argument("--antmorph", default=None, help="the antmorph that scores (writes)")
    parser.add_argument("--engines", action="store_true", help="replay on pybullet too")
    parser.add_argument("--medium-db", default=None, help="the medium runs, for env_steps.png")
    parser.add_argument("--diag-db", default=None, help="the diagnostic branch's database")
    args = parser.parse_args()
    writer = [args.antmorph] if args.antmorph else [sys.executable, "-m", "antmorph"]
    args.out.mkdir(parents=True, exist_ok=True)
    db = antmorph.open(args.db)
    runs = db.runs()
    runs = runs[~runs["external"].astype(bool)]  # the baselines --final scores are no training
    state = progress(db, runs)
    (args.out / "progress.json").write_text(json.dumps(state, indent=1) + "\n")
    (args.out / "drift.json").write_text(json.dumps(drift(db, runs), indent=1) + "\n")
    dynamics = within_episode(db, runs)
    (args.out / "episode_dynamics.json").write_text(json.dumps(dynamics, indent=1) + "\n")
    if args.engines:
        both = on_both_engines(db, runs)
        (args.out / "engines.json").write_text(json.dumps(both, indent=1) + "\n")
    kept = args.out / "checkpoints.json"
    if args.score:
        kept.write_text(json.dumps(score_checkpoints(db, args.db, runs, writer), indent=1) + "\n")
    curves(db, runs, args.out, _json(kept))
    if args.medium_db:
        against_env_steps(db, runs, antmorph.open(args.medium_db), args.out)
    if args.diag_db:
        with antmorph.open(args.diag_db) as diag:
            diagnostic(db, diag, args.out, writer, args.diag_db, args.score)
            other_protocol(diag, args.out, writer, args.diag_db, args.score)
    if args.final:
        db.close()
        for line in final(args.db, runs, writer, args.out, args.final_protocol):
            print(line)
    for name, run in state.items():
        print(
            f"RESULT {name} generations={run['generations_done']}/{run['generations']} "
            f"own={run['own_generations']} "
            f"population_mean={run['last_population_mean']} best={run['best_population_mean']} "
            f"hours_since_start={run['hours_since_start']} training_hours={run['training_hours']}"
        )


if __name__ == "__main__":
    main()
