"""The paper end to end from the terminal, on tiny configs: real processes, a real SQLite file."""

from __future__ import annotations

import json
import re
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import numpy as np
import processes
import pytest
from conftest import antmorph_here, assert_one_error_line, digest
from matplotlib import image

# Small enough for CI, large enough that a generation takes a noticeable fraction of a second
# (so a signal can land mid-run) and both merges happen.
TINY = [
    "--preset",
    "demo",
    "--generations",
    "8",
    "--popsize",
    "8",
    "--episode-steps",
    "120",
    "--merge-at",
    "3,6",
    "--seed",
    "5",
]


def antmorph(*args: str, db: Path, check: bool = True) -> subprocess.CompletedProcess:
    """In this process (tests/conftest.py); the runs stopped by a signal are real processes."""
    return antmorph_here(*args, db=db, check=check)


def start(*args: str, db: Path) -> subprocess.Popen:
    return processes.start(*args, db=db)


def committed_generations(db: Path) -> int:
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as connection:
            return connection.execute("SELECT count(*) FROM generations").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


def wait_for_generations(db: Path, count: int, process: subprocess.Popen) -> None:
    deadline = time.time() + 300
    while committed_generations(db) < count:
        assert process.poll() is None, process.communicate()[1]
        assert time.time() < deadline, "the run made no progress"
        time.sleep(0.02)


def content(db: Path, run: str) -> dict:
    return json.loads(antmorph("export", run, "--content-only", db=db).stdout)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    """An uninterrupted tiny run on one serial process."""
    db = tmp_path_factory.mktemp("reference") / "runs.db"
    antmorph("run", *TINY, "--executor", "serial", "--name", "straight", db=db)
    return content(db, "straight")


@pytest.mark.xdist_group("cli_reference")  # shares the module's `reference`
def test_an_uninterrupted_run_stores_every_generation_and_both_merges(reference):
    assert [g["generation"] for g in reference["generations"]] == list(range(8))
    assert [(m["rules_before"], m["rules_after"]) for m in reference["merge_events"]] == [
        (1536, 768),
        (768, 384),
    ]
    assert reference["run"]["status"] == "FINISHED"
    assert len(reference["run"]["final_mean"]) == 384 * 5


@pytest.mark.slow
@pytest.mark.xdist_group("cli_reference")  # shares the module's `reference`
def test_results_do_not_depend_on_the_number_of_workers(reference, tmp_path):
    db = tmp_path / "runs.db"
    antmorph("run", *TINY, "--workers", "2", "--name", "pool", db=db)
    assert content(db, "pool") == reference


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.parametrize("how", ["sigkill", "ctrl-c"])
@pytest.mark.xdist_group("cli_reference")  # shares the module's `reference`
def test_a_stopped_run_resumes_to_exactly_the_uninterrupted_result(reference, tmp_path, how):
    db = tmp_path / "runs.db"
    process = start("run", *TINY, "--executor", "serial", "--name", "stopped", db=db)
    wait_for_generations(db, 2, process)
    process.send_signal(signal.SIGKILL if how == "sigkill" else signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    if how == "ctrl-c":
        assert process.returncode == 130, stderr
        assert "antmorph resume" in stderr
        assert content(db, "stopped")["run"]["status"] == "INTERRUPTED"
    else:
        assert process.returncode == -signal.SIGKILL
        with sqlite3.connect(db) as connection:
            assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    stored = committed_generations(db)
    assert 2 <= stored < 8
    # Its holder is gone from this host: a plain resume continues at once, no flag, no waiting.
    antmorph("resume", "stopped", "--executor", "serial", db=db)
    assert content(db, "stopped") == reference


@pytest.mark.slow
def test_branch_from_every_merge_event_and_lineage(tmp_path):
    db = tmp_path / "runs.db"
    antmorph("run", *TINY, "--executor", "serial", "--name", "parent", db=db)
    with sqlite3.connect(db) as connection:
        events = connection.execute(
            "SELECT id, generation, rules_after FROM merge_events ORDER BY id"
        ).fetchall()
    assert len(events) == 2
    for event_id, generation, rules_after in events:
        longer = ["--generations", "9"] if event_id == events[-1][0] else []  # else: the parent
        antmorph("branch", "--from-merge", str(event_id), *longer, "--executor", "serial", db=db)
        child = f"parent-{rules_after}rules"
        exported = json.loads(antmorph("export", child, db=db).stdout)
        assert exported["run"]["branched_from_merge_id"] == event_id
        assert exported["run"]["parent_run_id"] == 1
        generations = [g["generation"] for g in exported["generations"]]
        assert generations == list(range(generation + 1, 9 if longer else 8))  # parent's total
        assert {g["rule_count"] for g in exported["generations"]} == {rules_after}
        assert exported["merge_events"] == []  # no further merges unless asked
    shown = antmorph("show", "parent", db=db).stdout
    assert "branches:" in shown


def test_a_branch_replays_the_parent_until_it_would_merge(tmp_path):
    """Same seed, same post-merge state: the branch's first generations equal the parent's."""
    db = tmp_path / "runs.db"
    antmorph("run", *TINY, "--executor", "serial", "--name", "parent", db=db)
    antmorph("branch", "--from-merge", "1", "--executor", "serial", "--name", "child", db=db)
    parent = content(db, "parent")["generations"]
    child = content(db, "child")["generations"]
    assert child[:3] == parent[3:6]  # after the first merge nothing differs until the next
    assert child[3:] != parent[6:]  # where the parent merged again and the branch did not


def test_a_branch_that_would_repeat_its_parent_is_refused_unless_a_setting_differs(
    trained_copy,
):
    """Before: the branch of a run's last merge with nothing changed was stored, and Table 1
    showed the parent's own numbers a second time under another name. Refused in one line,
    from the command and from Python, the database unchanged; any setting that acts after the
    merge, a longer run or a merge of its own makes it a branch."""
    import antmorph as lab

    before = digest(trained_copy)
    serial = ("--executor", "serial", "--quiet")
    for same in ([], ["--set", "sigma_init=0.3"], ["--generations", "2"]):
        refused = antmorph(
            "branch", "--from-merge", "1", *same, *serial, db=trained_copy, check=False
        )
        assert_one_error_line(
            refused,
            "a branch of merge event 1 with these settings repeats its parent: run 1 (mine) "
            "ends with that rule set and no later merge",
            "the branch's result would be the parent's own",
            "optimizer=cma",
        )
    with (
        lab.open(trained_copy, write=True) as db,
        pytest.raises(ValueError, match="repeats its parent"),
    ):
        db.branch(1, executor="serial")
    assert digest(trained_copy) == before
    for name, differs in (
        ("cma", ["--set", "optimizer=cma"]),
        ("longer", ["--generations", "3"]),
        ("merging", ["--generations", "4", "--merge-at", "3"]),
    ):
        branched = antmorph(
            "branch", "--from-merge", "1", *differs, "--name", name, *serial, db=trained_copy
        )
        assert branched.returncode == 0, branched.stderr  # check=True: a failure says why


@pytest.mark.slow
@pytest.mark.render
def test_evaluate_and_report_make_the_table_and_real_figures(tmp_path):
    db = tmp_path / "runs.db"
    antmorph("run", *TINY, "--executor", "serial", "--name", "scored", db=db)
    evaluated = antmorph(
        "evaluate",
        "scored",
        "--protocol",
        "check",
        "--episodes",
        "2",
        "--episode-steps",
        "60",
        "--morphologies",
        "standard,FL-0.35,FL+BR-0.37,0.4/0.38/0.4/0.4",
        db=db,
    )
    assert "8 of 8" in evaluated.stdout and "novel mean" in evaluated.stdout
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT count(*) FROM evaluations").fetchone()[0] == 8
    plots = tmp_path / "plots"
    reported = antmorph(
        "report", "--protocol", "check", "--plots", str(plots), "--strip-steps", "60", db=db
    )
    assert "Table 1" in reported.stdout and "1,920" in reported.stdout
    assert "Per-body mean scores" in reported.stdout and "FL+BR-0.37" in reported.stdout
    names = sorted(p.name for p in plots.glob("*.png"))
    assert names == [
        "filmstrip_1_run1.png",
        "novel_score_boxes.png",
        "rule_strips_run1.png",
        "score_vs_reduction.png",
        "training_curves.png",
    ]
    for path in plots.glob("*.png"):
        pixels = image.imread(path)
        assert pixels.shape[0] > 100 and pixels.shape[1] > 100
        assert np.std(pixels[..., :3]) > 0.01, f"{path.name} is blank"


def test_user_errors_are_one_line_and_leave_the_database_untouched(tmp_path):
    db = tmp_path / "runs.db"
    antmorph("run", *TINY, "--generations", "2", "--merge-at", "1", "--executor", "serial", db=db)
    before = digest(db)
    mistakes = [
        ("show", "no-such-run"),
        ("resume", "99"),
        ("branch", "--from-merge", "42"),
        ("run", "--preset", "no-such-preset"),
        ("evaluate", "1", "--morphologies", "FL-0.30x"),
        ("evaluate", "1", "--morphologies", "0.4/0.4/0.4/-1"),
        ("run", "--preset", "static", "--merge-at", "5", "--generations", "9"),
    ]
    for args in mistakes:
        result = antmorph(*args, db=db, check=False)
        assert result.returncode == 1, (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.stderr)
        assert "Traceback" not in result.stderr
    assert digest(db) == before


def test_foreign_and_missing_databases_are_refused_untouched(tmp_path):
    foreign = tmp_path / "foreign.db"
    with sqlite3.connect(foreign) as connection:
        connection.execute("CREATE TABLE accounts (id INTEGER PRIMARY KEY, owner TEXT)")
    noise = tmp_path / "noise.db"
    noise.write_bytes(np.random.default_rng(0).bytes(4096))
    for path in (foreign, noise):
        before = digest(path)
        for args in (("runs",), ("run", *TINY)):
            result = antmorph(*args, db=path, check=False)
            assert result.returncode == 1 and result.stderr.startswith("error: "), result.stderr
            assert len(result.stderr.strip().splitlines()) == 1
        assert digest(path) == before
    missing = antmorph("runs", db=tmp_path / "missing.db", check=False)
    assert missing.returncode == 1 and "error:" in missing.stderr
    assert not (tmp_path / "missing.db").exists()


def test_a_newer_schema_is_refused(tmp_path):
    db = tmp_path / "runs.db"
    antmorph(
        "run", *TINY, "--generations", "1", "--merge-at", "none", "--executor", "serial", db=db
    )
    connection = sqlite3.connect(db)
    with connection:
        connection.execute("UPDATE antmorph_meta SET schema_version = schema_version + 1")
    connection.close()  # the last connection folds the WAL into the file
    before = digest(db)
    result = antmorph("runs", db=db, check=False)
    assert result.returncode == 1 and "newer" in result.stderr
    assert digest(db) == before


def test_help_lists_presets_and_version(cli):
    """`run --help` names every preset and sends the reader to `antmorph presets` for what each
    is, so its options start on the first screen (26 descriptions took 70 lines)."""
    from antmorph.evolution.presets import PRESETS

    result = cli("run", "--help")
    text = " ".join(result.stdout.replace("-\n", "-").split())
    assert all(name in text.replace("- ", "-") for name in PRESETS)
    assert "`antmorph presets` says what each is" in text
    assert not any(config.description in text for config in PRESETS.values())
    version = cli("--version")
    assert "antmorph, version" in version.stdout


def test_presets_at_80_columns_is_a_line_a_preset_with_every_number_whole():
    """A newcomer's first screen (issue 35): below 120 columns one line a preset, no line wider
    than the terminal, every parameter count whole, the paper's models on the first 24 lines."""
    from conftest import antmorph_here

    from antmorph.evolution.presets import PRESETS, parameter_counts

    lines = antmorph_here("presets", columns=80, check=True).stdout.splitlines()
    assert max(len(line) for line in lines) <= 80
    for name, config in PRESETS.items():
        start, end = parameter_counts(config)
        row = next(line for line in lines if line.split() and line.split()[0] == name)
        assert f"{start:,}" in row and f"{end:,}" in row, row
    first_screen = " ".join(lines[:24])
    assert all(f" {name} " in f" {first_screen} " for name in list(PRESETS)[:9])
    wide = antmorph_here("presets", columns=160, check=True).stdout
    assert "┃ description" in wide and "┃" not in "\n".join(lines)  # the boxed table, wide


def test_presets_json_gives_each_preset_a_config_that_runs_as_the_preset_does(cli):
    """`presets --json` for scripts: every preset in the table's order, its parameter counts, and
    a config that, read back as a run's stored config, is the preset's own."""
    import json

    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.presets import PRESETS, parameter_counts

    rows = json.loads(cli("presets", "--json").stdout)
    assert [row["preset"] for row in rows] == list(PRESETS)
    for row in rows:
        config = PRESETS[row["preset"]]
        assert (row["parameters"], row["parameters_after_merges"]) == parameter_counts(config)
        assert RunConfig.from_dict(row["config"]) == config
        assert row["optimizer"] == config.optimizer and row["model"] == config.model


def test_show_json_is_what_show_prints_and_agrees_with_export_runs_and_the_branch(
    trained_copy, cli
):
    """`show --json` for scripts: the run, its model, config, last generation, kept
    checkpoints, merges, evaluation batches, lineage and provenance, each the number the text
    `show`, `export` and `runs --json` print for it; a branch names its parent, its parent the
    branch; a run that is not there is one error line."""
    db = trained_copy
    branched = cli(
        "branch", "--from-merge", "1", "--generations", "3", "--executor", "serial", "--quiet",
        "--name", "child", "--db", db,
    )  # fmt: skip
    assert branched.exit_code == 0, branched.stderr
    shown = json.loads(cli("show", "mine", "--json", "--db", db).stdout)
    exported = json.loads(cli("export", "mine", "--db", db).stdout)
    (listed,) = [r for r in json.loads(cli("runs", "--json", "--db", db).stdout) if r["id"] == 1]
    for key in ("id", "name", "preset", "seed", "config_hash", "status", "tags", "note"):
        assert shown[key] == exported["run"][key] == listed[key], key
    assert shown["state"] == listed["state"] == "FINISHED"
    assert shown["config"] == exported["run"]["config"]
    last = exported["generations"][-1]
    assert (
        shown["generations"]
        == {
            "stored": len(exported["generations"]),
            "first": 0,
            "last": last["generation"],
            "fitness_mean": last["fitness_mean"],
            "fitness_max": last["fitness_max"],
            "sigma": last["sigma"],
            "rule_count": last["rule_count"],
            "env_steps": sum(g["env_steps"] for g in exported["generations"]),
            "wall_time_s": pytest.approx(sum(g["wall_time_s"] for g in exported["generations"])),
            "seconds_per_generation": pytest.approx(  # the last ten's median (fewer where fewer)
                np.median([g["wall_time_s"] for g in exported["generations"][-10:]])
            ),
            "eta_s": None,  # finished
        }
    )
    assert [
        {k: e[k] for k in ("id", "generation", "rules_before", "rules_after", "inertia")}
        for e in exported["merge_events"]
    ] == shown["merge_events"]
    assert shown["evaluation_batches"] == exported["evaluation_batches"] != []
    text = cli("show", "mine", "--db", db).stdout
    narrow = antmorph_here("show", "mine", db=db, columns=80, check=True).stdout.splitlines()
    generation = shown["generations"]  # on its own line, whole, at 80 columns
    assert (
        f"last: mean {generation['fitness_mean']:,.1f}  max {generation['fitness_max']:,.1f}  "
        f"σ {generation['sigma']:.4f}  rules {generation['rule_count']}  "
        f"env steps {generation['env_steps']:,}"
    ) in narrow
    heading = "provenance (each start, branch and resume, oldest first):"
    entries = narrow[narrow.index(heading) + 1 :]
    assert len(entries) > len(shown["provenance"])  # the start's versions and host fold ...
    assert all(line.startswith("  ") for line in entries), entries  # ... indented, one entry
    kept = ", ".join(map(str, shown["kept_generations"]))
    assert f"--generation G): generations {kept}\n" in text
    assert f"model {shown['model']['id'][:8]} ({shown['model']['label']})" in text
    assert f"  last held by {shown['holder']}\n" in text  # finished: it has no holder now
    assert [p["kind"] for p in shown["provenance"]] == ["start"]
    assert shown["provenance"][0]["provenance"] == exported["run"]["provenance"]
    assert shown["lineage"]["children"] == [{"id": 3, "name": "child"}]

    child = json.loads(cli("show", "child", "--json", "--db", db).stdout)
    assert child["lineage"] == {
        "ancestors": [{"id": 1, "name": "mine"}],
        "children": [],
        "parent_run_id": 1,
        "branched_from_merge_id": 1,
        "branched_after_generation": shown["merge_events"][0]["generation"],
    }
    assert child["generations"]["first"] == shown["merge_events"][0]["generation"] + 1
    assert child["kept_generations"][-1] == child["generations"]["last"] == 2

    before = digest(db)
    assert_one_error_line(cli("show", "nobody", "--json", "--db", db), "nobody")
    assert digest(db) == before


@pytest.mark.e2e
def test_show_gives_a_running_runs_pace_and_eta_and_none_once_it_stops(tmp_path, cli):
    """While a run's process trains it, `show` says how long it has trained, its pace over its
    last ten generations and about how long the rest will take; once it stops (interrupted,
    resumable) it keeps the pace and drops the ETA."""
    from processes import SLOW, committed, finish, start, wait_until

    db = tmp_path / "runs.db"
    process = start("run", *SLOW, "--generations", "40", "--executor", "serial", db=db)
    wait_until(lambda: committed(db) >= 3, process, "the third committed generation")
    live = json.loads(cli("show", "1", "--json", "--db", db).stdout)
    text = " ".join(cli("show", "1", "--db", db).stdout.split())  # unwrapped
    [listed] = json.loads(cli("runs", "--json", "--db", db).stdout)
    listing = cli("runs", "--db", db).stdout
    process.send_signal(signal.SIGINT)
    assert finish(process).returncode == 130
    assert live["state"] == "RUNNING"
    last = live["generations"]
    pace = last["seconds_per_generation"]
    assert 0 < pace <= last["wall_time_s"]
    left = 40 - last["last"] - 1
    assert last["eta_s"] == pytest.approx(pace * left)
    assert f"{pace:,.1f} s a generation" in text and f"{left} generations left" in text
    per, done = listed["seconds_per_generation"], listed["generations_done"]
    assert listed["state"] == "RUNNING" and per > 0
    assert listed["eta_s"] == pytest.approx(per * (40 - done))
    header = listing.splitlines()[1].split()
    assert header[:4] == ["id", "state", "gens", "eta"]
    assert re.search(r"RUNNING +\d+/40 +(\d+ min )?\d+ s ", listing.splitlines()[2])
    stopped = json.loads(cli("show", "1", "--json", "--db", db).stdout)
    assert stopped["state"] == "INTERRUPTED" and stopped["generations"]["eta_s"] is None
    assert "generations left" not in " ".join(cli("show", "1", "--db", db).stdout.split())
    [after] = json.loads(cli("runs", "--json", "--db", db).stdout)
    assert after["eta_s"] is None and after["seconds_per_generation"] is None
    assert "eta" not in cli("runs", "--db", db).stdout.splitlines()[1].split()
