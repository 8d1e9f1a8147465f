"""Progress of long commands, for a person at a terminal and for a log file alike.

``progress_reporter(total, start, label, fields=...)`` gives a :class:`Reporter`: ``update()``
after each unit of work (a generation, a body's episodes), ``note()`` for events (a merge),
``warn()``, and ``summary()`` for the last line. How it shows is the user's ``--log-format``:

- ``bar`` (``auto`` on a terminal): one live line that fits the terminal's width: fields are
  dropped, least important first, before anything is cut, so ETA and names survive 80 columns;
- ``text`` (``auto`` otherwise: nohup, ``> log 2>&1``, CI): one plain, timestamped line per
  update, flushed at once, so a run of weeks leaves a per-generation record;
- ``json``: the same fields as JSON lines (``event``: progress, note, warning, finished …);

and ``--quiet`` keeps only warnings and the summary. The summary is printed whole, never cut
to the terminal's width. Everything goes to stderr: stdout stays for a command's data.

Generations are numbered from 0, as they are stored and as every command prints them
(docs/training.md, "How generations are numbered"): a log line of ``numbered`` units names the
last one done and the count, ``generation 23 done (24/24)``, so that the number a log line
names is the one ``show``, ``evaluate`` and ``render --generation`` use; the bar shows the
count alone (``24/24``: two numbers a unit apart side by side read as a mistake).

A reporter about one run (``for_run``) names it the same way in every line, bar and event:
``run 3 (big)``, its id and its current name, and JSON events carry ``run_id`` and ``name``.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import IO, Any

from rich.console import Console
from rich.live import Live
from rich.text import Text

from antmorph import interrupts
from antmorph.cli.options import SPELLING, is_terminal
from antmorph.errors import spelled
from antmorph.text import printable, printable_json

LOG_FORMATS = ("auto", "bar", "text", "json")
MIN_BAR = 10  # the narrowest bar worth drawing
MAX_BAR = 40


@dataclass(frozen=True)
class Field:
    """One value a reporter shows: ``update(**{key: value})``.

    ``label`` names it in the bar and the text lines (``"steps/s"``), ``fmt`` formats it, and
    ``keep`` ranks it on a narrow terminal: fields with a lower ``keep`` are dropped first.
    ``suffix`` puts the label after the value (``5200 steps/s``).
    """

    key: str
    label: str
    fmt: str = "{}"
    keep: int = 0
    suffix: bool = False

    def show(self, value: Any) -> str:
        text = "-" if value is None else self.fmt.format(value)
        return f"{text} {self.label}" if self.suffix else f"{self.label} {text}"


@contextlib.contextmanager
def progress_reporter(
    total: int,
    start: int = 0,
    label: str = "",
    *,
    fields: Sequence[Field] = (),
    unit: str = "generation",
    log_format: str = "auto",
    quiet: bool = False,
    stream: IO[str] | None = None,
    every_s: float = 0.0,
    numbered: bool = False,
) -> Iterator[Reporter]:
    """A reporter for ``total`` units of which ``start`` are done, shown as ``log_format`` asks.

    ``every_s`` spaces text and JSON lines at least that far apart (for fast units such as
    episodes); the last unit is always reported. ``numbered``: the units have numbers from 0
    (generations), and lines name the last one done: text ``generation 23 done (24/24)``, JSON
    ``"generation": 23, "done": 24, "total": 24``; the bar shows 24/24.
    """
    stream = stream or sys.stderr
    if log_format not in LOG_FORMATS:
        raise ValueError(f"unknown log format {log_format!r}; choose from {', '.join(LOG_FORMATS)}")
    if log_format == "auto":
        log_format = "bar" if is_terminal(stream) else "text"
    reporter = Reporter(
        total, start, label, fields, unit, log_format, quiet, stream, every_s, numbered=numbered
    )
    with reporter._live():
        yield reporter


class Reporter:
    """What ``progress_reporter`` yields; see the module docstring."""

    def __init__(
        self,
        total: int,
        start: int,
        label: str,
        fields: Sequence[Field],
        unit: str,
        log_format: str,
        quiet: bool,
        stream: IO[str],
        every_s: float,
        *,
        numbered: bool = False,
    ) -> None:
        self.total, self.start, self.label = total, start, printable(label)  # a run's name
        self.fields, self.unit, self.log_format = tuple(fields), unit, log_format
        self.quiet, self.stream, self.every_s = quiet, stream, every_s
        self.completed = start
        self.values: dict[str, Any] = {}
        self._began = time.monotonic()
        self._updated = self._began
        self._last_line = -math.inf
        self._remaining: float | None = None
        self._console = Console(file=stream, highlight=False)
        self._display: Live | None = None
        self.numbered = numbered
        self.run: tuple[int, str] | None = None  # the run the lines are about: id, name

    # -- what commands call --------------------------------------------------------------------

    def for_run(self, run_id: int, name: str, doing: str = "") -> None:
        """The lines from here on are about run ``run_id``, now called ``name`` (called again
        after a rename, from the next line on): labelled ``run 3 (big)``, or with what is done
        to it, ``evaluate run 3 (big)``; JSON events carry ``run_id`` and ``name``."""
        self.run = (run_id, printable(name))
        self.label = " ".join(filter(None, (doing, run_label(*self.run))))

    def update(
        self,
        completed: int,
        *,
        total: int | None = None,
        remaining_s: float | None = None,
        **values: Any,
    ) -> None:
        """``completed`` units are done (of a new ``total``, when the work turns out larger or
        smaller); ``values`` for the fields (missing ones keep theirs). ``remaining_s`` is the
        command's own estimate of the time left, for units of very unequal size (a study's
        tasks); without it the ETA assumes every unit costs the same. A Ctrl-C or SIGTERM that
        a finalizer swallowed is raised here (``interrupts.safe_point``): a progress update comes
        after a commit, where a command stops cleanly."""
        interrupts.safe_point()
        unknown = set(values) - {f.key for f in self.fields}
        if unknown:
            raise TypeError(f"no such progress fields: {', '.join(sorted(unknown))}")
        if total is not None:
            self.total = total
        self.completed = completed
        self.values.update(values)
        self._remaining = remaining_s
        self._updated = time.monotonic()
        if self.quiet or self.log_format == "bar":
            if self._display is not None:
                self._display.refresh()
            return
        if self._updated - self._last_line < self.every_s and completed < self.total:
            return
        self._last_line = self._updated
        if self.log_format == "json":
            self._json("progress", **self._count(), **self._data())
        else:
            self._text(self._progress_text())

    def note(self, message: str, *, event: str = "note", **data: Any) -> None:
        """An event worth its own line (a merge, non-finite fitness values)."""
        if not self.quiet:
            self._event(message, event, data)

    def warn(self, message: str) -> None:
        """A warning: shown even with ``--quiet``."""
        message = spelled(message, SPELLING)
        if self.log_format == "json":
            self._json("warning", message=message)
        else:
            self._event(f"warning: {message}", "warning", {})

    def summary(self, message: str, *, event: str = "finished", **data: Any) -> None:
        """The last line (what was done, what to do next): whole, whatever the width."""
        self._event(message, event, data, whole=True)

    # -- how it shows --------------------------------------------------------------------------

    def _event(self, message: str, event: str, data: dict[str, Any], whole: bool = False):
        if self.log_format == "json":
            self._json(event, message=message, **data)
            return
        message = printable(message)  # names in it as they read, no escape sequence
        if self.log_format == "text" and not whole:
            self._text(message)
        elif self._display is not None:
            if not whole and event != "warning" and self.label:  # a note names its run
                message = f"{self.label} {message}"
            self._display.console.print(Text(message), soft_wrap=True)
        else:
            print(message, file=self.stream, flush=True)

    def _text(self, message: str) -> None:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        prefix = f"{stamp} {self.label}" if self.label else stamp
        print(f"{prefix} {message}", file=self.stream, flush=True)

    def _json(self, event: str, **data: Any) -> None:
        now = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
        record = {"time": now, "event": event, "label": self.label, **self._run_keys(), **data}
        line = printable_json(json.dumps(_finite(record), ensure_ascii=False))
        print(line, file=self.stream, flush=True)

    def _progress_text(self) -> str:
        shown = [f.show(self.values.get(f.key)) for f in self.fields]
        elapsed, eta = self._times()
        count = f"{self.unit} {self.completed}/{self.total}"
        if self._last() is not None:
            count = f"{self.unit} {self._last()} done ({self.completed}/{self.total})"
        return " ".join([count, *shown, f"elapsed {_clock(elapsed)}", f"eta {_clock(eta)}"])

    def _last(self) -> int | None:
        """The number of the last unit done, for numbered units (from 0), once one is done."""
        return self.completed - 1 if self.numbered and self.completed > 0 else None

    def _run_keys(self) -> dict[str, Any]:
        return {} if self.run is None else {"run_id": self.run[0], "name": self.run[1]}

    def _count(self) -> dict[str, Any]:
        if not self.numbered:
            return {self.unit: self.completed, "total": self.total}
        return {self.unit: self._last(), "done": self.completed, "total": self.total}

    def _data(self) -> dict[str, Any]:
        elapsed, eta = self._times()
        values = {f.key: self.values.get(f.key) for f in self.fields}
        return {**values, "elapsed_s": round(elapsed, 1), "eta_s": _round(eta)}

    def _times(self) -> tuple[float, float | None]:
        """Seconds since this reporter began, and to the end at the rate seen so far."""
        now = time.monotonic()
        elapsed = now - self._began
        done = self.completed - self.start
        if self.completed >= self.total:
            return elapsed, 0.0
        if self._remaining is not None:
            return elapsed, max(0.0, self._remaining - (now - self._updated))
        if done <= 0:
            return elapsed, None
        at_update = (self._updated - self._began) / done * (self.total - self.completed)
        return elapsed, max(0.0, at_update - (now - self._updated))

    @contextlib.contextmanager
    def _live(self) -> Iterator[None]:
        if self.log_format != "bar" or self.quiet:
            yield
            return
        with Live(
            get_renderable=self._bar,
            console=self._console,
            refresh_per_second=2,
            transient=False,
            redirect_stdout=False,
            redirect_stderr=False,
        ) as display:
            self._display = display
            try:
                yield
            finally:
                display.refresh()
                self._display = None
        if not self._console.is_terminal:  # a live display drawn once leaves its line open
            self._console.line()

    def _bar(self) -> Text:
        elapsed, eta = self._times()
        parts = [(f.show(self.values.get(f.key)), f.keep) for f in self.fields]
        return bar_line(
            self.label,
            self.completed,
            self.total,
            parts,
            _clock(elapsed),
            _clock(eta),
            width=self._console.width,
        )


def run_label(run_id: int, name: str) -> str:
    """How progress names a run, as the summaries do: ``run 3 (big)``."""
    return f"run {run_id} ({name})"


def bar_line(
    label: str,
    completed: int,
    total: int,
    parts: Sequence[tuple[str, int]],
    elapsed: str,
    eta: str,
    *,
    width: int,
) -> Text:
    """The bar's one line at ``width`` columns: label, bar, count, fields, elapsed, ETA.

    The count and the ETA always stay. A label longer than a third of the line (a run's long
    name) is cut to that third first, with an ellipsis, so that the mean and the rules stay at
    80 columns; then fields go from the lowest ``keep`` up
    (elapsed first of all), then the bar; a label that still does not fit is cut last.
    """
    count, eta_text, elapsed_text = f"{completed}/{total}", f"eta {eta}", elapsed
    kept = list(range(len(parts)))
    show_elapsed, show_bar = True, True

    def length() -> int:
        pieces = [label, count, *(parts[i][0] for i in kept), eta_text]
        if show_elapsed:
            pieces.append(elapsed_text)
        pieces = [p for p in pieces if p]
        return sum(map(len, pieces)) + 2 * (len(pieces) - 1) + (MIN_BAR + 2 if show_bar else 0)

    by_keep = sorted(kept, key=lambda i: (parts[i][1], -i))
    if length() > width and len(label) > width // 3:
        label = _cut(label, width // 3)
    if length() > width:
        show_elapsed = False
    while length() > width and by_keep:
        kept.remove(by_keep.pop(0))
    if length() > width:
        show_bar = False
    if length() > width and label:
        label = _cut(label, max(1, len(label) - (length() - width)))
    line = Text()
    if label:
        line.append(label, style="bold")
        line.append("  ")
    if show_bar:
        size = min(MAX_BAR, MIN_BAR + max(0, width - length()))
        filled = round(size * completed / total) if total else size
        done_style = "bar.finished" if completed >= total else "bar.complete"
        line.append("━" * filled, style=done_style)
        line.append("━" * (size - filled), style="bar.back")
        line.append("  ")
    line.append(count, style="progress.download")
    for i in kept:
        line.append("  " + parts[i][0])
    if show_elapsed:
        line.append("  " + elapsed_text, style="progress.elapsed")
    line.append("  " + eta_text, style="progress.remaining")
    return line


def _cut(text: str, room: int) -> str:
    """``text`` in ``room`` characters, its end an ellipsis where it is cut."""
    return text if len(text) <= room else text[: room - 1] + "…"


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "-:--:--"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 1)


def _finite(record: dict[str, Any]) -> dict[str, Any]:
    """JSON has no NaN: a non-finite number is null; the rest keep six significant digits (a
    log line is for watching a run; the database keeps every value exactly)."""
    return {k: _json_number(v) if isinstance(v, float) else v for k, v in record.items()}


def _json_number(value: float) -> float | None:
    return float(f"{value:.6g}") if math.isfinite(value) else None
