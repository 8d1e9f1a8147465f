"""Frames/s of offscreen rendering at 640 x 480, and the time `render` takes for 1,000 steps.

Software OpenGL (OSMesa, Mesa's llvmpipe) by default, as on a server or in CI: the slowest
back end `antmorph render` may get. The episode is a constructed policy (a random small static
network, the first of a fixed series that stays up for the whole episode), so no run database
is needed; its cost is what `antmorph render RUN --steps 1000 -o walk.mp4` pays after loading
the run: simulate once, draw every other step, encode H.264.

    python benchmarks/bench_render.py [--backend osmesa] [--steps 1000] [--frames 60]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", default="osmesa", help="MUJOCO_GL: osmesa or egl")
    parser.add_argument("--steps", type=int, default=1000, help="control steps of the episode")
    parser.add_argument("--frames", type=int, default=60, help="frames per fps measurement")
    parser.add_argument("--rounds", type=int, default=3, help="fps rounds; median taken")
    args = parser.parse_args()
    os.environ["MUJOCO_GL"] = args.backend  # before antmorph, whose default is "disable"

    from antmorph.env.morphology import standard
    from antmorph.evolution.checkpoints import StoredPolicy
    from antmorph.policies import PolicySpec
    from antmorph.policies.spec import SMALL_HIDDEN
    from antmorph.render import record, render_video
    from antmorph.render.offscreen import Offscreen
    from antmorph.render.scene import tracking_camera, visual_model

    spec = PolicySpec.static(SMALL_HIDDEN)
    recording = None
    for k in range(40):  # the first constructed policy that stays up for the whole episode
        params = np.random.default_rng(k).normal(0.0, 0.3, spec.num_params)
        candidate = record(StoredPolicy("bench", 0, 0, spec, params, args.steps), standard())
        if recording is None or candidate.steps > recording.steps:
            recording = candidate
        if recording.steps == args.steps:
            break

    rates = []
    with Offscreen(visual_model(), 640, 480) as renderer:
        camera = tracking_camera(renderer.model)
        renderer.render(recording.qpos[0], camera)  # first frame: textures uploaded
        for _ in range(args.rounds):
            start = time.perf_counter()
            for i in range(args.frames):
                step = i * (recording.steps - 1) // max(args.frames - 1, 1)
                renderer.render(recording.qpos[step], camera, ("standard\nstep", f"\n{step}"))
            rates.append(args.frames / (time.perf_counter() - start))
    fps = float(np.median(rates))

    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        policy = StoredPolicy("bench", 0, 0, spec, params, args.steps)
        recording = record(policy, standard())
        simulated = time.perf_counter() - start
        path = render_video([recording], Path(folder) / "walk.mp4")
        total = time.perf_counter() - start
        size_kb = path.stat().st_size / 1024
    frames = len(range(0, recording.steps, 2)) + (recording.steps % 2 == 0)
    print(f"back end {args.backend}: {fps:.1f} frames/s at 640x480 (median of {args.rounds})")
    print(
        f"{recording.steps}-step episode to mp4: {total:.1f} s ({frames} frames, "
        f"simulation {simulated:.1f} s, {size_kb:.0f} kB)"
    )
    print(
        f"RESULT backend={args.backend} render_fps_640x480={fps:.1f} "
        f"render_{recording.steps}_steps_s={total:.1f} simulate_share={simulated / total:.3f}"
    )


if __name__ == "__main__":
    main()
