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
import processes
import pytest
from conftest import assert_one_error_line

from antmorph.env.morphology import by_name, standard
from antmorph.evolution.checkpoints import StoredPolicy, network_at
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import Episode
from antmorph.evolution.es import ESState
from antmorph.evolution.evaluation import episode_seed, task_for
from antmorph.policies import PolicySpec
from antmorph.policies.spec import SMALL_HIDDEN
from antmorph.render import record, render_video, write_filmstrip
from antmorph.render.recording import frame_steps
from antmorph.render.video import overlay
from antmorph.store import RunStore

pytestmark = [pytest.mark.render, pytest.mark.e2e, pytest.mark.xdist_group("test_render")]

STEPS = 60
TINY = [
    "--preset",
    "small-static",
    "--generations",
    "2",
    "--popsize",
    "4",
    "--episode-steps",
    str(STEPS),
    "--checkpoint-every",
    "1",
    "--seed",
    "2",
]
SMALL = ["--size", "160x120"]


def antmorph(*args: str, db: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    """A real process (tests/processes.py): each picks its GL back end from its own
    environment, once, at start-up."""
    return processes.antmorph(*args, db=db, env=env)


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


def frame_count(output: str, every: int = 2) -> int:
    """Frames of an episode of the printed length: steps 1, 3, 5, ... (``every`` 2) and always
    the last."""
    steps = int(re.search(r", (\d+) of \d+ steps", output)[1])
    return len(frame_steps(steps, every))


def test_render_writes_a_gif_and_an_mp4_of_the_episode(db, tmp_path):
    for name, every in (("walk.gif", 4), ("walk.mp4", 2)):  # a GIF draws every 4th step
        result = ok(
            antmorph(
                "render", "tiny", *SMALL, "--steps", str(STEPS), "-o", str(tmp_path / name), db=db
            )
        )
        frames, count = decode(tmp_path / name), frame_count(result.stdout, every)
        assert count > 5
        assert frames.shape == (count, 120, 160, 3), name
        changes = [np.abs(frames[i].astype(int) - frames[0]).mean() for i in (1, count - 1)]
        assert 0 < changes[0] < changes[1], f"{name}: the ant should move, more so over time"


def test_the_printed_scores_are_the_ones_evaluate_computes(db, tmp_path):
    """Same body, same evaluation episode, same code path: the same number."""
    result = ok(
        antmorph(
            "render",
            "tiny",
            "--morphology",
            "standard,FL-0.35",
            "--episode",
            "3",
            *SMALL,
            "--steps",
            str(STEPS),
            "-o",
            str(tmp_path / "frames"),
            db=db,
        )
    )
    printed = dict(re.findall(r"^(\S+): score (\S+) ", result.stdout, re.MULTILINE))
    with RunStore(db, create=False) as store:
        run = store.get_run("tiny")
        checkpoint = store.latest_checkpoint(run.id)
    spec = network_at(RunConfig.from_dict(run.config), run.seed, checkpoint)
    mean = ESState.from_bytes(checkpoint.state).mean
    for name in ("standard", "FL-0.35"):
        body = by_name(name)
        outcome = Episode(spec, body, task_for(body), STEPS).run(
            mean, episode_seed(run.seed, body, 3), training=False
        )
        assert printed[name] == f"{round(outcome.fitness, 2) + 0.0:,.2f}"  # rounded to 2 places
    pngs = sorted((tmp_path / "frames").glob("*.png"))
    assert len(pngs) == max(
        len(frame_steps(int(n), 2)) for n in re.findall(r"(\d+) of \d+ steps", result.stdout)
    )
    assert iio.imread(pngs[0]).shape[:2] == (120, 320)  # two bodies side by side


def test_a_kept_generation_can_be_rendered_and_a_missing_one_is_one_line(db, tmp_path):
    result = ok(
        antmorph(
            "render",
            "tiny",
            "--generation",
            "0",
            "--steps",
            "4",
            *SMALL,
            "-o",
            str(tmp_path / "g0.gif"),
            db=db,
        )
    )
    assert "generation 0," in result.stdout
    missing = antmorph("render", "tiny", "--generation", "7", "-o", str(tmp_path / "x.gif"), db=db)
    assert missing.returncode == 1
    assert missing.stderr.strip().splitlines() == [
        "error: run 1 kept no checkpoint of generation 7; kept generations: 0, 1 (generations "
        "are numbered from 0: this run's last is 1)"
    ]


GIF_BYTES_PER_PIXEL = 0.15
"""What a GIF of the ant may cost per pixel of its frames: one shared palette without dithering
gave 0.118 here at 320x240 tiles, Pillow's own per-frame palettes with dithering 0.176."""


def _wrote(output: str) -> tuple[Path, float, str, int]:
    """The path, size, unit and frames `render` printed last."""
    match = re.search(r"^wrote (\S+) \(([\d.,]+) (kB|MB), (\d+) frames?\) in ", output, re.M)
    assert match is not None, output
    return Path(match[1]), float(match[2].replace(",", "")), match[3], int(match[4])


def test_a_gif_is_small_and_the_line_names_its_size(db, tmp_path):
    """Two bodies, by default: quarter tiles (320x240), every fourth step, one palette; its
    bytes bounded by its frames' pixels. The same bound holds at the video's frame step."""
    two = ["--morphology", "standard,FL-0.35", "--steps", str(STEPS)]
    for extra, every in (([], 4), (["--every", "2", "--size", "320x240"], 2)):
        path = tmp_path / f"every{every}.gif"
        result = ok(antmorph("render", "tiny", *two, *extra, "-o", str(path), db=db))
        frames = decode(path)
        steps = max(int(n) for n in re.findall(r"(\d+) of \d+ steps", result.stdout))
        count = len(frame_steps(steps, every))
        assert frames.shape == (count, 240, 640, 3), extra
        size = path.stat().st_size
        assert size <= count * 640 * 240 * GIF_BYTES_PER_PIXEL, (extra, size / (count * 640 * 240))
        written, shown, unit, frame_count = _wrote(result.stdout)
        assert written == path and frame_count == count
        assert shown == round(size / (1e3 if unit == "kB" else 1e6), 0 if unit == "kB" else 1)
        for score in re.findall(r": score (\S+) ", result.stdout):
            assert re.fullmatch(r"-?[\d,]+\.\d\d", score), score  # rounded: 34.24


def test_a_large_gif_names_the_smaller_mp4(db, tmp_path, cli, monkeypatch):
    """Above BIG_GIF bytes (10 MB; lowered here to this GIF's size) the command says that an MP4
    of the same frames is smaller, and how to ask for it; below it, nothing."""
    import antmorph.cli.render as command

    path = tmp_path / "walk.gif"
    quiet = cli("render", "tiny", "--steps", "8", *SMALL, "-o", path, "--db", db)
    assert quiet.exit_code == 0, quiet.stderr
    assert "note:" not in quiet.stdout
    monkeypatch.setattr(command, "BIG_GIF", path.stat().st_size - 1)
    loud = cli("render", "tiny", "--steps", "8", *SMALL, "-o", path, "--db", db)
    assert loud.exit_code == 0, loud.stderr
    assert loud.stdout.splitlines()[-1] == (
        f"note: an .mp4 of the same frames is several times smaller: -o {tmp_path / 'walk.mp4'}"
    )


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
        path = render_video(
            [recording], tmp_path / f"{direction}", size=(320, 240), every=WALK_FROM, camera="fixed"
        )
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


def test_a_score_is_printed_rounded_and_a_stored_one_compared_exactly():
    """Rounded to two places; a stored score that differs by less than the rounding shows is
    printed in full beside this episode's, never passed off as the same."""
    from antmorph.cli.render import _score_line

    spec = PolicySpec.static(SMALL_HIDDEN)
    policy = StoredPolicy("zero", 0, 0, spec, np.zeros(spec.num_params), 20)
    recording = record(policy, standard())
    score = recording.outcome.fitness
    rounded = f"{round(score, 2) + 0.0:,.2f}"
    same = _score_line(recording, policy, "tiny", score)
    assert same.startswith(f"standard: score {rounded} (walk: all reward terms)")
    assert same.endswith("of protocol tiny; evaluate stored the same score)")
    close = _score_line(recording, policy, "tiny", score + 1e-9)
    assert f"; evaluate stored {score + 1e-9!r}, this episode scored {score!r})" in close
    apart = _score_line(recording, policy, "tiny", score + 100)
    assert apart.endswith(f"; evaluate stored {round(score + 100, 2):,.2f})")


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


PROTOCOL = ["--morphologies", "standard,FL-0.35", "--episodes", "2", "--episode-steps", "40"]


def test_render_plays_the_episode_evaluate_stored_under_the_protocol(db, tmp_path, cli):
    """The score printed is the stored one, to the last bit, for the protocol's episode length
    (not the run's 60 training steps); by default the protocol is evaluate's, paper (1,000)."""
    evaluated = cli(
        "evaluate",
        "tiny",
        "--db",
        db,
        "--protocol",
        "short",
        *PROTOCOL,
        "--executor",
        "serial",
        "--quiet",
    )
    assert evaluated.exit_code == 0, evaluated.stderr
    with RunStore(db, create=False) as store:
        (batch,) = [b for b in store.evaluations(store.get_run("tiny").id) if b.protocol == "short"]
    stored = {(e.morphology, e.episode): e.score for e in batch.episodes}
    result = ok(
        antmorph(
            "render",
            "tiny",
            "--protocol",
            "short",
            "--morphology",
            "FL-0.35,standard",
            "--episode",
            "1",
            *SMALL,
            "-o",
            str(tmp_path / "frames"),
            db=db,
        )
    )
    printed = dict(
        re.findall(
            r"^(\S+): score (\S+) .* of 40 steps \(generation 1, evaluation "
            r"episode 1 of protocol short; evaluate stored the same score\)$",
            result.stdout,
            re.MULTILINE,
        )
    )
    assert set(printed) == {"FL-0.35", "standard"}, result.stdout
    for body, score in printed.items():  # compared exactly by the command, printed rounded
        assert score == f"{round(stored[(body, 1)], 2) + 0.0:,.2f}"
    default = ok(
        antmorph(
            "render", "tiny", "--every", "1000", *SMALL, "-o", str(tmp_path / "paper.gif"), db=db
        )
    )
    paper = re.compile(
        r"^standard: score \S+ .*, \d+ of 1000 steps \(generation 1, "
        r"evaluation episode 0 of protocol paper\)$",
        re.MULTILINE,
    )
    assert paper.search(default.stdout), default.stdout


def test_the_last_frame_shows_the_final_score():
    spec = PolicySpec.static(SMALL_HIDDEN)
    policy = StoredPolicy("zero", 0, 0, spec, np.zeros(spec.num_params), 20)
    recording = record(policy, standard())
    labels, values = overlay(recording, recording.steps - 1)
    assert labels.splitlines()[-1] == "final score"
    assert values.splitlines()[-1] == f"{recording.outcome.fitness:.4f}"
    assert overlay(recording, 0)[0].splitlines()[-1] == "score"


def shadowed(tmp_path: Path, *libraries: str) -> str:
    """A folder of empty files named like these libraries: put first on LD_LIBRARY_PATH, the
    loader finds them before the installed ones and fails, as on a machine without them."""
    folder = tmp_path / "missing-libraries"
    folder.mkdir(exist_ok=True)
    for library in libraries:
        for suffix in ("", *(f".{i}" for i in range(10))):
            (folder / f"lib{library}.so{suffix}").touch()
    return str(folder)


@pytest.mark.parametrize(
    "chosen, libraries, fragments",
    [
        (
            "osmesa",
            ("OSMesa",),
            (
                "error: MUJOCO_GL=osmesa cannot render offscreen (",
                "OSMesaCreateContextExt",
                "); install libosmesa6",
            ),
        ),
        (
            "egl",
            ("EGL",),
            (
                "error: MUJOCO_GL=egl cannot render offscreen (",
                "EGL",
                "); install libegl1 libegl-mesa0",
            ),
        ),
        (
            None,
            ("OSMesa", "EGL"),
            (
                "error: no OpenGL back end for offscreen rendering (egl: ImportError",
                "; osmesa: "
                "NullFunctionError: Attempt to call an undefined function OSMesaCreateContextExt",
                "install libosmesa6",
            ),
        ),
        (
            "nonsense",
            (),
            (
                "error: MUJOCO_GL='nonsense' is not a back end antmorph can render "
                "with; use one of egl, osmesa, glfw",
            ),
        ),
    ],
)
def test_a_missing_gl_library_is_one_line(db, tmp_path, chosen, libraries, fragments):
    """No 'Exception ignored in GLContext.__del__' under the line, no import traceback (an EGL
    that dm_control could not bind failed every command at import), and the cause named."""
    env = without(*GL_ENV, "LD_LIBRARY_PATH")
    env["LD_LIBRARY_PATH"] = shadowed(tmp_path, *libraries)
    if chosen is not None:
        env["MUJOCO_GL"] = chosen
    result = antmorph(
        "render", "tiny", "--steps", "2", "-o", str(tmp_path / "x.gif"), db=db, env=env
    )
    line = assert_one_error_line(result, *fragments)
    assert "AttributeError" not in line
    assert not (tmp_path / "x.gif").exists()
    assert ok(antmorph("runs", db=db, env=env)).stderr == ""  # other commands are untouched


@pytest.mark.parametrize("display", [None, ":9999"])
def test_a_gl_back_end_that_cannot_start_is_one_line(db, tmp_path, display):
    """GLFW asked for without a display, or with one that names no X server: one line saying
    what to do, and no GLFW warning before it."""
    env = {**without("DISPLAY", "WAYLAND_DISPLAY", *GL_ENV), "MUJOCO_GL": "glfw"}
    if display:
        env["DISPLAY"] = display
    result = antmorph("render", "tiny", "-o", str(tmp_path / "x.gif"), db=db, env=env)
    line = assert_one_error_line(
        result, "error: MUJOCO_GL=glfw cannot render offscreen (", "apt-get install libosmesa6"
    )
    if display:
        assert "(X11: Failed to open display :9999);" in line
    assert not (tmp_path / "x.gif").exists()


def test_view_on_a_display_that_cannot_be_opened_is_one_line(db):
    env = {**without("WAYLAND_DISPLAY"), "DISPLAY": ":9999"}
    result = antmorph("view", "tiny", "--steps", "2", db=db, env=env)
    assert_one_error_line(
        result,
        "error: antmorph view cannot open a window on display :9999 (X11: Failed to open "
        "display :9999); use `antmorph render RUN -o walk.mp4` instead",
    )


def test_user_errors_are_one_line(db, tmp_path):
    for args, message in (
        (["--size", "161x120"], "even numbers"),
        (["-o", str(tmp_path / "walk.avi")], "name a .mp4 or .gif file"),
        (["--morphology", "FL-9"], "ankle length of FL must be in (0, 2.0], got 9.0"),
        (["--morphology", "FL-9x"], "unknown morphology"),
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
        "import sys, antmorph.evolution.loop, antmorph.evolution.evaluation, antmorph.exec, "
        "antmorph.cli; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('OpenGL', 'imageio', "
        "'imageio_ffmpeg', 'glfw') or m.startswith('antmorph.render')))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=without(*GL_ENV)
    )
    assert result.stdout.strip() == "[]", result.stdout + result.stderr
