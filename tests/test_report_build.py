"""The report as a library call: build_report + write_report on a trained database, without
the CLI, write what `antmorph report` prints and what a study's report task writes."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
from conftest import antmorph_here, assert_one_error_line, digest, invoke
from matplotlib.collections import PathCollection
from matplotlib.colors import to_hex

import antmorph
from antmorph.env import CONTROL_TIMESTEP
from antmorph.env.morphology import by_name, standard
from antmorph.evolution.es import OpenES
from antmorph.evolution.evaluation import EvaluationProtocol, task_for
from antmorph.evolution.presets import PRESETS
from antmorph.report import build_report, figures, report_json, write_figures, write_report
from antmorph.report.build import filmstrip_bodies
from antmorph.store import EvaluationEpisode, GenerationRecord, RunStatus, RunStore

PACKAGE = Path(__file__).parent.parent / "antmorph"


def test_write_report_writes_table_json_and_figures_that_match_the_cli(trained_db, tmp_path):
    warnings: list[str] = []
    with RunStore(trained_db, create=False) as store:
        runs = [s.run for s in store.list_runs()]
        report = build_report(store, runs, "tiny")
        directory = write_report(report, tmp_path / "out", warn=warnings.append)
    assert directory == tmp_path / "out"
    table = (directory / "table1.txt").read_text()
    assert table.startswith("Table 1: scores under protocol tiny")
    assert "mine" in table and "Lineage" in table
    figures = directory / "figures"
    assert (figures / "training_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for line in table.splitlines():  # every figure the text names was written, and only those
        if line.startswith("wrote "):
            assert Path(line[len("wrote ") :]).parent == figures
    named = {Path(line[6:]).name for line in table.splitlines() if line.startswith("wrote ")}
    assert named == {p.name for p in figures.iterdir()}
    assert all(w.startswith("no filmstrips: ") for w in warnings)

    written = json.loads((directory / "report.json").read_text())
    printed = json.loads(
        invoke("report", "--db", trained_db, "--protocol", "tiny", "--json", check=True).stdout
    )
    assert written == printed  # rows, comparisons, protocol; figures [] as without --plots
    assert [row["label"] for row in written["rows"]] == [row.label for row in report.rows]
    assert written == report_json(report)


def test_write_report_without_figures_writes_the_two_files_only(trained_db, tmp_path):
    with RunStore(trained_db, create=False) as store:
        report = build_report(store, [store.get_run("mine")], "tiny")
        write_report(report, tmp_path / "r", figures=False)
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["report.json", "table1.txt"]
    assert "wrote " not in (tmp_path / "r" / "table1.txt").read_text()


def _imports(package: str) -> set[tuple[str, str]]:
    found = set()
    for path in (PACKAGE / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found.add((path.name, node.module))
            elif isinstance(node, ast.Import):
                found.update((path.name, alias.name) for alias in node.names)
    return found


def test_the_report_and_study_layers_never_import_the_cli():
    report = {
        (f, m) for f, m in _imports("report") if m.startswith(("antmorph.cli", "antmorph.study"))
    }
    study = {(f, m) for f, m in _imports("study") if m.startswith("antmorph.cli")}
    assert not report and not study, (report, study)


# -- the figures ----------------------------------------------------------------------------------

LOOK = EvaluationProtocol(
    "look",
    (standard(), by_name("FL-0.35"), by_name("BL-0.38"), by_name("FL+BR-0.37"), by_name("BR-0.39")),
    1,
    30,
)
MODELS = 13
"""More models than tab10 has colours: the styles must come round without repeating a pair."""


def _constructed_run(store, name, config, seed, score_of) -> int:
    """A FINISHED run of four generations (env steps growing with the seed) whose evaluation
    under LOOK scores ``score_of(body)`` on each body."""
    run_id = store.create_run(
        name=name, config=config.to_dict(), seed=seed, initial_assignment=None, preset="demo"
    )
    state = OpenES(seed=seed).init(12)
    for generation in range(4):
        fitness = np.full(4, 10.0 * generation + seed)
        steps = 100 * (seed + 1)
        record = GenerationRecord(generation, fitness, 0.1, 0.1, 0, steps, 0.1)
        store.record_generation(run_id, record, state.to_bytes())
    store.set_status(run_id, RunStatus.FINISHED)
    episodes = [
        EvaluationEpisode(  # a novel body scores its progress alone
            b.name, b.ankles, 0, float(score_of(b)), 0, float(score_of(b)), 0, 0, 0, 30, task_for(b)
        )
        for b in LOOK.bodies
    ]
    store.record_evaluation(run_id, 3, episodes, max_steps=LOOK.max_steps, protocol=LOOK.name)
    return run_id


@pytest.fixture(scope="module")
def many(tmp_path_factory):
    """A report of MODELS models of 3 runs each (demo under as many generation counts), built on
    a real store: model 0's runs split into one that walks 300 progress units on every body and
    two that stand; every other model walks by its number, worst on the least reduced body."""
    with RunStore(tmp_path_factory.mktemp("many") / "runs.db") as store:
        store.define_protocol(LOOK.name, LOOK.definition)
        for model in range(MODELS):
            config = PRESETS["demo"].replace(generations=40 + model)
            for seed in range(3):
                if model == 0:
                    score = lambda body, seed=seed: 300.0 if seed == 0 else 0.0  # noqa: E731
                else:
                    score = lambda body, m=model, s=seed: 10 * m + s + 100 * body.reduction  # noqa: E731
                _constructed_run(store, f"m{model}-s{seed}", config, seed, score)
        yield build_report(store, [s.run for s in store.list_runs()], LOOK)


def _points(ax) -> list:
    """The axes' scatters, one per model, in the report's order."""
    return [c for c in ax.collections if isinstance(c, PathCollection)]


def _series(ax) -> list:
    """The axes' lines that stand for a model (those with a legend label)."""
    return [line for line in ax.get_lines() if not line.get_label().startswith("_")]


def assert_legends_beside_the_data(fig) -> None:
    """Every legend of the figure drawn outside every axes' box, inside the figure."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
    assert legends
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent(renderer)), (box, ax.get_title())
        assert fig.bbox.contains(box.x0, box.y0) and fig.bbox.contains(box.x1, box.y1)


def test_every_figure_keeps_its_legend_off_the_data_and_each_model_its_own_look(many):
    """Before: the legend sat over the curves and the points, and 12 models took tab20's
    paired hues with one line style."""
    style = figures.styles(many.rows)
    assert len(many.rows) == MODELS
    looks = {(s.colour, s.linestyle) for s in style.values()}
    assert len(looks) == MODELS  # no two models share a colour and a line style
    drawn = [
        figures.training_figure(many.store, many.rows, style),
        figures.training_figure(many.store, many.rows, style, x="env-steps"),
        figures.reduction_figure(many.rows, style, "look", LOOK.max_steps),
    ]
    for fig in drawn:
        lines = _series(fig.axes[0])
        assert len(lines) == MODELS
        pairs = {(to_hex(line.get_color()), line.get_linestyle()) for line in lines}
        assert len(pairs) == MODELS, pairs
        assert_legends_beside_the_data(fig)
    boxes = figures.score_figure(many.rows, style, "look", LOOK.max_steps)
    points = {
        (to_hex(c.get_facecolor()[0]), c.get_paths()[0].vertices.tobytes())
        for c in _points(boxes.axes[0])
    }
    assert len(points) == MODELS  # colour and marker
    assert_legends_beside_the_data(boxes)
    for fig in (*drawn, boxes):
        plt.close(fig)


def test_the_axes_say_what_was_measured_in_which_units(many):
    """Before: 'population mean fitness' (of 300-step training episodes, beside 1,000-step
    scores) and 'distance walked, progress units'."""
    training = figures.training_figure(many.store, many.rows, evaluation_steps=1000)
    ax = training.axes[0]
    assert ax.get_ylabel().startswith("training fitness (300-step episodes)")
    assert "Table 1 scores 1,000-step evaluation episodes" in ax.get_title()
    steps = figures.training_figure(many.store, many.rows, x="env-steps").axes[0]
    assert steps.get_xlabel().startswith("env steps spent in training")
    line = _series(steps)[0]  # model 0: seeds 0, 1, 2 spend 100, 200, 300 steps a generation
    assert list(line.get_xdata()) == [200, 400, 600, 800]
    boxes = figures.score_figure(many.rows, protocol="look", max_steps=30)
    label = "distance walked (m per 1,000 steps; scaled from 30-step episodes)"
    assert boxes.axes[0].get_xlabel() == label
    walker = max(_points(boxes.axes[0])[0].get_offsets()[:, 0])
    assert walker == pytest.approx(300 * CONTROL_TIMESTEP * 1000 / 30)  # 300 units in 30 steps
    for fig in (training, steps.figure, boxes):
        plt.close(fig)


def test_every_run_is_a_point_so_runs_that_walk_and_runs_that_stand_show_apart(many):
    """Before: mean ± std bars, under which model 0 (one run walks, two stand) was one long bar
    around a mean no run had."""
    fig = figures.reduction_figure(many.rows, protocol="look", max_steps=30)
    ax = fig.axes[0]
    assert not ax.containers  # no error bars
    runs = _points(ax)[0].get_offsets()  # model 0's runs: 3 at each of 4 reductions
    assert len(runs) == 3 * 4
    walks = round(300 * CONTROL_TIMESTEP * 1000 / 30, 6)  # m per 1,000 steps
    assert sorted(set(np.round(runs[:, 1], 6))) == [0.0, walks]
    plt.close(fig)


def test_the_filmstrip_shows_the_run_s_own_worst_body(many):
    """Before: the most reduced ankle of the model's worst leg, whatever the run did there;
    these runs do worst on BR-0.39, the least reduced body."""
    scores = many.rows[1].used[0]
    bodies, words = filmstrip_bodies(scores, LOOK)
    assert [getattr(b, "name", b) for b in bodies] == ["standard", "BR-0.39"]
    assert scores.worst_body == "BR-0.39"
    metres = scores.distance["BR-0.39"]
    assert metres == pytest.approx(scores.per_body["BR-0.39"] * CONTROL_TIMESTEP * 1000 / 30)
    assert f"the run's worst body, BR-0.39 ({metres:+.2f} m per 1,000 steps" in words


def test_dense_points_are_images_in_vector_figures_and_the_rest_stays_vector(trained_db, tmp_path):
    """Before: a rule strip was 40,000 vector dots (a 540 kB PDF)."""
    with RunStore(trained_db, create=False) as store:
        report = build_report(store, [store.get_run("mine")], "tiny")
        write_figures(report, tmp_path, "pdf", strip_steps=200, warn=lambda _: None)
        curves = figures.training_curves(store, report.rows, tmp_path / "curves.svg")
    (pdf,) = tmp_path.glob("rule_strips_run*.pdf")
    assert b"/Subtype /Image" in pdf.read_bytes()
    rng = np.random.default_rng(0)
    deltas = {rule: rng.normal(size=4000) for rule in range(10)}
    strip = figures.rule_strips(deltas, dict.fromkeys(deltas, 1), "Δw", tmp_path / "strip.svg")
    assert strip.read_text().count("<image") == 1  # the dots one picture; axes and text vector
    assert "<image" not in curves.read_text()


def test_report_plots_options_rename_recolour_and_count_env_steps(trained_copy, tmp_path):
    listed = json.loads(
        invoke("report", "--protocol", "tiny", "--json", "--db", trained_copy).stdout
    )
    other = next(row["model_id"] for row in listed["rows"] if row["label"] != "demo*")
    plots = tmp_path / "plots"
    shown = invoke(
        "report",
        "--protocol",
        "tiny",
        "--plots",
        plots,
        "--format",
        "svg",
        "--label",
        "demo*=Evolve & Merge",
        "--label",
        f"{other[:8]}=HML demo",
        "--palette",
        "Dark2",
        "--x",
        "env-steps",
        "--db",
        trained_copy,
        check=True,
    )
    assert "demo*" in shown.stdout  # Table 1 keeps its labels
    curves = (plots / "training_curves.svg").read_text()
    assert "Evolve &amp; Merge (n=1)" in curves and "HML demo (n=1)" in curves
    assert "demo*" not in curves
    assert "env steps spent in training" in curves
    dark2 = to_hex(matplotlib.colormaps["Dark2"](0))
    assert f"stroke: {dark2}" in curves and "stroke: #1f77b4" not in curves
    with antmorph.open(trained_copy) as db:
        written = db.figures(
            tmp_path / "api", "tiny", fmt="svg", labels={"demo*": "E&M"}, palette="okabe_ito"
        )
        assert "E&amp;M (n=1)" in (tmp_path / "api" / "training_curves.svg").read_text()
        assert {p.name for p in written} == {p.name for p in plots.iterdir()}
        for bad in ({"palette": "nope"}, {"labels": {"nosuch": "x"}}, {"x": "weeks"}):
            with pytest.raises(ValueError):
                db.figures(tmp_path / "refused", "tiny", **bad)
        assert not (tmp_path / "refused").exists()


def test_report_plots_refuses_bad_options_in_one_line(trained_copy, tmp_path):
    before = digest(trained_copy)
    plots = tmp_path / "plots"
    for extra, fragment in (
        (("--palette", "nope"), "unknown palette 'nope'"),
        (("--label", "nosuch=X"), "no model 'nosuch' in this report"),
        (("--label", "demo*"), "is not MODEL=TEXT"),
        (("--label", "demo*=a", "--label", "demo*=b"), "given twice"),
        (("--label", "demo*="), "is empty"),
        (("--x", "weeks"), "weeks"),
    ):
        refused = antmorph_here(
            "report", "--protocol", "tiny", "--plots", plots, *extra, db=trained_copy
        )
        assert_one_error_line(refused, fragment)
        assert not plots.exists()
    refused = antmorph_here("report", "--palette", "Dark2", db=trained_copy)
    assert_one_error_line(refused, "--palette: only for figures; give --plots DIR")
    assert digest(trained_copy) == before
