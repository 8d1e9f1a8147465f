"""Recorded episodes to a video, a GIF or a folder of PNGs; several bodies side by side.

Bodies are drawn in lock-step, one tile each, and every composed frame goes straight to the
writer, so memory does not grow with the episode (GIF aside: Pillow assembles it at the end,
from frames kept as one byte a pixel). A body whose episode ended early holds its last frame
while the others go on.

A GIF is small by default: quarter-size tiles, every fourth step, and one palette of
GIF_COLORS made from the first frame without dithering. Per-frame palettes with
Floyd–Steinberg dithering (Pillow's own conversion) cost 0.17–0.18 bytes a pixel here, the
shared palette 0.11–0.12; the tiles and the step do the rest: the demo's 1,000 steps on two
bodies went from 34.5 MB (501 frames of 1280x480) to 4.5 MB (251 of 640x240); an MP4 of the
first's frames is 2.3 MB.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from antmorph.env import CONTROL_TIMESTEP
from antmorph.errors import ConfigError
from antmorph.render.offscreen import SHADOWS, Offscreen
from antmorph.render.recording import Recording, frame_steps
from antmorph.render.scene import fixed_camera, tracking_camera, visual_model

if TYPE_CHECKING:
    import PIL.Image

EVERY = 2
"""Draw every other control step: 1,000 steps give 500 frames, ~30 frames per simulated second."""

SIZE = (640, 480)
"""Width, height of one body's tile."""

GIF_EVERY = 4
"""A GIF draws every fourth step by default: ~15 frames per simulated second."""

GIF_SIZE = (320, 240)
"""A GIF's tile by default: a quarter of a video's pixels."""

GIF_COLORS = 128
"""Colours of a GIF's one palette: the floor's shading bands a little, the text stays sharp."""

VIDEO_SUFFIXES = (".mp4",)
GIF_SUFFIX = ".gif"
CAMERAS = ("track", "fixed")
"""track: follows the ant from the side; fixed: a still camera that frames the whole path."""

MP4_QUALITY = 7
"""imageio-ffmpeg's 0-10 scale: 7 keeps the grid lines crisp at a few hundred kB per minute."""

FINAL_DIGITS = 4
"""Decimals of the final score on the last frame."""

ProgressCallback = Callable[[int, int], None]
"""Called with (frames written, frames in all) after each frame."""


def default_fps(every: int = EVERY) -> int:
    """The frame rate that plays the episode in real time."""
    return max(1, round(1.0 / (CONTROL_TIMESTEP * every)))


def defaults(path: str | Path) -> tuple[tuple[int, int], int]:
    """The tile size and frame step a file of this name gets when none is asked for: a GIF's
    smaller ones (GIF_SIZE, GIF_EVERY), a video's or a folder's SIZE and EVERY."""
    is_gif = Path(path).suffix.lower() == GIF_SUFFIX
    return (GIF_SIZE, GIF_EVERY) if is_gif else (SIZE, EVERY)


def render_video(
    recordings: Sequence[Recording],
    path: str | Path,
    *,
    size: tuple[int, int] | None = None,
    every: int | None = None,
    fps: int | None = None,
    camera: str = "track",
    shadows: bool = SHADOWS,
    progress: ProgressCallback | None = None,
) -> Path:
    """Write the episodes as one video (``.mp4``), GIF (``.gif``) or PNG folder; its path.
    ``size`` (of each body's tile) and ``every`` (the step between frames): by default the
    format's (:func:`defaults`)."""
    path = Path(path)
    default_size, default_every = defaults(path)
    size, every = size or default_size, every or default_every
    width, height = check_size(size)
    if camera not in CAMERAS:
        raise ConfigError(f"unknown camera {camera!r}; choose from {', '.join(CAMERAS)}")
    columns = math.ceil(math.sqrt(len(recordings)))
    rows = math.ceil(len(recordings) / columns)
    schedules = [frame_steps(r.steps, every) for r in recordings]
    n_frames = max(len(s) for s in schedules)
    writer = _open_writer(path, fps or default_fps(every))
    renderers: list[Offscreen] = []
    try:
        for recording in recordings:
            renderers.append(
                Offscreen(visual_model(recording.morphology), width, height, shadows=shadows)
            )
        cameras = [
            tracking_camera(r.model)
            if camera == "track"
            else fixed_camera(rec.qpos[:, :2], width / height)
            for r, rec in zip(renderers, recordings)
        ]
        canvas = np.zeros((rows * height, columns * width, 3), dtype=np.uint8)
        for frame in range(n_frames):
            for k, (renderer, recording, schedule) in enumerate(
                zip(renderers, recordings, schedules)
            ):
                step = schedule[min(frame, len(schedule) - 1)]
                tile = renderer.render(recording.qpos[step], cameras[k], overlay(recording, step))
                row, column = divmod(k, columns)
                canvas[row * height : (row + 1) * height, column * width : (column + 1) * width] = (
                    tile
                )
            writer.append(canvas)
            if progress is not None:
                progress(frame + 1, n_frames)
    except BaseException:
        writer.abort()
        raise
    else:
        writer.close()
    finally:
        for renderer in renderers:
            renderer.close()
    return path


def overlay(recording: Recording, step: int, *, score: bool = True) -> tuple[str, str]:
    """The text of a tile: body (and task), step, distance walked, score so far; on the last
    step the final score to FINAL_DIGITS, as the command prints it (and evaluate stores it)."""
    last = step == recording.steps - 1
    ended = last and recording.steps < recording.max_steps
    labels = [f"{recording.morphology.name}", "step", "distance"]
    values = [
        f"{recording.task}",
        f"{step + 1} / {recording.max_steps}" + ("  (fell)" if ended else ""),
        f"{_signed_zero(recording.distance[step], 2):+.2f} m",
    ]
    if score and last:
        labels.append("final score")
        values.append(f"{_signed_zero(recording.outcome.fitness, FINAL_DIGITS):.{FINAL_DIGITS}f}")
    elif score:
        labels.append("score")
        values.append(f"{_signed_zero(recording.score[step], 1):.1f}")
    return "\n".join(labels), "\n".join(values)


def _signed_zero(value: float, digits: int) -> float:
    """Round, and drop the sign of a zero, so that a standing ant reads 0.00, not -0.00."""
    return round(float(value), digits) + 0.0


def check_size(size: tuple[int, int]) -> tuple[int, int]:
    width, height = (int(x) for x in size)
    if not (16 <= width <= 4096 and 16 <= height <= 4096) or width % 2 or height % 2:
        raise ConfigError(
            f"frame size must be even numbers from 16 to 4096 (video encoders need even sizes), "
            f"got {width}x{height}"
        )
    return width, height


class _Writer:
    """Frames to a file or folder; ``abort`` removes what an interrupted write left."""

    def __init__(self, path: Path, fps: int) -> None:
        self.path, self.fps, self.count = path, fps, 0

    def append(self, frame: np.ndarray) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def abort(self) -> None:
        self.close()
        if self.path.is_file():
            self.path.unlink()


class _VideoWriter(_Writer):
    def __init__(self, path: Path, fps: int) -> None:
        super().__init__(path, fps)
        import imageio.v2 as imageio

        # macro_block_size=1: keep the exact size (even sizes suffice for yuv420p).
        self._writer = imageio.get_writer(
            path,
            fps=fps,
            codec="libx264",
            quality=MP4_QUALITY,
            macro_block_size=1,
            pixelformat="yuv420p",
        )

    def append(self, frame: np.ndarray) -> None:
        self._writer.append_data(frame)
        self.count += 1

    def close(self) -> None:
        self._writer.close()


class _GifWriter(_Writer):
    """Every frame mapped, as it comes, onto one palette made from the first (GIF_COLORS, no
    dithering: a dithered frame's noise changes from frame to frame and defeats LZW), and kept
    at one byte a pixel until Pillow writes them all."""

    def __init__(self, path: Path, fps: int) -> None:
        super().__init__(path, fps)
        self._frames: list = []
        self._palette: PIL.Image.Image | None = None

    def append(self, frame: np.ndarray) -> None:
        from PIL import Image

        image = Image.fromarray(frame)
        if self._palette is None:
            self._palette = image.quantize(
                GIF_COLORS, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
            )
        self._frames.append(image.quantize(palette=self._palette, dither=Image.Dither.NONE))
        self.count += 1

    def close(self) -> None:
        if self._frames:
            first, *rest = self._frames
            # GIF delays are whole centiseconds; loop=0 repeats for ever.
            first.save(
                self.path,
                format="GIF",
                save_all=True,
                append_images=rest,
                duration=1000.0 / self.fps,
                loop=0,
                optimize=False,
            )
            self._frames = []

    def abort(self) -> None:
        self._frames = []
        super().abort()


class _FolderWriter(_Writer):
    def __init__(self, path: Path, fps: int) -> None:
        super().__init__(path, fps)
        path.mkdir(parents=True, exist_ok=True)

    def append(self, frame: np.ndarray) -> None:
        import imageio.v3 as iio

        iio.imwrite(self.path / f"{self.count:05d}.png", frame)
        self.count += 1

    def abort(self) -> None:
        pass  # frames written so far are kept: they are whole files


def _open_writer(path: Path, fps: int) -> _Writer:
    suffix = path.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        path.parent.mkdir(parents=True, exist_ok=True)
        return _VideoWriter(path, fps)
    if suffix == GIF_SUFFIX:
        path.parent.mkdir(parents=True, exist_ok=True)
        return _GifWriter(path, fps)
    if suffix == "" or path.is_dir():
        return _FolderWriter(path, fps)
    raise ConfigError(
        f"cannot write {path.name!r}: name a .mp4 or .gif file, or a folder for PNG frames"
    )
