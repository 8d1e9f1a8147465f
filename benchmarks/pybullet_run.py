"""A stored run trained again on pybullet's AntBulletEnv-v0, from the same start: side by side.

    cd benchmarks && PYTHONPATH=PARITY_EXTRA:. python pybullet_run.py --db RUNS.db \\
        --run abcd-s0 --dir DIR [--generations 300] [--workers 1] [--from-generation G]
        (--generations: how many from the start; the same command with more extends a run)
    python pybullet_run.py --db RUNS.db --run abcd-s0 --dir DIR --report OUT.json [--plot OUT.png]

Everything but the physics is the stored run's: its OpenES (seed, population, σ and learning-rate
schedules, Adam), its initial state (or a kept checkpoint's, ``--from-generation``), its
candidates (``es.candidate``), its episode seeds and its network code; each candidate plays one
episode on pybullet (benchmarks/parity_learning.py's ``BulletEpisode``) where the run played it
on the port. So generation 0 is the stored run's own population, played on the other engine,
and the two curves part only as the two engines reward different steps. Before the first
generation, the first candidates are played on the port with training's seeds: they must give
the fitness the run stored (``port_replayed``), or the two would not be the same experiment.

Resumable: after each generation ``DIR/run.npz`` is replaced (atomically) by the state and
every generation's fitness and steps so far, so a kill loses at most the generation in
progress and the same command continues it; ``DIR/state-G.npy`` is kept every ``--keep-every``
generations (the ES mean there, for replays). Runs without merges only (the merge needs the
training loop's store).

``--report`` (no episodes) writes the two population-mean curves side by side, every
``--every`` generations, the falls per generation (episodes ended before their last step) and
the ratio pybullet / port, and prints one ``RESULT`` line; ``--plot`` draws both curves;
``--cross SEEDS`` adds (``crossed``) each kept ``state-G.npy`` mean played on both engines from
SEEDS replay seeds, beside the stored run's own mean at G where it keeps one.

``--check-lean N`` (no training) checks the lean Ant it plays (parity_learning.py's ``_lean``:
pybullet_envs' Ant with fewer calls into pybullet, the same numbers) against what the run
stored: the first N candidates of its first generation must replay their stored fitness and
steps, two candidates of its latest generation must agree with the shipped Ant at every step,
and it prints ``RESULT lean_speedup=…`` (one process, the same two episodes).

Needs pybullet and gym 0.23.1 (``pip install 'antmorph[parity]'``), never the tool itself.
pybullet_envs' Ant runs at about a sixth of the port's speed for the paper's Hebbian network,
the lean one at about a quarter (measured in one process on the shared machine: 1,115 and 1,680
steps/s, the port 7,800–9,400).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

import numpy as np

import antmorph
from antmorph.env.morphology import standard
from antmorph.evolution import seeding
from antmorph.evolution.checkpoints import decode_state, network_at
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import EpisodeProblem
from antmorph.evolution.es import candidate
from antmorph.evolution.loop import es_of
from antmorph.evolution.protocols import get_protocol
from antmorph.evolution.seeding import Purpose

CHECKED = 4  # candidates played on the port first: they must give the stored fitness
CHUNK = 25  # candidates per job (the mean travels once per job)

_SETUP: dict = {}


def _play(job: tuple[str, np.ndarray, float, int, list[int]]) -> list[tuple[float, int]]:
    """(fitness, steps) of candidates ``indices`` of ``generation`` on ``engine``, each from its
    training episode seed.

    Each job gets an engine of its own: pybullet's episodes depend a little on what the same
    engine played before (its reset keeps solver state), so a job plays the same whichever
    worker takes it, and a resumed run continues exactly."""
    engine, mean, sigma, generation, indices = job
    s = _SETUP
    if engine == "pybullet":
        from parity_learning import BulletEpisode

        bullet = BulletEpisode(s["spec"], s["steps"])  # the lean Ant (--check-lean checks it)
        play = bullet.play
    else:
        problem = EpisodeProblem.of_protocol(
            get_protocol(s["protocol"]), s["spec"], standard(), s["steps"], s["port_version"]
        )
        episode = problem.build()

        def play(params: np.ndarray, seed: int) -> tuple[float, int]:
            outcome = episode(params, seed)
            return float(outcome.fitness), int(outcome.steps)

    out = [
        play(candidate(mean, sigma, s["seed"], generation, index, s["popsize"]),
             seeding.derive_seed(s["seed"], Purpose.EPISODE, generation, index))
        for index in indices
    ]  # fmt: skip
    if engine == "pybullet":
        bullet.env.close()
    return out


def _save(path: Path, state, fitness: list, steps: list, wall: list, first: int) -> None:
    """The run so far, replacing ``path`` atomically (a kill leaves the old file or the new)."""
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp,
        state=np.frombuffer(state.to_bytes(), dtype=np.uint8),
        fitness=np.array(fitness, dtype=float).reshape(len(fitness), -1),
        steps=np.array(steps, dtype=np.int64).reshape(len(steps), -1),
        wall=np.array(wall, dtype=float),
        first=np.array(first),
    )
    os.replace(tmp, path)


def _by_generation(curve, column: str) -> dict:
    """A stored curve's column (``Client.generations``) by generation."""
    return dict(zip(curve["generation"].astype(int), curve[column]))


def _start(args: argparse.Namespace):
    """The stored run's database, config, OpenES, network and the state this run starts from."""
    db = antmorph.open(args.db)
    info = db.store.get_run(args.run)
    config = RunConfig.from_dict(info.config)
    es = es_of(config, info.seed)
    if args.from_generation is None:
        spec = network_at(config, info.seed, None)
        start = es.init(spec.num_params, init_std=config.init_std)
    else:
        kept = db.store.kept_checkpoints(info.id)
        if args.from_generation not in kept:
            raise SystemExit(f"error: {args.run} keeps no checkpoint after {args.from_generation}")
        spec = network_at(config, info.seed, kept[args.from_generation])
        start = decode_state(kept[args.from_generation].state)
    _SETUP.update(
        spec=spec, seed=info.seed, popsize=es.popsize, steps=config.episode_steps,
        protocol=config.training_protocol, port_version=config.port_version,
    )  # fmt: skip
    return db, info, config, es, spec, start


def train(args: argparse.Namespace) -> None:
    db, info, config, es, spec, start = _start(args)
    end = start.generation + args.generations
    merges = [g for g in config.merge_at if start.generation < g <= end]
    if merges:
        raise SystemExit(f"error: {args.run} merges after generations {merges}: not supported")
    fitness_of = _by_generation(db.generations(args.run), "fitness")
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "run.npz"
    fitness: list = []
    steps: list = []
    wall: list = []
    state = start
    if path.exists():
        held = np.load(path)
        if int(held["first"]) != start.generation:
            raise SystemExit(f"error: {path} starts at generation {int(held['first'])}")
        state = decode_state(held["state"].tobytes())
        fitness, steps, wall = list(held["fitness"]), list(held["steps"]), list(held["wall"])
        print(f"resumed at generation {state.generation} ({len(fitness)} done)", flush=True)
    chunks = [list(range(i, min(i + CHUNK, es.popsize))) for i in range(0, es.popsize, CHUNK)]
    with mp.get_context("fork").Pool(args.workers) as pool:
        if not fitness:  # the same experiment: the port replays the stored fitness
            check = pool.map(_play, [("port", start.mean, start.sigma, start.generation,
                                      list(range(CHECKED)))])[0]  # fmt: skip
            stored0 = np.asarray(fitness_of[start.generation], float)[:CHECKED]
            same = np.array_equal([f for f, _ in check], stored0)
            print(f"port_replayed={same} (candidates 0-{CHECKED - 1} of generation "
                  f"{start.generation} on the port, training's seeds)", flush=True)  # fmt: skip
            if not same:
                raise SystemExit("error: the port does not replay the stored run's candidates")
            (out / "meta.json").write_text(json.dumps({
                "db": str(args.db), "run": args.run, "seed": info.seed, "first": start.generation,
                "popsize": es.popsize, "episode_steps": config.episode_steps,
                "port_version": config.port_version, "es": str(config.es),
                "port_replayed": same,
            }, indent=1))  # fmt: skip
        while state.generation < end:
            began = time.perf_counter()
            jobs = [("pybullet", state.mean, state.sigma, state.generation, c) for c in chunks]
            played = [p for part in pool.map(_play, jobs) for p in part]
            f = np.array([p[0] for p in played])
            fitness.append(f)
            steps.append(np.array([p[1] for p in played]))
            wall.append(time.perf_counter() - began)
            generation = state.generation
            state = es.tell(state, f).state
            _save(path, state, fitness, steps, wall, start.generation)
            if state.generation % args.keep_every == 0:
                np.save(out / f"state-{generation}.npy", state.mean)
            port = None if generation not in fitness_of else np.asarray(fitness_of[generation])
            falls = int((steps[-1] < config.episode_steps).sum())
            print(
                f"{time.strftime('%Y-%m-%d %H:%M:%S')} generation {generation} pybullet mean "
                f"{f.mean():.1f} max {f.max():.1f} falls {falls}"
                + ("" if port is None else f" | port mean {port.mean():.1f}")
                + f" {wall[-1]:.0f} s",
                flush=True,
            )


def check_lean(args: argparse.Namespace) -> None:
    """The lean Ant (parity_learning's ``_lean``) against what this run stored with pybullet_envs'
    own: the first ``--check-lean`` candidates of the run's first generation replayed in
    training's jobs must give its stored fitness and steps, and two candidates of the latest
    generation, played on both side by side, must agree at every step. Prints the speed of
    both on one episode, measured in this process."""
    from parity_learning import BulletEpisode, lean_differences

    _, info, _, es, spec, start = _start(args)
    held = np.load(Path(args.dir) / "run.npz")
    if int(held["first"]) != start.generation:
        raise SystemExit(f"error: {args.dir} starts at generation {int(held['first'])}")
    n = min(args.check_lean, es.popsize)
    chunks = [list(range(i, min(i + CHUNK, n))) for i in range(0, n, CHUNK)]
    with mp.get_context("fork").Pool(args.workers) as pool:
        jobs = [("pybullet", start.mean, start.sigma, start.generation, c) for c in chunks]
        played = [p for part in pool.map(_play, jobs) for p in part]
    replayed = np.array_equal([f for f, _ in played], held["fitness"][0][:n]) and np.array_equal(
        [k for _, k in played], held["steps"][0][:n]
    )
    latest = decode_state(held["state"].tobytes())
    episodes = [
        (candidate(latest.mean, latest.sigma, info.seed, latest.generation, i, es.popsize),
         seeding.derive_seed(info.seed, Purpose.EPISODE, latest.generation, i))
        for i in range(2)
    ]  # fmt: skip
    differing = lean_differences(spec, episodes, _SETUP["steps"])
    speed = {}
    for lean in (False, True):
        bullet = BulletEpisode(spec, _SETUP["steps"], lean=lean)
        began = time.perf_counter()
        played_steps = sum(bullet.play(*episode)[1] for episode in episodes)
        speed[lean] = played_steps / (time.perf_counter() - began)
        bullet.env.close()
    print(f"generation {start.generation}: candidates 0-{n - 1} replayed by the lean Ant: "
          f"{replayed}; generation {latest.generation}: {differing} differing steps; "
          f"steps/s shipped {speed[False]:.0f}, lean {speed[True]:.0f}")  # fmt: skip
    print(f"RESULT lean_replayed={replayed} lean_differing_steps={differing} "
          f"lean_speedup={speed[True] / speed[False]:.2f}")  # fmt: skip
    if not replayed or differing:
        raise SystemExit(1)


def report(args: argparse.Namespace) -> None:
    held = np.load(Path(args.dir) / "run.npz")
    meta = json.loads((Path(args.dir) / "meta.json").read_text())
    db = antmorph.open(args.db)
    stored = db.generations(args.run)
    port = _by_generation(stored, "fitness")
    port_steps = _by_generation(stored, "env_steps")
    first, limit = int(held["first"]), int(meta["episode_steps"])
    bullet, bsteps = held["fitness"], held["steps"]
    rows = []
    for i in range(bullet.shape[0]):
        g = first + i
        rows.append({
            "generation": g,
            "pybullet_mean": float(bullet[i].mean()),
            "pybullet_max": float(bullet[i].max()),
            "pybullet_falls": int((bsteps[i] < limit).sum()),
            "pybullet_env_steps": int(bsteps[i].sum()),
            "port_mean": float(np.mean(port[g])),
            "port_max": float(np.max(port[g])),
            "port_env_steps": int(port_steps[g]),
        })  # fmt: skip
    window = max(1, args.every)
    smooth = []  # means over each window of generations: one generation's mean is noisy
    for at in range(0, len(rows), window):
        part = rows[at : at + window]
        b = float(np.mean([r["pybullet_mean"] for r in part]))
        p = float(np.mean([r["port_mean"] for r in part]))
        smooth.append({
            "generations": [part[0]["generation"], part[-1]["generation"]],
            "pybullet_mean": b, "port_mean": p, "ratio": b / p,
            "pybullet_falls": float(np.mean([r["pybullet_falls"] for r in part])),
            # the port keeps each generation's steps, not each episode's: steps per episode
            # compare how soon the two engines' episodes end
            "pybullet_steps_per_episode": float(np.mean([r["pybullet_env_steps"] for r in part]))
            / bullet.shape[1],
            "port_steps_per_episode": float(np.mean([r["port_env_steps"] for r in part]))
            / bullet.shape[1],
        })  # fmt: skip
    kept = sorted(Path(args.dir).glob("state-*.npy"), key=_kept_generation)
    result = {
        "run": args.run, **meta, "generations": len(rows), "wall_s": float(held["wall"].sum()),
        "windows": smooth, "rows": rows, "crossed": crossed(args, kept) if args.cross else {},
    }  # fmt: skip
    Path(args.report).write_text(json.dumps(result, indent=1) + "\n")
    print(f"{'generations':>12} {'port':>8} {'pybullet':>9} {'ratio':>6} {'falls':>6} "
          f"{'steps/episode: port':>20} {'pybullet':>9}")  # fmt: skip
    for w in smooth:
        span = f"{w['generations'][0]}-{w['generations'][1]}"
        print(f"{span:>12} {w['port_mean']:8.1f} {w['pybullet_mean']:9.1f} {w['ratio']:6.2f} "
              f"{w['pybullet_falls']:6.1f} {w['port_steps_per_episode']:20.0f} "
              f"{w['pybullet_steps_per_episode']:9.0f}")  # fmt: skip
    last = smooth[-1]
    print(f"RESULT generations={len(rows)} ratio_last_window={last['ratio']:.3f} "
          f"pybullet_last_window={last['pybullet_mean']:.1f} "
          f"port_last_window={last['port_mean']:.1f}")  # fmt: skip
    if args.plot:
        plot(rows, Path(args.plot), args.run, first)


def _kept_generation(path: Path) -> int:
    """G of a ``state-G.npy`` (train's name for the ES mean kept after generation G)."""
    return int(path.stem.removeprefix("state-"))


def crossed(args: argparse.Namespace, kept: list[Path]) -> dict:
    """Each kept ES mean of this run (``state-G.npy``: trained on pybullet) played on both
    engines from ``--cross`` replay seeds, and the stored run's own mean at G (trained on the
    port) where it keeps one: does a walker evolved on one engine walk on the other?"""
    from parity_learning import BulletEpisode, PortEpisode

    db, info, config, _, spec, _ = _start(args)
    ports = db.store.kept_checkpoints(info.id)
    engines = {
        "port": PortEpisode(spec, config.episode_steps, config.port_version),
        "pybullet": BulletEpisode(spec, config.episode_steps),
    }
    out: dict = {}
    for path in kept:
        generation = _kept_generation(path)
        means = {"pybullet-trained": np.load(path)}
        if generation in ports:
            means["port-trained"] = decode_state(ports[generation].state).mean
        for trained, mean in means.items():
            for engine, episode in engines.items():
                played = [episode.run(mean, seed) for seed in range(args.cross)]
                out.setdefault(str(generation), {}).setdefault(trained, {})[engine] = {
                    "fitness_mean": float(np.mean([p.fitness for p in played])),
                    "falls": int(sum(p.fell for p in played)),
                }
                print(f"generation {generation} {trained} on {engine}: "
                      f"{out[str(generation)][trained][engine]['fitness_mean']:.1f}")  # fmt: skip
    engines["pybullet"].env.close()
    return out


def plot(rows: list[dict], path: Path, run: str, first: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    g = [r["generation"] for r in rows]
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    ax.plot(g, [r["port_mean"] for r in rows], color="tab:blue", label=f"port ({run}, stored)")
    ax.plot(g, [r["pybullet_mean"] for r in rows], color="tab:red", label="pybullet: same ES")
    ax.plot(g, [r["port_max"] for r in rows], color="tab:blue", alpha=0.3, lw=0.8, label="port max")
    ax.plot(
        g,
        [r["pybullet_max"] for r in rows],
        color="tab:red",
        alpha=0.3,
        lw=0.8,
        label="pybullet max",
    )
    ax.set_xlabel("generation")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # generations, never 1,002.5
    ax.set_ylabel("population fitness (one 1,000-step episode each)")
    start = "from the same start" if first == 0 else f"from its state after generation {first - 1}"
    ax.set_title(f"The same OpenES on two engines, {start}\nαABCD, population 500, seed 0")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True)
    parser.add_argument("--run", required=True)
    parser.add_argument("--dir", required=True, help="where the pybullet run is kept")
    parser.add_argument("--generations", type=int, default=300)
    parser.add_argument("--from-generation", type=int, help="start from this kept checkpoint")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--keep-every", type=int, default=50)
    parser.add_argument("--report", metavar="OUT.json", help="write the comparison; no episodes")
    parser.add_argument("--every", type=int, default=10, help="generations per window (report)")
    parser.add_argument("--plot", metavar="OUT.png")
    cross = "(with --report) play the kept means on both engines from SEEDS replay seeds"
    parser.add_argument("--cross", type=int, default=0, metavar="SEEDS", help=cross)
    lean = "replay N stored candidates with the lean Ant, then stop"
    parser.add_argument("--check-lean", type=int, metavar="N", help=lean)
    args = parser.parse_args()
    if args.check_lean:
        check_lean(args)
    elif args.report:
        report(args)
    else:
        train(args)


if __name__ == "__main__":
    main()
