"""The first screens a newcomer sees at 80 × 24 (issue 35) and the live views (issue 34): runs
and study show in a compact form that cuts no name, state or number; short default run names;
progress lines and JSON events that name the run by id and current name; the next step's
protocol fitted to the run; `runs --watch` and `study show --watch` in a real terminal."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from conftest import antmorph_here

import antmorph
from antmorph import RunInterruptedError

TINY = [
    "--generations",
    "3",
    "--popsize",
    "4",
    "--episode-steps",
    "20",
    "--set",
    "n_rules=16",
    "--merge-at",
    "1",
    "--executor",
    "serial",
]
"""A run with a merge after generation 0 (merge event 1), in a second."""
SETTINGS = {"generations": 3, "popsize": 4, "episode_steps": 20, "n_rules": 16, "merge_at": (1,)}
"""The same run through the API."""


def run(*args: object, db: Path, columns: int = 80):
    return antmorph_here(*args, db=db, columns=columns, check=True)


def records(stderr: str) -> list[dict]:
    return [json.loads(line) for line in stderr.splitlines()]


def interrupted(db: Path, name: str) -> None:
    """A run stopped by KeyboardInterrupt after generation 0: INTERRUPTED, one generation done."""

    def stop(report) -> None:
        if report.generation == 0:
            raise KeyboardInterrupt

    with antmorph.open(db, write=True, create=True) as client, pytest.raises(RunInterruptedError):
        client.train("demo", name=name, executor="serial", on_generation=stop, **SETTINGS)


# -- default names ---------------------------------------------------------------------------


def test_default_names_are_the_preset_and_seed_numbered_only_where_taken(tmp_path):
    """Before: demo-s0-20261223-224556, three lines of a name column at 80 columns."""
    db = tmp_path / "runs.db"
    for seed in (0, 0, 1, 0):
        run("run", "--preset", "demo", *TINY, "--seed", seed, "--quiet", db=db)
    names = [r["name"] for r in json.loads(run("runs", "--json", db=db).stdout)]
    assert names == ["demo-s0", "demo-s0-2", "demo-s1", "demo-s0-3"]
    run("rm", "demo-s0-2", "--yes", db=db)
    run("run", "--preset", "demo", *TINY, "--quiet", db=db)  # the first free one again
    assert json.loads(run("runs", "--json", db=db).stdout)[-1]["name"] == "demo-s0-2"


# -- progress names the run ------------------------------------------------------------------


def test_every_progress_line_names_the_run_by_id_and_name(tmp_path):
    """Before: `run --name big` labelled its lines `demo generation 0 done`, with the preset."""
    db = tmp_path / "runs.db"
    lines = run("run", "--preset", "demo", *TINY, "--name", "big", db=db).stderr.splitlines()
    generations = [line for line in lines if " generation " in line and " done (" in line]
    assert len(generations) == 3 and all(" run 1 (big) generation " in g for g in generations)
    merge = [line for line in lines if "merge after generation 0" in line]
    assert merge and " run 1 (big) merge after generation 0: 16 → 8 rules" in merge[0]
    # the format benchmarks and people grep: `generation N done (k/K) mean …`
    assert re.search(r" generation 2 done \(3/3\) mean \S+ max \S+ rules 8 ", generations[-1])


def test_json_events_of_a_branch_carry_the_run_id_and_name(tmp_path):
    """Before: a branch's events carried `"label": "branch 8 rules"` and nothing else."""
    db = tmp_path / "runs.db"
    run("run", "--preset", "demo", *TINY, "--name", "big", "--quiet", db=db)
    stderr = run(
        "branch", "--from-merge", 1, "--generations", 4, "--executor", "serial",
        "--log-format", "json", db=db,
    ).stderr  # fmt: skip
    events = records(stderr)
    assert {e["event"] for e in events} == {"progress", "finished"}
    for event in events:
        assert (event["run_id"], event["name"], event["label"]) == (
            2,
            "big-8rules",
            "run 2 (big-8rules)",
        )
    assert [e["generation"] for e in events if e["event"] == "progress"] == [1, 2, 3]


def test_a_resumed_run_and_its_evaluation_are_named_as_every_other_line(tmp_path):
    db = tmp_path / "runs.db"
    interrupted(db, "py")
    lines = run("resume", "py", "--executor", "serial", "--log-format", "text", db=db).stderr
    progress = [line for line in lines.splitlines() if " done (" in line]
    assert len(progress) == 2 and all(" run 1 (py) generation " in line for line in progress)
    evaluation = run(
        "evaluate", "py", "--protocol", "t", "--morphologies", "standard", "--episodes", 1,
        "--episode-steps", 5, "--executor", "serial", "--log-format", "json", db=db,
    ).stderr  # fmt: skip
    progress = [e for e in records(evaluation) if e["event"] == "progress"]
    assert progress and all((e["run_id"], e["name"]) == (1, "py") for e in progress)
    assert progress[-1]["label"] == "evaluate run 1 (py)"


def test_a_run_renamed_while_it_trains_is_reported_under_its_new_name(tmp_path):
    """The name a progress line shows is the one the last commit read (`rename` in another
    process while the run trains): the next report says it."""
    db = tmp_path / "runs.db"
    seen = []

    def rename_after_generation_0(report) -> None:
        seen.append(report.name)
        if report.generation == 0:
            with antmorph.open(db, write=True) as other:
                other.rename(report.run_id, "renamed")

    with antmorph.open(db, write=True, create=True) as client:
        client.train(
            "demo", name="first", executor="serial", on_generation=rename_after_generation_0,
            **SETTINGS,
        )  # fmt: skip
    assert seen == ["first", "renamed", "renamed"]


def test_the_bar_shows_the_count_once_and_names_the_run(tmp_path):
    """Before: `3/3  generation 2`, two numbers a unit apart, under the preset's name."""
    stderr = antmorph_here(
        "run", "--preset", "demo", *TINY, "--name", "big", "--log-format", "bar",
        db=tmp_path / "runs.db", columns=80, check=True,
    ).stderr  # fmt: skip
    bar = [line for line in stderr.splitlines() if "3/3" in line and "eta" in line][-1]
    assert bar.startswith("run 1 (big)  ") and "  3/3  mean" in bar and "generation" not in bar
    assert len(bar) <= 80


# -- the next step ---------------------------------------------------------------------------


def test_the_hint_after_a_short_run_scores_it_under_quick_and_a_paper_run_under_paper(tmp_path):
    """Before: `next: antmorph evaluate 1` after the demo: the paper's 3,100 episodes, nine
    times its training."""
    from antmorph.cli.hints import fitting_protocol
    from antmorph.evolution.presets import PRESETS

    db = tmp_path / "runs.db"
    last = run("run", "--preset", "demo", *TINY, "--quiet", db=db).stderr.splitlines()[-1]
    assert last.endswith(f"next: antmorph evaluate 1 --protocol quick --db {db}"), last
    assert fitting_protocol(PRESETS["demo"].to_dict()) == "quick"
    assert fitting_protocol(PRESETS["evolve-merge"].to_dict()) == "paper"
    assert fitting_protocol(PRESETS["small-static"].to_dict()) == "paper"


def test_a_report_empty_under_its_protocol_names_the_one_with_evaluations(trained_copy):
    """Before: `report` after `evaluate --protocol quick` printed an empty Table 1 and a
    lineage, and nothing said that the scores were under another protocol."""
    db = trained_copy
    shown = " ".join(run("report", db=db).stdout.split())  # the line as read, unwrapped
    assert shown.endswith(
        "no run is scored under protocol paper; the runs have evaluations under tiny: "
        f"`antmorph report --protocol tiny --db {db}`"
    )
    assert "no run is scored" not in run("report", "--protocol", "tiny", db=db).stdout


# -- runs at 80 columns ----------------------------------------------------------------------


def test_runs_at_80_columns_cut_no_name_state_or_number(tmp_path):
    """Before: a boxed table that folded `demo-s0-20261223-224556` onto three lines and showed
    `INTERRUPT…`."""
    db = tmp_path / "runs.db"
    interrupted(db, "a-rather-long-run-name-of-a-study-s4")
    run("run", "--preset", "demo", *TINY, "--quiet", db=db)
    listing = run("runs", db=db).stdout.splitlines()
    head = listing[1].split()
    assert head[:3] == ["id", "state", "gens"] and head[-1] == "name", listing
    rows = {line.split()[0]: line for line in listing[2:4]}
    assert rows["1"].split()[1:3] == ["INTERRUPTED", "1/3"]
    assert rows["1"].endswith("  a-rather-long-run-name-of-a-study-s4")
    assert rows["2"].split()[1:3] == ["FINISHED", "3/3"] and rows["2"].endswith("  demo-s0")
    assert all(len(line) <= 80 for line in listing[1:]) and "…" not in "".join(listing)
    assert "┃" in run("runs", db=db, columns=160).stdout  # the boxed table where it fits
