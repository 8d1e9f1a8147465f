"""`antmorph render` and `view` on a tiny run: real MuJoCo, real offscreen GL, real files.

Videos are decoded again (imageio) and checked for what a viewer relies on: the frame count
and size, motion over time, the ant moving the way evaluate says it walked, and the printed
scores being evaluate's.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from antmorph.es import ESState
from antmorph.evaluate import episode_seed, task_for
from antmorph.experiment import spec_at
from antmorph.morphology import by_name, standard
from antmorph.policies import PolicySpec
from antmorph.policies.spec import SMALL_HIDDEN
from antmorph.presets import RunConfig
from antmorph.render import StoredPolicy, record, render_video, write_filmstrip
from antmorph.render.recording import frame_steps
from antmorph.rollout import Episode
from antmorph.store import RunStore

STEPS = 60
TINY = [
    "--preset", "small-static", "--generations", "2", "--popsize", "4",
    "--episode-steps", str(STEPS), "--checkpoint-every", "1", "--seed", "2",
]  # fmt: skip
SMALL = ["--size", "160x120"]


def antmorph(*args: str, db: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "antmorph", *args, "--db", str(db)],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip


def ok(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert result.returncode == 0, result.stderr
    return result


@pytest.fixture(scope="module")
def db(tmp_path_factory) -> Path:
    """Two generations of the small static network, 60-step episodes, every checkpoint kept."""
    path = tmp_path_factory.mktemp("render") / "runs.db"
    ok(antmorph("run", *TINY, "--executor", "serial", "--name", "tiny", db=path))
    return path


def decode(path: Path) -> np.ndarray:
    frames = np.asarray(iio.imread(path))
    return frames[..., :3]


def frame_count(output: str) -> int:
    """Frames of an episode of the printed length: steps 1, 3, 5, ... and always the last."""
    steps = int(re.search(r", (\d+) steps", output)[1])
    return len(frame_steps(steps, 2))


def test_render_writes_a_gif_and_an_mp4_of_the_episode(db, tmp_path):
    for name in ("walk.gif", "walk.mp4"):
        result = ok(antmorph("render", "tiny", *SMALL, "-o", str(tmp_path / name), db=db))
        frames, count = decode(tmp_path / name), frame_count(result.stdout)
        assert count > 5
        assert frames.shape == (count, 120, 160, 3), name
        changes = [np.abs(frames[i].astype(int) - frames[0]).mean() for i in (1, count - 1)]
        assert 0 < changes[0] < changes[1], f"{name}: the ant should move, more so over time"


def test_the_printed_scores_are_the_ones_evaluate_computes(db, tmp_path):
    """Same body, same evaluation episode, same code path: the same number."""
    result = ok(antmorph(
        "render", "tiny", "--morphology", "standard,FL-0.35", "--episode", "3", *SMALL,
        "-o", str(tmp_path / "frames"), db=db,
    ))  # fmt: skip
    printed = dict(re.findall(r"^(\S+): score (-?[\d.]+)", result.stdout, re.MULTILINE))
    with RunStore(db, create=False) as store:
        run = store.get_run("tiny")
        checkpoint = store.latest_checkpoint(run.id)
    spec = spec_at(RunConfig.from_dict(run.config), run.seed, checkpoint)
    mean = ESState.from_bytes(checkpoint.state).mean
    for name in ("standard", "FL-0.35"):
        body = by_name(name)
        outcome = Episode(spec, body, task_for(body), STEPS).run(
            mean, episode_seed(run.seed, body, 3), training=False
        )
        assert float(printed[name]) == pytest.approx(outcome.fitness, abs=5e-5)
    pngs = sorted((tmp_path / "frames").glob("*.png"))
    assert len(pngs) == max(len(frame_steps(int(n), 2)) for n in re.findall(r"(\d+) steps",
                                                                             result.stdout))
    assert iio.imread(pngs[0]).shape[:2] == (120, 320)  # two bodies side by side


def test_a_kept_generation_can_be_rendered_and_a_missing_one_is_one_line(db, tmp_path):
    result = ok(antmorph("render", "tiny", "--generation", "0", "--steps", "4", *SMALL,
                         "-o", str(tmp_path / "g0.gif"), db=db))  # fmt: skip
    assert "generation 0," in result.stdout
    missing = antmorph("render", "tiny", "--generation", "7", "-o", str(tmp_path / "x.gif"), db=db)
    assert missing.returncode == 1
    assert missing.stderr.strip().splitlines() == [
        "error: run 1 kept no checkpoint of generation 7; kept generations: 0, 1"
    ]


def _walkers(spec: PolicySpec, episode: Episode) -> dict[int, tuple[np.ndarray, float]]:
    """Constructed policies: random small static networks, the first that walks at least
    0.3 m forwards (+1) and backwards (-1) in 200 steps, with the distance evaluate measures."""
    found: dict[int, tuple[np.ndarray, float]] = {}
    for k in range(60):
        params = np.random.default_rng(k).normal(0.0, 0.3 if k % 2 else 1.0, spec.num_params)
        outcome = episode.run(params, episode_seed(0, standard(), 0), training=False)
        distance = outcome.terms[1] * 0.0165  # progress: metres per 0.0165 s control step
        direction = int(np.sign(distance))
        if abs(distance) > 0.3 and direction not in found:
            found[direction] = (params, distance)
        if len(found) == 2:
            return found
    pytest.fail(f"no constructed policy walks 0.3 m both ways: {found}")


def test_the_ant_moves_in_the_image_the_way_it_walks(tmp_path):
    """A still camera: the ant's pixels go right (+x) exactly when evaluate's distance is > 0."""
    spec = PolicySpec.static(SMALL_HIDDEN)
    episode = Episode(spec, standard(), "walk", 200)
    for direction, (params, distance) in _walkers(spec, episode).items():
        policy = StoredPolicy("constructed", 0, 0, spec, params, 200)
        recording = record(policy, standard())
        assert recording.distance[-1] == pytest.approx(distance, abs=1e-9)
        path = render_video([recording], tmp_path / f"{direction}", size=(320, 240),
                            every=1000, camera="fixed")  # fmt: skip
        first, last = (iio.imread(p)[..., :3].astype(int) for p in sorted(path.glob("*.png")))
        shift = _ant_x(last) - _ant_x(first)
        assert np.sign(shift) == direction and abs(shift) > 10, (distance, shift)


def _ant_x(frame: np.ndarray) -> float:
    """Mean column of the ant's orange pixels (the floor and sky are blue-grey, text grey)."""
    red, green, blue = frame[..., 0], frame[..., 1], frame[..., 2]
    ant = (red > green) & (green > blue) & (red - blue > 50)
    assert ant.sum() > 50, "no ant in the frame"
    return float(np.nonzero(ant)[1].mean())


def test_a_filmstrip_has_a_row_per_body_and_the_frames_asked_for(tmp_path):
    spec = PolicySpec.static(SMALL_HIDDEN)
    policy = StoredPolicy("zero", 0, 0, spec, np.zeros(spec.num_params), 20)
    recordings = [record(policy, body) for body in (standard(), by_name("FL-0.35"))]
    path = write_filmstrip(recordings, tmp_path / "strip.png", frames=4, size=(96, 72))
    sheet = iio.imread(path)
    assert sheet.shape[:2] == (2 * 72, 4 * 96)
    shortened = sheet[72:, :, :3].astype(int)  # FL-0.35's row draws the shorter ankle red
    assert ((shortened[..., 0] > 150) & (shortened[..., 1] < 90)).sum() > 0


def test_a_missing_gl_back_end_is_one_line(db, tmp_path):
    """OSMesa asked for, but PyOpenGL bound to EGL: the back end cannot start."""
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "egl"}
    result = antmorph("render", "tiny", "-o", str(tmp_path / "x.gif"), db=db, env=env)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: MUJOCO_GL=osmesa cannot render")
    assert "libosmesa6" in lines[0]
    assert not (tmp_path / "x.gif").exists()


def test_user_errors_are_one_line(db, tmp_path):
    for args, message in (
        (["--size", "161x120"], "even numbers"),
        (["-o", str(tmp_path / "walk.avi")], "name a .mp4 or .gif file"),
        (["--morphology", "FL-9"], "unknown morphology"),
    ):
        result = antmorph("render", "tiny", "--steps", "2", *args, db=db)
        assert result.returncode == 1, args
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], result.stderr


def test_view_without_a_display_says_so_in_one_line(db):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = antmorph("view", "tiny", db=db, env=env)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "error: antmorph view needs a display (DISPLAY is not set); on this machine use "
        "`antmorph render RUN -o walk.mp4` instead"
    ]


def test_training_and_evaluation_import_nothing_of_rendering():
    code = (
        "import sys, antmorph.experiment, antmorph.evaluate, antmorph.exec, antmorph.cli; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('OpenGL', 'imageio', "
        "'imageio_ffmpeg', 'glfw') or m.startswith('antmorph.render')))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.strip() == "[]", result.stdout + result.stderr
