"""Progress for people and for log files: one plain line per generation when stderr is not a
terminal, JSON lines, --quiet, a bar that fits 80 columns, a final line that is never cut."""

from __future__ import annotations

import io
import json
import re
import subprocess
from pathlib import Path

import pytest
from conftest import antmorph_here

from antmorph.cli.progress import Field, bar_line, progress_reporter

LONG_NAME = "a-run-name-long-enough-that-an-eighty-column-line-could-never-hold-it-whole"
TINY = [
    "run",
    "--generations",
    "3",
    "--popsize",
    "2",
    "--episode-steps",
    "20",
    "--set",
    "n_rules=16",
    "--merge-at",
    "2",
    "--executor",
    "serial",
    "--name",
    LONG_NAME,
]
LINE = re.compile(
    rf"^\d{{4}}-\d\d-\d\d \d\d:\d\d:\d\d run 1 \({LONG_NAME}\) "
    r"generation (\d) done \((\d)/3\) mean \S+ max \S+ rules \d+ \d+ steps/s "
    r"elapsed \d+:\d\d:\d\d eta \d+:\d\d:\d\d$"
)  # every line names the run by id and name (before: by its preset, `demo generation 0 done`)


def antmorph(*args: str, db: Path, **env: str) -> subprocess.CompletedProcess:
    """In this process (tests/conftest.py); stderr is not a terminal there either."""
    return antmorph_here(*args, db=db, env=env, check=True)


def test_a_log_file_gets_one_line_per_generation_and_the_whole_last_line(tmp_path):
    stderr = antmorph(*TINY, db=tmp_path / "runs.db").stderr.splitlines()
    progress = [LINE.match(line) for line in stderr]
    assert [(int(m[1]), int(m[2])) for m in progress if m] == [(0, 1), (1, 2), (2, 3)], stderr
    # generations are numbered from 0 as stored: --merge-at 2 merges after generation 1
    assert any(line.endswith(") merge after generation 1: 16 → 8 rules") for line in stderr)
    assert stderr[-1].startswith(f"run 1 ({LONG_NAME}) finished in ")
    assert "next: antmorph evaluate 1 --protocol quick" in stderr[-1]  # a tiny run: not paper
    assert len(stderr) == 5


def test_json_lines_carry_the_same_fields(tmp_path):
    stderr = antmorph(*TINY, "--log-format", "json", db=tmp_path / "runs.db").stderr
    records = [json.loads(line) for line in stderr.splitlines()]
    progress = [r for r in records if r["event"] == "progress"]
    assert [(r["generation"], r["done"]) for r in progress] == [(0, 1), (1, 2), (2, 3)]
    for record in progress:
        assert {
            "time",
            "label",
            "total",
            "mean",
            "max",
            "rules",
            "steps_per_s",
            "elapsed_s",
            "eta_s",
        } <= set(record)
        assert record["total"] == 3 and isinstance(record["mean"], float)
    assert [(r["generation"], r["rules_after"]) for r in records if r["event"] == "merge"] == [
        (1, 8)
    ]
    assert records[-1]["event"] == "finished" and records[-1]["name"] == LONG_NAME


def test_quiet_keeps_only_the_last_line(tmp_path):
    stderr = antmorph(*TINY, "--quiet", db=tmp_path / "runs.db").stderr.splitlines()
    assert len(stderr) == 1 and stderr[0].startswith(f"run 1 ({LONG_NAME}) finished")


def test_the_bar_fits_80_columns_and_the_last_line_is_whole(tmp_path):
    stderr = antmorph(*TINY, "--log-format", "bar", db=tmp_path / "runs.db", COLUMNS="80").stderr
    lines = stderr.splitlines()
    bar = [line for line in lines if "3/3" in line]
    assert bar and all(len(line) <= 80 for line in bar), lines
    assert "eta 0:00:00" in bar[-1] and "mean" in bar[-1] and "rules" in bar[-1]
    assert "3/3  mean" in bar[-1] and "generation 2" not in bar[-1]  # the count alone
    assert lines[-1].startswith(f"run 1 ({LONG_NAME}) finished")


FIELDS = [("mean -1234.5", 3), ("max 2345.6", 1), ("rules 12288", 2), ("5200 steps/s", 0)]


@pytest.mark.parametrize("width", [200, 120, 100, 80, 60, 40, 30])
@pytest.mark.parametrize("label", ["demo", "evolve-merge-s1-20261216-131500-with-a-long-tail"])
def test_bar_lines_fit_any_width_dropping_the_least_important_first(width, label):
    line = bar_line(label, 1200, 1600, FIELDS, "12:34:56", "4:11:52", width=width).plain
    assert len(line) <= width, (width, line)
    assert "1200/1600" in line and "eta 4:11:52" in line
    shown = [text for text, _ in FIELDS if text in line]
    by_keep = [text for text, _ in sorted(FIELDS, key=lambda f: -f[1])]
    assert by_keep[: len(shown)] == [t for t in by_keep if t in shown]  # lowest keep go first
    if width >= 120 and label == "demo":
        assert "12:34:56" in line and len(shown) == 4


def test_text_reporter_spacing_and_nonfinite_values():
    stream = io.StringIO()
    fields = [Field("mean", "mean", "{:.1f}"), Field("rate", "episodes/s", "{:.1f}", suffix=True)]
    with progress_reporter(
        5, 0, "eval", fields=fields, unit="episode", log_format="text", stream=stream, every_s=60
    ) as reporter:
        for done in range(1, 6):
            reporter.update(done, mean=float(done), rate=2.0)
        reporter.note("a body done")
    reporter.summary("evaluated 5 episodes")
    lines = stream.getvalue().splitlines()
    assert len(lines) == 4  # the first update, the last (always), the note, the summary
    assert "eval episode 1/5 mean 1.0 2.0 episodes/s" in lines[0]
    assert "episode 5/5" in lines[1] and "eta 0:00:00" in lines[1]
    assert lines[-1] == "evaluated 5 episodes"  # the summary is not stamped: it is the result
    stream = io.StringIO()
    with progress_reporter(2, 0, "x", fields=fields, log_format="json", stream=stream) as reporter:
        reporter.update(1, mean=float("nan"))
    record = json.loads(stream.getvalue())
    assert record["mean"] is None and record["generation"] == 1
    with pytest.raises(TypeError, match="no such progress fields"):
        reporter.update(2, colour=1)


def test_a_command_that_knows_its_remaining_time_overrides_the_per_unit_eta(monkeypatch):
    """On a clock that moves one second a reading (no machine's speed in the verdict): 42 units
    left at a unit's rate would be a minute or so; the study's own estimate says an hour."""
    import itertools

    from antmorph.cli import progress

    clock = itertools.count(1000.0, 1.0)
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    stream = io.StringIO()
    with progress_reporter(43, 0, "study", unit="task", log_format="json", stream=stream) as r:
        r.update(1)  # one unit of 43 done at once: a per-unit ETA would be small
        r.update(2, remaining_s=3600.0)  # the study weighs its tasks by planned steps
    first, second = (json.loads(line) for line in stream.getvalue().splitlines())
    assert first["eta_s"] < 600
    assert 3590 <= second["eta_s"] <= 3600
