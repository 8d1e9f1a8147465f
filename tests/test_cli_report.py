"""evaluate → report → compare through the real CLI on tiny real runs: resumable evaluation,
protocol columns that partial checks never touch, figures a paper would print."""

from __future__ import annotations

import base64
import colorsys
import io
import json
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import antmorph_here, assert_one_error_line
from matplotlib import image
from matplotlib.colors import to_hex, to_rgb

pytestmark = pytest.mark.xdist_group("test_cli_report")  # `trained`, built once

RUN = [
    "--preset",
    "demo",
    "--generations",
    "3",
    "--popsize",
    "6",
    "--episode-steps",
    "40",
    "--merge-at",
    "2",
    "--executor",
    "serial",
]
TINY = [
    "--protocol",
    "tiny",
    "--morphologies",
    "standard,FL-0.35,BR-0.39,FL+BR-0.37",
    "--episodes",
    "2",
    "--episode-steps",
    "40",
]
LONG = [
    "--protocol",
    "long",
    "--morphologies",
    "standard,FL-0.35,BR-0.39",
    "--episodes",
    "100",
    "--episode-steps",
    "60",
    "--executor",
    "serial",
]
DATA = Path(__file__).parent / "data"


def antmorph(*args: str, db: Path, check: bool = True) -> subprocess.CompletedProcess:
    """In this process (tests/conftest.py), tables 160 columns wide; the evaluation killed
    halfway is the one real process."""
    return antmorph_here(*args, db=db, check=check, columns=160)


def stored_episodes(db: Path) -> list[tuple]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as connection:
        return connection.execute(
            "SELECT morphology, task, episode, score, alive, progress, electricity, "
            "joints_at_limit, feet_collision, steps FROM evaluations "
            "ORDER BY morphology, task, episode"
        ).fetchall()


def count_episodes(db: Path) -> int:
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as connection:
            return connection.execute("SELECT count(*) FROM evaluations").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """Three seeds of one model and one run of another, trained once for the module."""
    db = tmp_path_factory.mktemp("trained") / "runs.db"
    for seed in (1, 2, 3):
        antmorph("run", *RUN, "--seed", str(seed), "--name", f"three-{seed}", db=db)
    antmorph("run", *RUN, "--generations", "4", "--seed", "1", "--name", "four", db=db)
    return db


def copy_of(db: Path, directory: Path) -> Path:
    """A consistent copy of the trained database (SQLite's backup API: WAL content included)."""
    directory.mkdir(parents=True, exist_ok=True)
    target = directory / "runs.db"
    with sqlite3.connect(db) as source, sqlite3.connect(target) as copy:
        source.backup(copy)
    return target


@pytest.mark.e2e
@pytest.mark.slow
def test_evaluation_killed_halfway_continues_to_what_one_pass_stores(trained, tmp_path):
    straight = copy_of(trained, tmp_path / "straight")
    killed = copy_of(trained, tmp_path / "killed")
    antmorph("evaluate", "three-1", *LONG, db=straight)
    process = subprocess.Popen(
        [sys.executable, "-m", "antmorph", "evaluate", "three-1", *LONG, "--db", str(killed)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.time() + 300
    while count_episodes(killed) < 100:  # the first chunk is committed
        assert process.poll() is None and time.time() < deadline
        time.sleep(0.01)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert 100 <= count_episodes(killed) < 300, "the kill missed the middle of the evaluation"
    half = json.loads(
        antmorph("report", "three-1", "--protocol", "long", "--json", db=killed).stdout
    )
    assert half["rows"][0]["runs"] == []
    assert "evaluation incomplete" in half["rows"][0]["left_out"][0]["reason"]
    resumed = antmorph("evaluate", "three-1", *LONG, db=killed)
    assert "300 of 300" in resumed.stdout
    assert stored_episodes(killed) == stored_episodes(straight)
    exports = [
        json.loads(antmorph("export", "three-1", "--content-only", db=db).stdout)
        for db in (straight, killed)
    ]
    assert exports[0] == exports[1]  # two `evaluate` calls export as one
    tables = [
        json.loads(antmorph("report", "--protocol", "long", "--json", db=db).stdout)["rows"]
        for db in (straight, killed)
    ]
    assert tables[0] == tables[1]
    again = antmorph("evaluate", "three-1", *LONG, db=killed)
    assert "(0 computed now)" in again.stdout and count_episodes(killed) == 300


@pytest.mark.slow
def test_partial_checks_never_change_the_protocol_columns(trained, tmp_path):
    db = copy_of(trained, tmp_path)
    antmorph("evaluate", "three-1", "three-2", "three-3", "four", *TINY, db=db)
    before = json.loads(antmorph("report", "--protocol", "tiny", "--json", db=db).stdout)
    antmorph("evaluate", "three-1", "--morphologies", "0.4/0.4/0.38/0.4", "--episodes", "2", db=db)
    antmorph(
        "evaluate",
        "three-2",
        "--protocol",
        "tiny-short",
        "--morphologies",
        "standard",
        "--episodes",
        "1",
        "--episode-steps",
        "10",
        db=db,
    )
    after = json.loads(antmorph("report", "--protocol", "tiny", "--json", db=db).stdout)
    strip = [{k: v for k, v in row.items() if k not in ("runs",)} for row in after["rows"]]
    assert strip == [{k: v for k, v in row.items() if k not in ("runs",)} for row in before["rows"]]
    for old, new in zip(before["rows"], after["rows"]):
        assert [r["per_body"] for r in old["runs"]] == [r["per_body"] for r in new["runs"]]
    labels = [row["label"] for row in after["rows"]]
    assert labels == ["demo* · 3 gen", "demo* · 4 gen"]
    assert [len(row["runs"]) for row in after["rows"]] == [3, 1]
    text = antmorph("report", "--protocol", "tiny", db=db).stdout
    assert "FL0.4-FR0.4-BL0.38-BR0.4" in text and "tiny-short" in text  # shown apart
    # Under the paper's protocol: 0.4/0.4/0.38/0.4 is BL-0.38 and those 2 episodes of 1,000
    # steps are the paper's own, so they count towards it, and the run is marked incomplete.
    paper = json.loads(antmorph("report", "--json", db=db).stdout)
    assert all(not row["runs"] for row in paper["rows"])
    reasons = {
        item["run"]["name"]: item["reason"] for row in paper["rows"] for item in row["left_out"]
    }
    assert reasons == {
        "three-1": "evaluation incomplete (2 of 3,100 episodes)",
        "three-2": "not evaluated under 'paper'",
        "three-3": "not evaluated under 'paper'",
        "four": "not evaluated under 'paper'",
    }


@pytest.mark.slow
@pytest.mark.render
def test_report_figures_are_real_pictures(trained, tmp_path):
    db = copy_of(trained, tmp_path)
    antmorph("evaluate", "three-1", "three-2", "three-3", "four", *TINY, db=db)
    plots = tmp_path / "plots"
    shown = antmorph("report", "--protocol", "tiny", "--plots", str(plots), db=db).stdout
    names = sorted(p.name for p in plots.glob("*.png"))
    assert {"novel_score_boxes.png", "score_vs_reduction.png", "training_curves.png"} <= set(names)
    assert any(name.startswith("rule_strips_run") for name in names)
    strips = [name for name in names if name.startswith("filmstrip_")]
    assert len(strips) == 2  # one per model: standard body and the run's worst, 8 frames each
    for path in plots.glob("*.png"):
        pixels = image.imread(path)
        expected = (480, 2560) if path.name in strips else (900, 1600)  # 200 dpi figures
        assert pixels.shape[0] >= expected[0] and pixels.shape[1] >= expected[1], path.name
        assert np.std(pixels[..., :3]) > 0.01, f"{path.name} is blank"
        assert f"wrote {path}" in shown
    pdfs = tmp_path / "pdf"
    antmorph("report", "--protocol", "tiny", "--plots", str(pdfs), "--format", "pdf", db=db)
    assert all(p.read_bytes()[:4] == b"%PDF" for p in pdfs.glob("*.pdf"))
    assert len(list(pdfs.glob("*.pdf"))) == len(names) - len(strips)


def test_a_schema_1_evaluation_is_kept_and_shown_apart(tmp_path):
    db = tmp_path / "old.db"
    shutil.copy(DATA / "schema1.sqlite", db)
    refused = antmorph("report", db=db, check=False)
    assert refused.returncode == 1 and "antmorph db upgrade" in refused.stderr
    antmorph("db", "upgrade", db=db)
    data = json.loads(antmorph("report", "--json", db=db).stdout)
    runs = {item["run"]["name"]: item for row in data["rows"] for item in row["left_out"]}
    assert set(runs) == {"heb-s3", "static-s1", "heb-s3-8rules"}
    old = runs["heb-s3"]["run"]["other_evaluations"]
    assert set(old) == {"before schema 2 · steps not recorded · gen 3"}
    assert set(old["before schema 2 · steps not recorded · gen 3"]) == {
        "standard",
        "FL-0.35",
        "FL0.4-FR0.4-BL0.38-BR0.4",
    }


def test_evaluate_user_errors_are_one_line(trained, tmp_path):
    db = copy_of(trained, tmp_path)
    before = db.read_bytes()
    for args in (
        ("evaluate", "three-1", "--protocol", "paper", "--episodes", "2"),
        ("evaluate", "three-1", "--protocol", "nope"),
        ("report", "--protocol", "nope"),
        ("compare", "three-1"),
        ("compare", "three-1", "no-such-model"),
    ):
        result = antmorph(*args, db=db, check=False)
        assert result.returncode in (1, 2), (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert lines and "Traceback" not in result.stderr, (args, result.stderr)
        if result.returncode == 1:
            assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.stderr)
    assert db.read_bytes() == before


def test_runs_with_nothing_stored_never_break_the_report(trained, tmp_path):
    from antmorph.evolution.presets import PRESETS
    from antmorph.store import RunStatus, RunStore

    db = copy_of(trained, tmp_path)
    with RunStore(db) as store:
        empty = store.create_run(
            name="empty",
            config=PRESETS["demo"].to_dict(),
            seed=9,
            initial_assignment=None,
            preset="demo",
        )
        store.set_status(empty, RunStatus.INTERRUPTED)
    for extra in ((), ("--include-unfinished",)):
        shown = antmorph("report", *extra, "--plots", str(tmp_path / "plots"), db=db)
        assert "run 5 empty" in shown.stdout and "Traceback" not in shown.stderr


NUMBERED = [
    "--preset",
    "demo",
    "--generations",
    "4",
    "--popsize",
    "4",
    "--episode-steps",
    "20",
    "--set",
    "n_rules=16",
    "--merge-at",
    "2",
    "--checkpoint-every",
    "3",
    "--executor",
    "serial",
    "--log-format",
    "text",
]
SHORT = [
    "--protocol",
    "short",
    "--morphologies",
    "standard,FL-0.35",
    "--episodes",
    "1",
    "--episode-steps",
    "20",
    "--executor",
    "serial",
    "--quiet",
]


@pytest.mark.render
def test_every_command_accepts_the_generation_numbers_the_others_print(cli, tmp_path):
    """One numbering, from 0 as stored: what the progress log, `show`, `evaluate`, `render`,
    `branch` and `export` print are the same numbers, and each is accepted where another
    command takes a generation. (Before: the log counted 1…4, `show` said the merge came after
    generation 2, `evaluate` and the export said generation 3 for the last, and
    `render --generation 4` listed kept generations 1, 2, 3.)"""
    db = tmp_path / "runs.db"
    trained = cli("run", *NUMBERED, "--name", "num", "--db", db)
    assert trained.exit_code == 0, trained.stderr
    logged = [int(g) for g in re.findall(r" generation (\d+) done \(\d/4\)", trained.stderr)]
    (merged_after,) = map(int, re.findall(r"merge after generation (\d+): 16 → 8", trained.stderr))
    shown = cli("show", "num", "--db", db).stdout
    assert "4 generations (0 to 3;" in shown
    kept = [
        int(g) for g in re.search(r"--generation G\): generations ([\d, ]+)", shown)[1].split(", ")
    ]
    merge_row = re.search(r"│ (\d+)\s+│ (\d+)\s+│ 16 → 8 .*generation (\d+)", shown)
    event_id, after, starts = merge_row.groups()
    exported = json.loads(cli("export", "num", "--content-only", "--db", db).stdout)
    csv_rows = cli("export", "num", "--format", "csv", "--db", db).stdout.splitlines()[1:]
    assert logged == [g["generation"] for g in exported["generations"]] == [0, 1, 2, 3]
    assert [int(row.split(",")[0]) for row in csv_rows if row] == logged
    assert merged_after == int(after) == exported["merge_events"][0]["generation"] == 1
    assert kept == [1, 2, 3] and merged_after in kept and logged[-1] in kept
    for generation in (merged_after, logged[-1]):  # show's numbers work with --generation
        scored = cli("evaluate", "num", "--generation", generation, *SHORT, "--json", "--db", db)
        assert json.loads(scored.stdout)[0]["generation"] == generation
        rendered = antmorph(
            "render",
            "num",
            "--generation",
            str(generation),
            "--protocol",
            "short",
            "--size",
            "64x48",
            "-o",
            str(tmp_path / "g.gif"),
            db=db,
        )
        assert re.search(
            rf"\(generation {generation}, evaluation episode 0 of protocol short; "
            r"evaluate stored the same score\)",
            rendered.stdout,
        ), rendered.stdout
    text = cli("evaluate", "num", "--protocol", "short", "--db", db).stdout
    assert re.search(r"ES mean of generation\s*│\s*3 │", text), text
    past = antmorph("render", "num", "--generation", "4", "--steps", "2", db=db, check=False)
    assert_one_error_line(
        past, "kept generations: 1, 2, 3 (generations are numbered from 0: this run's last is 3)"
    )
    branched = cli(
        "branch",
        "--from-merge",
        event_id,
        "--generations",
        "5",  # the parent's 4 would repeat the parent
        "--executor",
        "serial",
        "--log-format",
        "text",
        "--db",
        db,
    )
    assert branched.exit_code == 0, branched.stderr
    first = re.findall(r" generation (\d+) done \((\d)/5\)", branched.stderr)
    assert first[0] == (starts, str(int(starts) + 1)) == ("2", "3")
    branch = json.loads(cli("export", "2", "--content-only", "--db", db).stdout)
    assert [g["generation"] for g in branch["generations"]] == [2, 3, 4]


TAB10 = ["#1f77b4", "#ff7f0e", "#2ca02c"]
"""matplotlib's first colours: a report gives its rows these, in order."""


def svg_points(path: Path) -> dict[str, list[float]]:
    """x of every filled marker or point of an SVG figure's axes, by fill colour (the legend,
    drawn after them, is left out)."""
    drawn = path.read_text().split('<g id="legend_1">')[0]
    found: dict[str, list[float]] = {}
    for x, colour in re.findall(r'<use [^>]*x="([\d.]+)" y="[\d.]+" style="fill: (#\w+)', drawn):
        found.setdefault(colour, []).append(float(x))
    return found


def hue(colour: str) -> float:
    """A colour's hue in degrees."""
    return colorsys.rgb_to_hsv(*to_rgb(colour))[0] * 360


def svg_picture_hue(path: Path) -> float:
    """The median hue of the drawn pixels of the picture an SVG figure embeds (its rasterised
    dots: blended over one another they change in shade, not in hue)."""
    (data,) = re.findall(r'<image [^>]*href="data:image/png;base64,([^"]+)"', path.read_text())
    pixels = image.imread(io.BytesIO(base64.b64decode(data)))
    drawn = pixels[pixels[..., 3] > 0.2][:, :3]
    return float(np.median([hue(to_hex(p)) for p in drawn[:: max(1, len(drawn) // 2000)]]))


def svg_texts(path: Path) -> list[tuple[str, str]]:
    """(text, its style) of every text of an SVG figure (figures keep text as text)."""
    return [
        (text, style)
        for style, text in re.findall(
            r'<text style="([^"]*)"[^>]*>([^<]*)</text>', path.read_text()
        )
    ]


@pytest.mark.slow
@pytest.mark.render
def test_figures_keep_each_model_s_colour_and_say_what_they_show(trained, tmp_path):
    """Before: the only evaluated model was blue in the box plot and orange in the training
    curves, a model with no counted run got a filmstrip and rule strips, merge labels of two
    models sat on top of each other, error bars at one reduction overlapped, and neither the
    protocol nor the black bar was named."""
    db = copy_of(trained, tmp_path)
    antmorph("evaluate", "four", *TINY, db=db)  # the first row, "three", has no counted run
    plots = tmp_path / "one"
    antmorph("report", "--protocol", "tiny", "--plots", str(plots), "--format", "svg", db=db)
    films = sorted(p.name for p in plots.iterdir() if p.name.startswith(("film", "rule")))
    assert films == ["filmstrip_2_run4.png", "rule_strips_run4.svg"]  # none for "three"
    assert set(svg_points(plots / "novel_score_boxes.svg")) == {TAB10[1]}
    assert svg_picture_hue(plots / "rule_strips_run4.svg") == pytest.approx(hue(TAB10[1]), abs=5)
    strokes = set(re.findall(r"stroke: (#\w+)", (plots / "training_curves.svg").read_text()))
    assert {TAB10[0], TAB10[1]} <= strokes
    sheet = image.imread(plots / "filmstrip_2_run4.png")
    assert sheet.shape[0] == 2 * 240 + 28  # a title band above the two rows of frames
    assert np.median(sheet[:28, :, :3]) < 0.2 < sheet[:28, :600, :3].max()  # light text on dark

    antmorph("evaluate", "three-1", "three-2", "three-3", *TINY, db=db)
    plots = tmp_path / "all"
    antmorph("report", "--protocol", "tiny", "--plots", str(plots), "--format", "svg", db=db)
    points = svg_points(plots / "score_vs_reduction.svg")
    assert set(points) == {TAB10[0], TAB10[1]}
    assert len(points[TAB10[0]]) == len(points[TAB10[1]])
    assert not set(points[TAB10[0]]) & set(points[TAB10[1]])  # dodged: side by side
    for name in ("novel_score_boxes.svg", "score_vs_reduction.svg"):
        assert any(
            "protocol tiny (4 bodies × 2 episodes × 40 steps)" in t
            for t, _ in svg_texts(plots / name)
        ), name
    legend = [t for t, _ in svg_texts(plots / "novel_score_boxes.svg")]
    assert "black bar: mean of the runs (fewer than 5)" in legend
    labels = re.findall(
        r'<text style="[^"]*fill: (#\w+)" x="([\d.]+)" y="([\d.]+)"[^>]*>→[\d,]+<',
        (plots / "training_curves.svg").read_text(),
    )
    assert len(labels) == 2 and labels[0][1] == labels[1][1]  # both models merge after gen. 1
    assert labels[0][2] != labels[1][2] and labels[0][0] != labels[1][0]  # one under the other
