"""How much of an OpenES step is signal: stored generations played again from fresh episode seeds.

    python benchmarks/es_signal.py --db RUNS.db --run abcd-s0 [--every 200] [--engines]
        [--pybullet-pairs 50] [--workers 2] [--out signal.json]

The ES moves its mean along ``Σ_k ε_k (z_k − z_{k+pop/2})``, where ``z`` are the centred ranks
of one episode per candidate, each from its own seed (its initial joint angles and weights).
Where episodes of the same network differ more than mirrored candidates ``θ ± σε_k`` do, that
sum is mostly the episodes' luck and the step a random one. This measures how much, on the
generations a run actually trained: for each kept checkpoint G at a multiple of ``--every``
(the ES state after generation G) it rebuilds generation G+1's population bit for bit
(``es.candidate``), checks the first candidates against the fitness the run stored for them
(``replayed``: played with training's own episode seeds, they must give the stored values), and
plays the whole population again from fresh seeds (candidate i from
``derive_seed(seed, EPISODE, G+1, pop + i)``, indices training never draws). Per generation:

- ``pair_signal``: the correlation, over the pop/2 mirrored pairs, of the stored and the
  replayed differences ``f(θ+σε_k) − f(θ−σε_k)``: the share of their variance that belongs to
  the landscape (1: the episodes agree; 0: the step is the episodes' noise);
- ``pair_signal_ranks``: the same of the centred ranks' differences, the weights the ES gives
  its pairs (robust to a fall's outsized difference);
- ``gradient_cosine``: the cosine between the two ES gradients (``OpenES.gradient``, what
  ``OpenES.tell`` steps along): how far two draws of the same step agree;
- ``outward``: the cosine between the stored gradient and the mean (> 0: the step makes the
  coefficients larger; a direction at random: about ±1/√n);
- the population's mean, spread and falls (episodes ended before their last step), both draws.

With ``--engines`` (pybullet and gym 0.23.1: ``antmorph[parity]``; run from benchmarks/) the
first ``--pybullet-pairs`` pairs are played on pybullet's AntBulletEnv-v0 too, from the
training seeds and the fresh ones, with benchmarks/parity_learning.py's episodes, and the port's
numbers over the same pairs stand beside them: whether the same networks are as noisy there
(``--engines-at``: only at some of the generations). With ``--sigma S`` the same means and
noise rows are played at σ = S instead of the run's (both draws, the first from training's
seeds): whether wider perturbations would have stood out of the episodes' noise. With
``--paired-seeds`` both candidates of each mirrored pair play from one episode seed (common
random numbers: the pair's difference no longer holds two starts' luck), in both draws.

Also, from each kept checkpoint's optimizer state alone (:func:`adam`; ``--no-episodes``: only
that): how much of Adam's momentum is steady direction rather than noise, and whether its next
step points outward.

Reads the database only (``antmorph.open``); prints one ``RESULT`` line per generation.
``--out`` adds to the file it names: other runs and generations it holds stay.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

import antmorph
from antmorph.env.morphology import standard
from antmorph.evolution import seeding
from antmorph.evolution.checkpoints import decode_state, network_at
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import EpisodeProblem
from antmorph.evolution.es import candidate, centered_ranks
from antmorph.evolution.loop import es_of
from antmorph.evolution.protocols import get_protocol
from antmorph.evolution.seeding import Purpose

CHECKED = 8  # candidates replayed with training's own seeds, to check the replay

# What the forked workers play: set before each pool starts (fork copies it; the 61,440-value
# mean never travels per job).
_SETUP: dict = {}
_EPISODES: dict = {}


def _play(job: tuple[str, int, int]) -> tuple[float, bool]:
    """(fitness, fell) of candidate ``index`` on ``engine`` from episode seed ``episode_seed``."""
    engine, index, episode_seed = job
    s = _SETUP
    if engine not in _EPISODES:
        if engine == "pybullet":
            from parity_learning import BulletEpisode

            _EPISODES[engine] = BulletEpisode(s["spec"], s["steps"])
        else:
            problem = EpisodeProblem.of_protocol(
                get_protocol(s["protocol"]), s["spec"], standard(), s["steps"], s["port_version"]
            )
            _EPISODES[engine] = problem.build()
    params = candidate(s["mean"], s["sigma"], s["seed"], s["generation"], index, s["popsize"])
    if engine == "pybullet":
        played = _EPISODES[engine].run(params, episode_seed)
        return float(played.fitness), bool(played.fell)
    outcome = _EPISODES[engine](params, episode_seed)
    return float(outcome.fitness), int(outcome.steps) < s["steps"]


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    norm = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(a @ b / norm) if norm else 0.0


def _pairs(fitness: np.ndarray) -> np.ndarray:
    half = fitness.size // 2
    return fitness[:half] - fitness[half:]


def _ranks(fitness: np.ndarray) -> np.ndarray:
    """The centred ranks OpenES weighs its pairs by (a fall is one rank down, not −1,000)."""
    return centered_ranks(fitness)[0].astype(float)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else 0.0


class StoredRun(NamedTuple):
    """What every measurement reads of one run, read once: its row, its config, its curve (with
    each generation's fitness vector) and its kept checkpoints."""

    info: Any
    config: RunConfig
    curve: Any  # pandas.DataFrame: Client.generations
    kept: dict  # generation -> Checkpoint
    sigmas: dict  # generation -> σ it was trained with, a branch's parents' generations too


def stored_run(db, name: str) -> StoredRun:
    info = db.store.get_run(name)
    config = RunConfig.from_dict(info.config)
    curve = db.generations(name)
    sigmas: dict[int, float] = {}
    # a branch continues its parent's optimizer state (Adam's t counts the parent's updates),
    # so the σ schedule its state remembers begins in the parent's curve, or the parent's parent's
    for ancestor in _lineage(db, info):
        held = curve if ancestor.id == info.id else db.generations(ancestor.name)
        for g, sigma in zip(held["generation"].astype(int), held["sigma"].astype(float)):
            sigmas.setdefault(int(g), float(sigma))
    return StoredRun(info, config, curve, db.store.kept_checkpoints(info.id), sigmas)


def _lineage(db, info) -> list:
    """The run, then its parent, its parent's parent …: the nearest's generation first."""
    chain = [info]
    while chain[-1].parent_run_id is not None:
        chain.append(db.store.get_run(chain[-1].parent_run_id))
    return chain


def noise_ratio(sigmas: np.ndarray, beta1: float, beta2: float) -> float:
    """The root mean square Adam's m/√v would have if every gradient it was given had been
    noise, independent from step to step, of a size ∝ 1/σ (the ES gradient's ``1/(pop·σ)``),
    after one update per σ in ``sigmas`` from m = v = 0: √(E m² / E v). With a constant σ it
    tends to √((1−β1)/(1+β1)) = 0.071 (estool's β1 = 0.99); fewer updates (m, v still biased
    towards 0) and a decaying σ (v remembers the smaller gradients of a wider σ) raise it."""
    scale = 1.0 / np.asarray(sigmas, dtype=float) ** 2  # each gradient's variance, up to a factor
    age = np.arange(scale.size)[::-1]  # updates since each one
    m2 = np.sum((1 - beta1) ** 2 * beta1 ** (2 * age) * scale)
    v = np.sum((1 - beta2) * beta2**age * scale)
    return float(np.sqrt(m2 / v))


def adam(run: StoredRun) -> list[dict]:
    """Where the optimizer's own state says each kept checkpoint is going: no episodes.

    ``adam_ratio_rms``: the root mean square of Adam's m/√v over the parameters, beside
    ``noise_ratio``, what it would be for gradients of pure noise with the run's σ schedule
    (:func:`noise_ratio`), and 1 for a steady gradient. ``step_outward``: the cosine between the
    next Adam step and the mean (> 0: it makes the coefficients larger). Momentum carries the
    recent steps on, and the mean holds them, so even steps of noise alone point outward this
    way; compare ``outward`` of :func:`measure`, the gradient's own direction.
    ``step_over_sigma``: the next step's size per parameter (root mean square) in units of σ,
    the radius the ES samples its gradient in; ``moved_over_sigma``: the same of the distance
    the mean went since the kept checkpoint before (``moved_over_generations`` earlier)."""
    from antmorph.evolution.es import OpenES

    sigma_of = run.sigmas
    rows = []
    before = None
    for generation, kept in sorted(run.kept.items()):
        state = decode_state(kept.state)
        if not hasattr(state, "m") or state.t == 0:
            continue
        # how far the mean goes against how far it looks: the next step and the distance since
        # the kept checkpoint before (per parameter, root mean square), in units of σ
        scale = (
            state.learning_rate * np.sqrt(1 - OpenES.beta2**state.t) / (1 - OpenES.beta1**state.t)
        )
        moved = None
        if before is not None and before[1].shape == state.mean.shape:
            moved = float(np.sqrt(np.mean((state.mean - before[1]) ** 2)) / state.sigma)
            moved_over = generation - before[0]
        before = (generation, state.mean)
        # the σ of each update since Adam last started (a merge restarts it: t counts since then)
        since = range(generation - state.t + 1, generation + 1)
        told = [sigma_of[g] for g in since if g in sigma_of]
        ratio = state.m / (np.sqrt(state.v) + OpenES.epsilon)
        ratio_rms = float(np.sqrt(np.mean(ratio**2)))
        rows.append({
            "generation": generation,
            "adam_updates": state.t,
            "adam_ratio_rms": ratio_rms,
            "noise_ratio": noise_ratio(np.array(told), OpenES.beta1, OpenES.beta2),
            "step_outward": _cos(-ratio, state.mean),
            "step_over_sigma": float(scale * ratio_rms / state.sigma),
            "moved_over_sigma": moved,
            "moved_over_generations": None if moved is None else moved_over,
            "sigma": state.sigma,
            "learning_rate": state.learning_rate,
        })  # fmt: skip
    return rows


def measure(
    run: StoredRun,
    checkpoint: int,
    workers: int,
    engines: bool,
    pybullet_pairs: int,
    sigma: float | None = None,
    paired: bool = False,
) -> dict:
    """The numbers of one generation: the one after kept checkpoint ``checkpoint``. With
    ``sigma``, the same mean and noise rows at another σ: both draws are played then (the stored
    fitness belongs to the run's σ), the first from training's seeds. With ``paired``, both
    candidates of a mirrored pair play from one seed (pair k from candidate k's), in both draws:
    common random numbers, which training does not use."""
    info, config, curve = run.info, run.config, run.curve
    kept = run.kept[checkpoint]
    state = decode_state(kept.state)
    if sigma is not None:
        state = replace(state, sigma=sigma)
    generation = checkpoint + 1
    stored = np.asarray(curve.loc[curve["generation"] == generation, "fitness"].iloc[0], float)
    popsize = stored.size
    _SETUP.clear()
    _EPISODES.clear()
    _SETUP.update(
        spec=network_at(config, info.seed, kept), mean=state.mean, sigma=state.sigma,
        seed=info.seed, generation=generation, popsize=popsize, steps=config.episode_steps,
        protocol=config.training_protocol, port_version=config.port_version,
    )  # fmt: skip
    fresh = [seeding.derive_seed(info.seed, Purpose.EPISODE, generation, popsize + i)
             for i in range(popsize)]  # fmt: skip
    own = [seeding.derive_seed(info.seed, Purpose.EPISODE, generation, i) for i in range(popsize)]
    half = popsize // 2
    if paired:
        own = [own[i % half] for i in range(popsize)]
        fresh = [fresh[i % half] for i in range(popsize)]
    subset = [*range(min(pybullet_pairs, half)), *range(half, half + min(pybullet_pairs, half))]
    trained = sigma is None and not paired  # the stored fitness is this draw's
    first = CHECKED if trained else popsize  # training's seeds: a check, or all
    jobs = [("port", i, own[i]) for i in range(first)]
    jobs += [("port", i, fresh[i]) for i in range(popsize)]
    if engines:
        jobs += [("pybullet", i, seed) for i in subset for seed in (own[i], fresh[i])]
    with mp.get_context("fork").Pool(workers) as pool:
        played = pool.map(_play, jobs, chunksize=2)
    replayed = np.array([f for f, _ in played[:first]])
    if not trained:
        stored = replayed
    again = np.array([f for f, _ in played[first : first + popsize]])
    fell_again = sum(fell for _, fell in played[first : first + popsize])
    es = es_of(config, info.seed)  # the run's own OpenES: its gradient as tell forms it
    g_stored, g_again = es.gradient(state, stored)[0], es.gradient(state, again)[0]
    row = {
        "generation": generation,
        "sigma": state.sigma,
        "sigma_as_trained": sigma is None,
        "paired_seeds": paired,
        "popsize": popsize,
        "replayed": trained and bool(np.array_equal(replayed, stored[:CHECKED])),
        "population_mean": [float(stored.mean()), float(again.mean())],
        "population_std": [float(stored.std()), float(again.std())],
        "falls_again": int(fell_again),
        "pair_signal": _corr(_pairs(stored), _pairs(again)),
        "pair_signal_ranks": _corr(_pairs(_ranks(stored)), _pairs(_ranks(again))),
        "gradient_cosine": _cos(g_stored, g_again),
        "outward": _cos(g_stored, state.mean),
        "outward_again": _cos(g_again, state.mean),
        "random_direction": 1.0 / float(np.sqrt(state.mean.size)),
    }
    if engines:
        bullet = played[first + popsize :]
        own_b = np.array([f for f, _ in bullet[0::2]])
        fresh_b = np.array([f for f, _ in bullet[1::2]])
        sub = np.array(subset)  # its pairs at (k, k + n), as _pairs takes them
        row["pybullet"] = {
            "pairs": len(subset) // 2,
            "pair_signal": _corr(_pairs(own_b), _pairs(fresh_b)),
            "pair_signal_ranks": _corr(_pairs(_ranks(own_b)), _pairs(_ranks(fresh_b))),
            "population_mean": [float(own_b.mean()), float(fresh_b.mean())],
            "falls": int(sum(fell for _, fell in bullet)),
            "port_pair_signal_same_pairs": _corr(_pairs(stored[sub]), _pairs(again[sub])),
            "port_pair_signal_ranks_same_pairs": _corr(
                _pairs(_ranks(stored[sub])), _pairs(_ranks(again[sub]))
            ),
            "port_population_mean_same_pairs": float(stored[sub].mean()),
        }
    return row


def plot(measured: dict, path: Path) -> None:
    """Each run's pair signal (centred ranks) against generation, ±2 standard errors of a
    correlation of that many pairs about 0 (1/√(pairs − 3)), the gradient cosine, pybullet's
    pair signal where measured, and the population mean on a second axis; below, Adam's next
    step in units of σ at each kept checkpoint, with σ and the learning rate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, below) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True, constrained_layout=True,
                                    height_ratios=(3, 2))  # fmt: skip
    right = ax.twinx()
    for name, held in measured.items():
        rows = held["generations"]
        if not rows:
            continue
        g = np.array([r["generation"] for r in rows])
        signal = np.array([r["pair_signal_ranks"] for r in rows])
        band = 2.0 / np.sqrt(np.array([r["popsize"] // 2 for r in rows]) - 3.0)
        ax.fill_between(g, -band, band, color="grey", alpha=0.15, lw=0)
        ax.plot(g, signal, "o-", color="tab:blue", label=f"{name}: pair signal, port")
        ax.plot(g, [r["gradient_cosine"] for r in rows], "s--", color="tab:blue", alpha=0.6,
                label=f"{name}: gradient cosine, port")  # fmt: skip
        bullet = [(r["generation"], r["pybullet"]) for r in rows if "pybullet" in r]
        if bullet:
            at = [b[0] for b in bullet]
            ax.errorbar(at, [b[1]["pair_signal_ranks"] for b in bullet],
                        yerr=[2.0 / np.sqrt(b[1]["pairs"] - 3.0) for b in bullet], fmt="D",
                        color="tab:red", capsize=3, label="pybullet")  # fmt: skip
            ax.plot(at, [b[1]["port_pair_signal_ranks_same_pairs"] for b in bullet], "x",
                    color="tab:blue", ms=9, label="port, the same pairs")  # fmt: skip
        right.plot(g, [r["population_mean"][0] for r in rows], ":", color="black", alpha=0.6,
                   label=f"{name}: population mean")  # fmt: skip
        moves = [r for r in held.get("adam", []) if r.get("step_over_sigma") is not None]
        if moves:
            below.plot([r["generation"] for r in moves], [r["step_over_sigma"] for r in moves],
                       "o-", color="tab:purple", label=f"{name}: Adam's next step / σ")  # fmt: skip
            below.plot([r["generation"] for r in moves], [r["sigma"] for r in moves], ":",
                       color="tab:green", label="σ")  # fmt: skip
            below.plot([r["generation"] for r in moves], [r["learning_rate"] for r in moves],
                       "--", color="tab:olive", label="learning rate")  # fmt: skip
    below.set_xlabel("generation")
    below.set_ylabel("step / σ (per parameter, rms); σ; lr")
    below.set_title("How far each step goes, against how far the ES looks (σ)", fontsize=10)
    below.legend(fontsize=8)
    below.grid(alpha=0.3)
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_ylabel("correlation between two draws of episodes")
    right.set_ylabel("population mean fitness (stored)")
    ax.set_title("How much of each ES step is signal (grey: ±2 s.e. about 0)")
    lines = ax.get_legend_handles_labels()
    more = right.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True)
    parser.add_argument("--run", required=True)
    parser.add_argument("--every", type=int, default=200)
    parser.add_argument("--checkpoints", default=None, help="kept generations, comma-separated")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--engines", action="store_true", help="the same pairs on pybullet too")
    parser.add_argument("--engines-at", default=None, help="only at these kept generations")
    parser.add_argument("--sigma", type=float, default=None, help="replay at this σ instead")
    parser.add_argument("--paired-seeds", action="store_true", help="one seed per mirrored pair")
    parser.add_argument("--pybullet-pairs", type=int, default=50)
    parser.add_argument("--no-episodes", action="store_true", help="only the optimizer's state")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--plot", type=Path, default=None, help="a figure of --out's contents")
    args = parser.parse_args()
    db = antmorph.open(args.db)
    run = stored_run(db, args.run)
    done = int(len(run.curve))
    kept = sorted(run.kept)
    wanted = (
        [int(g) for g in args.checkpoints.split(",")]
        if args.checkpoints
        else [g for g in kept if (g + 1) % args.every == 0]
    )
    moves = adam(run)
    for row in moves:
        print(f"RESULT {args.run} checkpoint={row['generation']} "
              f"adam_ratio_rms={row['adam_ratio_rms']:.3f} (noise {row['noise_ratio']:.3f}) "
              f"step_outward={row['step_outward']:.3f} "
              f"step_over_sigma={row['step_over_sigma']:.3f} "
              f"moved_over_sigma={row['moved_over_sigma']}")  # fmt: skip

    # --out keeps what it holds for other runs and generations: one measurement can be added
    # at a time (the generations of a run still training, as they come)
    held = json.loads(args.out.read_text()) if args.out is not None and args.out.exists() else {}
    before = held.get(args.run, {}).get("generations", [])

    def write() -> None:
        if args.out is not None:
            new = {row["generation"] for row in rows}
            kept_rows = [row for row in before if row["generation"] not in new]
            merged = sorted([*kept_rows, *rows], key=lambda row: row["generation"])
            held[args.run] = {"generations": merged, "adam": moves}
            args.out.write_text(json.dumps(held, indent=1) + "\n")

    rows: list[dict] = []
    write()
    if args.plot is not None and args.out is None:
        parser.error("--plot draws what --out holds: give --out")
    for checkpoint in [] if args.no_episodes else wanted:
        if checkpoint not in kept or checkpoint + 1 >= done:
            print(f"skipped {checkpoint}: no kept checkpoint with a stored generation after it")
            continue
        engines = args.engines and (
            args.engines_at is None or checkpoint in {int(g) for g in args.engines_at.split(",")}
        )
        row = measure(run, checkpoint, args.workers, engines, args.pybullet_pairs, args.sigma,
                      args.paired_seeds)  # fmt: skip
        rows.append(row)
        extra = ""
        if "pybullet" in row:
            b = row["pybullet"]
            extra = (
                f" pybullet_ranks={b['pair_signal_ranks']:.3f}"
                f" port_ranks_same_pairs={b['port_pair_signal_ranks_same_pairs']:.3f}"
            )
        print(
            f"RESULT {args.run} generation={row['generation']} sigma={row['sigma']:.4f} "
            f"replayed={row['replayed']} "
            f"pair_signal={row['pair_signal']:.3f} ranks={row['pair_signal_ranks']:.3f} "
            f"gradient_cosine={row['gradient_cosine']:.3f} "
            f"outward={row['outward']:.4f} mean={row['population_mean'][0]:.0f}/"
            f"{row['population_mean'][1]:.0f}{extra}",
            flush=True,
        )
        write()
    if args.plot is not None:
        plot(json.loads(args.out.read_text()), args.plot)


if __name__ == "__main__":
    main()
