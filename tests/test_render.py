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


GL_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM")


@pytest.fixture(autouse=True)
def _gl_environment():
    """In-process rendering binds PyOpenGL and sets PYOPENGL_PLATFORM; later tests' (and other
    modules') child processes must not inherit that."""
    saved = {name: os.environ.get(name) for name in GL_ENV}
    yield
    for name, value in saved.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


def without(*names: str) -> dict:
    return {k: v for k, v in os.environ.items() if k not in names}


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
    assert len(pngs) == max(
        len(frame_steps(int(n), 2)) for n in re.findall(r"(\d+) steps", result.stdout)
    )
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


WALK_FROM = 30
"""Compare the frame of this step (the ant has landed from its start 0.75 m up) with the last."""


def _walkers(spec: PolicySpec) -> dict[int, StoredPolicy]:
    """Constructed policies: random small static networks, the first that walk at least 0.5 m
    forwards (+1) and backwards (-1) between step 30 and the end, as evaluate measures it."""
    found: dict[int, StoredPolicy] = {}
    for k in range(80):
        params = np.random.default_rng(k).normal(0.0, 0.3 if k % 2 else 1.0, spec.num_params)
        policy = StoredPolicy("constructed", 0, 0, spec, params, 300)
        recording = record(policy, standard())
        if recording.steps <= 2 * WALK_FROM:
            continue
        walked = recording.distance[-1] - recording.distance[WALK_FROM]
        if abs(walked) > 0.5:
            found.setdefault(int(np.sign(walked)), policy)
        if len(found) == 2:
            return found
    pytest.fail(f"no constructed policy walks 0.5 m both ways: {sorted(found)}")


def test_the_ant_moves_in_the_image_the_way_it_walks(tmp_path):
    """A still camera: the ant's pixels go right (+x) exactly when evaluate's distance grows."""
    spec = PolicySpec.static(SMALL_HIDDEN)
    for direction, policy in _walkers(spec).items():
        recording = record(policy, standard())
        outcome = Episode(spec, standard(), "walk", 300).run(
            policy.params, episode_seed(0, standard(), 0), training=False
        )
        assert recording.distance[-1] == pytest.approx(outcome.terms[1] * 0.0165, abs=1e-9)
        path = render_video([recording], tmp_path / f"{direction}", size=(320, 240),
                            every=WALK_FROM, camera="fixed")  # fmt: skip
        frames = sorted(path.glob("*.png"))
        landed, last = (iio.imread(p)[..., :3].astype(int) for p in (frames[1], frames[-1]))
        shift = _ant_x(last) - _ant_x(landed)
        assert np.sign(shift) == direction and abs(shift) > 20, (direction, shift)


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
    for row, has_red in ((sheet[:72], False), (sheet[72:], True)):  # FL-0.35: a red ankle
        red, green, blue = (row[..., c].astype(int) for c in range(3))
        assert bool(((red > 90) & (red > 2 * green) & (red > 2 * blue)).any()) == has_red


def test_a_gl_back_end_that_cannot_start_is_one_line(db, tmp_path):
    """GLFW asked for on a machine without a display: no context, and a line saying what to do.

    (dm_control, imported by the simulation, warns about GLFW first when MUJOCO_GL=glfw is set;
    that is the environment's choice, before antmorph's code runs.)
    """
    env = {**without("DISPLAY", "WAYLAND_DISPLAY", *GL_ENV), "MUJOCO_GL": "glfw"}
    result = antmorph("render", "tiny", "-o", str(tmp_path / "x.gif"), db=db, env=env)
    assert result.returncode == 1
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert errors == [result.stderr.strip().splitlines()[-1]]
    assert errors[0].startswith("error: MUJOCO_GL=glfw cannot render offscreen (")
    assert "apt-get install libosmesa6" in errors[0]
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
    result = antmorph("view", "tiny", db=db, env=without("DISPLAY", "WAYLAND_DISPLAY"))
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
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=without(*GL_ENV)
    )
    assert result.stdout.strip() == "[]", result.stdout + result.stderr
