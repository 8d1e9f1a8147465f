"""The static network and Evolve & Merge trained under both training protocols, side by side.

Regenerates the comparison in docs/training.md: four runs at one reduced scale (same seed, same
OpenES), their learning curves, and what the final ES mean does on the standard body.

    nice -n 10 python benchmarks/protocol_comparison.py --db /tmp/protocols.db --out docs/training

Runs are named ``<model>-<protocol>``; a run already in the database is resumed if it stopped
and skipped if it finished, so the script can be stopped and started again. Outputs: ``--out``/
``comparison.md`` (the table) and ``curves.png`` (the learning curves).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from antmorph.env import CONTROL_TIMESTEP
from antmorph.env.morphology import standard
from antmorph.evolution import loop
from antmorph.evolution.checkpoints import genome, network_at
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import Episode
from antmorph.evolution.evaluation import episode_seed
from antmorph.evolution.presets import PAPER_MERGES, get_preset
from antmorph.evolution.protocols import PROTOCOLS, TrainingProtocol
from antmorph.exec import PoolExecutor
from antmorph.store import RunStatus, RunStore

PAPER_GENERATIONS = 1600
PAPER_MERGES_KEPT = 2
"""Evolve & Merge keeps the paper's first two merges, at the same fractions of the run (600/1600
and 800/1600): 1,536 → 768 → 384 rules, the paper's final count."""

SMALL_RULES = 1536
"""Evolve & Merge starts from 1,536 randomly assigned rules (the demo's), not 12,288: a
population of tens cannot search 61,440 parameters."""

EVALUATION_STEPS = 1000
"""The measure of the final mean: the paper's 1,000-step episode (gym's TimeLimit)."""

WALKING_METRES = 1.0
"""What counts as walking: at least 1 m in +x in 1,000 steps without falling (standing still
drifts centimetres)."""


def models(popsize: int, generations: int, episode_steps: int) -> dict[str, RunConfig]:
    scale = dict(popsize=popsize, generations=generations, episode_steps=episode_steps)
    merges = tuple(
        round(generations * g / PAPER_GENERATIONS) for g in PAPER_MERGES[:PAPER_MERGES_KEPT]
    )
    return {
        "static": get_preset("static").replace(**scale),
        "evolve-merge": get_preset("evolve-merge").replace(
            n_rules=SMALL_RULES, merge_at=merges, **scale
        ),
    }


def train(store: RunStore, name: str, config: RunConfig, seed: int, pool: PoolExecutor) -> int:
    """Run (or resume, or find finished) the run called ``name``."""
    existing = {summary.run.name: summary.run for summary in store.list_runs()}
    listener = _progress(name)
    if name not in existing:
        return loop.start(store, config, seed, pool, name=name, listener=listener)
    run = existing[name]
    if run.status != RunStatus.FINISHED:
        loop.resume(store, run.id, pool, listener=listener, force=True)
    return run.id


def _progress(name: str):
    def report(r: loop.GenerationReport) -> None:
        merged = f"  merged to {r.merged_to}" if r.merged_to else ""
        print(
            f"{name:24s} {r.generation + 1:3d}/{r.total}  mean {r.fitness_mean:8.1f}  "
            f"max {r.fitness_max:8.1f}  {r.env_steps / r.wall_time_s:6.0f} steps/s{merged}",
            flush=True,
        )

    return report


def measure(store: RunStore, run_id: int, episodes: int) -> dict:
    """The final ES mean on the standard body, training=False, evaluation seeds.

    Two readings of each 1,000-step episode: the paper's evaluation (it ends at the first fall)
    and the same start with falls ignored (how far the ant gets, upright or not).
    """
    run = store.get_run(run_id)
    config = RunConfig.from_dict(run.config)
    checkpoint = store.latest_checkpoint(run_id)
    spec = network_at(config, run.seed, checkpoint)
    mean = genome(checkpoint.state)
    body = standard()
    never_falls = TrainingProtocol("falls-ignored", "distance", fall_grace_steps=EVALUATION_STEPS)
    readings: dict[str, list] = {key: [] for key in ("eval_m", "eval_steps", "free_m", "free_z")}
    for kind, protocol in (("eval", PROTOCOLS["antbullet"]), ("free", never_falls)):
        runner = Episode(spec, body, "distance", EVALUATION_STEPS, protocol)
        for e in range(episodes):
            heights: list[float] = []

            def record_height(loop, _totals, heights=heights) -> None:
                heights.append(loop.physics.torso_position()[2])

            outcome = runner.run(
                mean, episode_seed(run.seed, body, e), training=False, on_step=record_height
            )
            readings[f"{kind}_m"].append(outcome.fitness * CONTROL_TIMESTEP)
            if kind == "eval":
                readings["eval_steps"].append(outcome.steps)
            else:
                readings["free_z"].append(float(np.median(heights[100:])))
    curves = store.generations(run_id)
    return {
        "config": config,
        "curves": curves,
        "merges": [event.generation for event in store.merge_events(run_id)],
        "wall_min": float(curves.wall_time_s.sum()) / 60,
        **{key: np.array(values) for key, values in readings.items()},
    }


def table(results: dict[tuple[str, str], dict], episodes: int) -> str:
    lines = [
        "| model | protocol | fitness mean, first → last 5 gens | distance, paper evaluation "
        "(m) | episodes that fall | distance, falls ignored (m) | torso height (m) | walks? |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (model, protocol), r in results.items():
        means = r["curves"].fitness_mean
        upright = np.all(r["eval_steps"] == EVALUATION_STEPS)
        walks = bool(np.mean(r["eval_m"]) >= WALKING_METRES and upright)
        lines.append(
            f"| {model} | {protocol} | {means[:5].mean():.1f} → {means[-5:].mean():.1f} "
            f"| {r['eval_m'].mean():.2f} ± {r['eval_m'].std():.2f} "
            f"| {np.sum(r['eval_steps'] < EVALUATION_STEPS)} of {episodes} "
            f"| {r['free_m'].mean():.2f} ± {r['free_m'].std():.2f} "
            f"| {np.median(r['free_z']):.2f} | {'yes' if walks else 'no'} |"
        )
    config = next(iter(results.values()))["config"]
    lines += [
        "",
        f"Population {config.es.popsize}, {config.generations} generations, "
        f"{config.episode_steps}-step training episodes, seed 0; distances: {episodes} "
        f"episodes of {EVALUATION_STEPS} steps of the final ES mean on the standard body "
        f"(evaluation seeds, no input noise), mean ± std; torso height: median after step 100 "
        f"with falls ignored. Walks: ≥ {WALKING_METRES:g} m without falling.",
    ]
    return "\n".join(lines) + "\n"


def plot(results: dict[tuple[str, str], dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    protocols = sorted({p for _, p in results}, key=list(PROTOCOLS).index)
    figure, axes = plt.subplots(1, len(protocols), figsize=(10, 3.6), dpi=90)
    for axis, protocol in zip(np.atleast_1d(axes), protocols):
        for (model, p), r in results.items():
            if p != protocol:
                continue
            curves = r["curves"]
            (line,) = axis.plot(curves.generation + 1, curves.fitness_mean, label=f"{model} mean")
            axis.plot(
                curves.generation + 1,
                curves.fitness_max,
                ls=":",
                color=line.get_color(),
                label=f"{model} max",
            )
            for generation in r["merges"]:
                axis.axvline(generation + 1, color=line.get_color(), lw=0.6, ls="--")
        unit = "AntBullet reward" if PROTOCOLS[protocol].task == "walk" else "progress"
        axis.set(title=f"trained under {protocol}", xlabel="generation", ylabel=f"fitness ({unit})")
        axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", default="/tmp/protocols.db")
    parser.add_argument("--out", type=Path, default=Path("docs/training"))
    parser.add_argument("--popsize", type=int, default=32)
    parser.add_argument("--generations", type=int, default=50)
    parser.add_argument("--episode-steps", type=int, default=400)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=5, help="measuring episodes per run")
    args = parser.parse_args()
    started = time.perf_counter()
    results = {}
    with RunStore(args.db) as store, PoolExecutor(workers=args.workers) as pool:
        for model, config in models(args.popsize, args.generations, args.episode_steps).items():
            for protocol in PROTOCOLS:
                name = f"{model}-{protocol}"
                run_id = train(
                    store, name, config.replace(training_protocol=protocol), args.seed, pool
                )
                results[(model, protocol)] = measure(store, run_id, args.episodes)
    args.out.mkdir(parents=True, exist_ok=True)
    text = table(results, args.episodes)
    (args.out / "comparison.md").write_text(text)
    plot(results, args.out / "curves.png")
    print(text)
    walked = {f"{m}_{p}_m": round(float(r["eval_m"].mean()), 3) for (m, p), r in results.items()}
    wall = {f"{m}_{p}_wall_min": round(r["wall_min"], 1) for (m, p), r in results.items()}
    fields = {**walked, **wall, "total_min": round((time.perf_counter() - started) / 60, 1)}
    print("RESULT " + " ".join(f"{k}={v}" for k, v in fields.items()))


if __name__ == "__main__":
    main()
