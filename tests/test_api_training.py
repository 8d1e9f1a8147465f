"""The library face that computes: ``Client.train``, ``resume``, ``branch``, ``evaluate`` and the
managing calls store what the commands store, refuse what they refuse, and a KeyboardInterrupt
leaves a run that resumes to the result it would have had."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import digest
from stores import postgres_url  # noqa: F401  (the fixture)

import antmorph
from antmorph import RunInterruptedError
from antmorph.store import DuplicateRunNameError, RunFinishedError

SETTINGS = {
    "generations": 3,
    "popsize": 4,
    "episode_steps": 20,
    "n_rules": 16,
    "merge_at": (1,),
}
"""A run with a merge after generation 0, in seconds; the same as OPTIONS on the command line."""

OPTIONS = [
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
    "--quiet",
]

EVALUATION = {"morphologies": ["standard", "FL-0.35"], "episodes": 2, "episode_steps": 20}


def _content(db: antmorph.Client, run: str, *, evaluations: bool = True) -> dict:
    """What a run stored that decides results: its export without ids, names and times."""
    content = db.export(run, content_only=True)
    return content if evaluations else {k: v for k, v in content.items() if k != "evaluations"}


def _trained_by_the_command(cli, path: Path) -> None:
    """run 1 'cli' (seed 3), its merge's branch, and run 1 scored under 'tiny'."""
    ran = cli("run", "--preset", "demo", "--seed", "3", *OPTIONS, "--name", "cli", "--db", path)
    assert ran.exit_code == 0, ran.stderr
    with antmorph.open(path) as db:
        merge = int(db.merges("cli")["merge_id"].iloc[0])
    branched = cli(  # longer than the parent: a branch to its 3 generations would repeat it
        "branch", "--from-merge", str(merge), "--generations", "4", "--executor", "serial",
        "--db", path,
    )  # fmt: skip
    assert branched.exit_code == 0, branched.stderr
    scored = cli(
        "evaluate",
        "cli",
        "--protocol",
        "tiny",
        "--morphologies",
        ",".join(EVALUATION["morphologies"]),
        "--episodes",
        "2",
        "--episode-steps",
        "20",
        "--executor",
        "serial",
        "--quiet",
        "--db",
        path,
    )
    assert scored.exit_code == 0, scored.stderr


@pytest.fixture(scope="module")
def by_command(tmp_path_factory) -> Path:
    from conftest import invoke

    path = tmp_path_factory.mktemp("cli") / "runs.db"
    _trained_by_the_command(invoke, path)
    return path


def test_train_branch_and_evaluate_from_python_store_what_the_commands_store(by_command, tmp_path):
    with antmorph.open(tmp_path / "py.db", write=True, create=True) as db:
        reports = []
        run = db.train(
            "demo", seed=3, name="py", executor="serial", on_generation=reports.append, **SETTINGS
        )
        assert (run.name, run.state, run.preset, run.seed) == ("py", "FINISHED", "demo", 3)
        assert [r.generation for r in reports] == [0, 1, 2]
        assert [r.merged_to for r in reports] == [8, None, None]
        merge = int(db.merges("py")["merge_id"].iloc[0])
        child = db.branch(merge, generations=4, executor="serial")
        assert child.parent.name == "py" and child.config.merge_at == ()
        scores = db.evaluate("py", "tiny", executor="serial", **EVALUATION)
        assert scores["complete"] and scores["added"] == 4 and scores["protocol"] == "tiny"
        with antmorph.open(by_command) as theirs:
            assert _content(db, "py") == _content(theirs, "cli")
            assert _content(db, child.name) == _content(theirs, "cli-8rules")
            ours, their = db.table1("tiny"), theirs.table1("tiny")
            assert ours.drop(columns="runs").equals(their.drop(columns="runs"))
        again = db.evaluate("py", "tiny", executor="serial", **EVALUATION)
        assert again["added"] == 0 and again["novel"] == scores["novel"]
    # what `evaluate --json` prints for the command's run, the same summary but its id and name
    import shutil

    from conftest import invoke

    shutil.copyfile(by_command, tmp_path / "cli.db")  # the module's database stays as it was
    printed = invoke("evaluate", "cli", "--protocol", "tiny", "--json", "--executor", "serial",
                     "--quiet", "--db", tmp_path / "cli.db", check=True)  # fmt: skip
    [theirs] = json.loads(printed.stdout)
    differ = {"id", "name"}
    assert {k: v for k, v in theirs.items() if k not in differ} == {
        k: v for k, v in again.items() if k not in differ
    }


def test_a_keyboard_interrupt_in_train_leaves_a_run_that_resume_finishes_exactly(
    by_command, tmp_path
):
    def stop_after_generation_1(report) -> None:
        if report.generation == 1:
            raise KeyboardInterrupt

    with antmorph.open(tmp_path / "py.db", write=True, create=True) as db:
        with pytest.raises(RunInterruptedError) as stopped:
            db.train(
                "demo",
                seed=3,
                name="py",
                executor="serial",
                on_generation=stop_after_generation_1,
                **SETTINGS,
            )
        assert stopped.value.generation == 2 and db.run("py").state == "INTERRUPTED"
        before = digest(tmp_path / "py.db")
        with pytest.raises(DuplicateRunNameError) as taken:  # before: the bare name clash
            db.train("demo", seed=3, name="py", executor="serial", **SETTINGS)
        on = f"--db {tmp_path / 'py.db'}"  # its database, whatever the process's last --db
        assert str(taken.value).endswith(
            f"; it is INTERRUPTED: antmorph resume py {on} continues it, antmorph rm py {on} "
            "removes it, or give the new run another name"
        ), taken.value
        assert digest(tmp_path / "py.db") == before
        resumed = db.resume("py", executor="pool", workers=2)  # another executor: same result
        assert resumed.state == "FINISHED"
        assert [p.kind for p in resumed.provenance] == ["start", "resume"]
        with antmorph.open(by_command) as theirs:
            assert _content(db, "py", evaluations=False) == _content(
                theirs, "cli", evaluations=False
            )
        with pytest.raises(RunFinishedError, match="FINISHED; nothing to resume"):
            db.resume("py", executor="serial")


TRAIN_IN_A_SCRIPT = """
import sys

import antmorph
from antmorph import RunInterruptedError

with antmorph.open(sys.argv[1], write=True, create=True) as db:
    try:
        db.train("demo", seed=3, name="py", generations=8, popsize=4, episode_steps=400,
                 n_rules=16, merge_at=(), workers=2)
    except RunInterruptedError as stopped:
        print("interrupted", stopped.run_id, stopped.generation, db.run("py").state)
"""


@pytest.mark.e2e
def test_ctrl_c_in_a_python_script_training_on_workers_stores_an_interrupted_run(tmp_path):
    """A real SIGINT, as a terminal sends it, to a script whose ``train`` runs on two worker
    processes: the script gets RunInterruptedError with the run stored INTERRUPTED, its workers
    go, and ``resume`` finishes the run."""
    import signal
    import subprocess
    import sys

    from processes import committed, default_sigint, descendants, finish, gone_within, wait_until

    db = tmp_path / "runs.db"
    script = subprocess.Popen(
        [sys.executable, "-c", TRAIN_IN_A_SCRIPT, str(db)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    wait_until(lambda: committed(db) >= 2, script, "two committed generations")
    family = descendants(script.pid)
    script.send_signal(signal.SIGINT)
    done = finish(script)
    assert done.returncode == 0, done.stderr
    word, run_id, generations, state = done.stdout.split()
    assert (word, run_id, state) == ("interrupted", "1", "INTERRUPTED")
    assert int(generations) == committed(db) >= 2
    assert "Traceback" not in done.stderr, done.stderr
    assert gone_within(family) is not None, "a worker outlived the interrupted train"
    with antmorph.open(db, write=True) as resumed:
        assert resumed.resume("py", executor="serial").state == "FINISHED"
        assert resumed.generations("py")["generation"].tolist() == list(range(8))


TRAIN_FROM_STDIN = """
import sys

import antmorph
from antmorph.store import DuplicateRunNameError

with antmorph.open(sys.argv[1], write=True, create=True) as db:
    try:
        run = db.train("demo", name="piped", generations=2, popsize=4, episode_steps=20,
                       n_rules=16, merge_at=(1,), workers=2)
        print("trained", run.state)
    except DuplicateRunNameError as taken:
        print("taken:", taken)
"""


@pytest.mark.e2e
def test_a_script_fed_through_stdin_trains_on_workers_and_a_taken_name_says_what_to_do(tmp_path):
    """``python - <<EOF`` has a main module with no file (``__file__ == "<stdin>"``). Before:
    every worker tried to import it and died (``WorkerDeathError: 3 worker processes died …
    exit code 1``), and the same script again raised the bare DuplicateRunNameError of the
    failed run."""
    import subprocess
    import sys

    db = tmp_path / "runs.db"

    def piped() -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-", str(db)],
            input=TRAIN_FROM_STDIN,
            capture_output=True,
            text=True,
            timeout=300,
            cwd=tmp_path,
        )

    first = piped()
    assert first.returncode == 0 and first.stdout == "trained FINISHED\n", first.stderr
    again = piped()
    assert again.returncode == 0, again.stderr
    assert again.stdout == (
        f"taken: a run named 'piped' already exists in {db}; it is FINISHED: give the new run "
        f"another name, or remove it first (antmorph rm piped --db {db})\n"
    )


def test_every_write_of_a_read_only_client_is_refused_and_changes_no_byte(by_command):
    before = digest(by_command)
    with antmorph.open(by_command) as db:
        merge = int(db.merges("cli")["merge_id"].iloc[0])
        writes = [
            lambda: db.train("demo", executor="serial", **SETTINGS),
            lambda: db.resume("cli", executor="serial"),
            lambda: db.branch(merge, executor="serial"),
            lambda: db.evaluate("cli", "tiny", executor="serial"),
            lambda: db.rename("cli", "other"),
            lambda: db.tag("cli", "x"),
            lambda: db.note("cli", "x"),
            lambda: db.rm("cli", branches=True),
        ]
        for write in writes:
            with pytest.raises(
                ValueError, match=r"open it with antmorph.open\(\.\.\., write=True\)"
            ):
                write()
    assert digest(by_command) == before
    with pytest.raises(ValueError, match="write=True"):
        antmorph.open(by_command.parent / "new.db", create=True)
    assert not (by_command.parent / "new.db").exists()


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"popsize": 3}, "popsize must be even"),
        ({"popsize": "eight"}, "popsize takes an integer"),
        ({"popsize": 4.0}, "popsize takes an integer"),
        ({"hidden": 64}, "hidden takes integers"),
        ({"merge_at": (2, 1)}, "merge generations must increase"),
        ({"n_rule": 16}, "did you mean n_rules"),
        ({"protocol": "walk"}, "unknown setting 'protocol'"),
    ],
)
def test_bad_settings_from_python_are_one_clear_error_and_store_nothing(
    by_command, tmp_path, settings, message
):
    import shutil

    path = tmp_path / "runs.db"
    shutil.copyfile(by_command, path)
    before = digest(path)
    with antmorph.open(path, write=True) as db, pytest.raises(ValueError, match=message):
        db.train("demo", executor="serial", **(SETTINGS | settings))
    assert digest(path) == before


def test_bad_arguments_from_python_are_refused_before_anything_is_stored(by_command, tmp_path):
    import shutil

    from antmorph.exec.base import available_cores
    from antmorph.exec.factory import WORKERS_PER_CORE_LIMIT

    too_many = WORKERS_PER_CORE_LIMIT * available_cores() + 1  # past the limit on any machine

    path = tmp_path / "runs.db"
    shutil.copyfile(by_command, path)
    before = digest(path)
    with antmorph.open(path, write=True) as db:
        merge = int(db.merges("cli")["merge_id"].iloc[0])
        refusals = [
            (lambda: db.train("no-such-preset"), ValueError, "unknown preset"),
            (lambda: db.train("demo", seed=-1), ValueError, "seed must be 0"),
            (lambda: db.train("demo", seed=1.5), TypeError, "seed must be an integer"),
            (lambda: db.train("demo", executor="threads"), ValueError, "unknown executor"),
            (
                lambda: db.train("demo", workers=too_many, **SETTINGS),
                ValueError,
                f"workers={too_many}",
            ),
            (lambda: db.branch(merge, n_rules=4), ValueError, r"cannot set n_rules \(settings\)"),
            (lambda: db.branch(merge, generations=0), ValueError, "positive integer"),
            (lambda: db.evaluate("cli", "tiny", episodes=0), ValueError, "positive integer"),
            (lambda: db.evaluate("cli", morphologies=["FL-9"]), ValueError, "ankle length"),
        ]
        for refused, kind, message in refusals:
            with pytest.raises(kind, match=message):
                refused()
    assert digest(path) == before


def test_managing_runs_from_python_as_the_commands_do(by_command, tmp_path):
    import shutil

    path = tmp_path / "runs.db"
    shutil.copyfile(by_command, path)
    with antmorph.open(path, write=True) as db:
        assert db.rename("cli", "walker").name == "walker"
        assert db.tag("walker", "paper", "seed3").tags == ("paper", "seed3")
        assert db.tag("walker", "seed3", remove=True).tags == ("paper",)
        assert db.note(1, "the first try").note == "the first try"
        assert db.note(1, None).note is None
        with pytest.raises(ValueError, match="branches=True deletes them too"):
            db.rm("walker")
        assert db.runs()["name"].tolist() == ["walker", "cli-8rules"] and db.studies().empty
        gone = db.rm("walker", branches=True)
        assert [run.name for run in gone] == ["walker", "cli-8rules"] and db.runs().empty


def test_compare_figures_verify_check_and_backup_from_python_are_the_commands(
    by_command, tmp_path, cli
):
    import json
    import shutil

    path = tmp_path / "runs.db"
    shutil.copyfile(by_command, path)
    with antmorph.open(path, write=True) as db:
        db.evaluate("cli-8rules", "tiny", executor="serial", **EVALUATION)
        frame = db.compare("cli", "cli-8rules", protocol="tiny")
        printed = cli("compare", "cli", "cli-8rules", "--protocol", "tiny", "--json", "--db", path)
        assert printed.exit_code == 0, printed.stderr
        theirs = json.loads(printed.stdout)["comparisons"]
        assert frame["metric"].tolist() == ["original", "novel", "worst_novel"]
        assert frame["metric"].tolist() == [c["metric"] for c in theirs]
        assert frame["difference"].tolist() == [c["difference"] for c in theirs]
        assert frame["sentence"].tolist() == [c["sentence"] for c in theirs]
        assert not frame["enough_runs"].any()  # 1 run a side: no test, and it says so

        written = db.figures(tmp_path / "py-figures", "tiny", strip_steps=20)
        assert all(p.stat().st_size > 0 for p in written)
        plots = tmp_path / "cli-figures"
        report = ("report", "--protocol", "tiny", "--plots", plots, "--strip-steps", "20")
        assert cli(*report, "--db", path).exit_code == 0
        assert sorted(p.name for p in written) == sorted(p.name for p in plots.iterdir())

        checked = db.verify("cli", generations=2, episodes=2, executor="serial")
        kinds = [check.kind for check in checked.checks]
        assert not checked.differs and checked.replayed == len(kinds)
        # the summaries, 2 generations and the last, the merge, 2 episodes
        assert kinds == ["summaries", *["training"] * 3, "merge", *["evaluation"] * 2], kinds
        assert checked.to_json()["verdict"] == "ok"
    with antmorph.open(path) as reader:  # these read only: a read-only client does them
        assert reader.check() == []
        size = reader.backup(tmp_path / "copy.db")
        assert size == (tmp_path / "copy.db").stat().st_size
        with antmorph.open(tmp_path / "copy.db") as copy:
            assert _content(copy, "cli") == _content(reader, "cli")
        with pytest.raises(Exception, match="never overwrites"):
            reader.backup(tmp_path / "copy.db")
        assert not reader.verify("cli-8rules", generations=1, episodes=0, executor="serial").differs
        with pytest.raises(ValueError, match="generations must be a count"):
            reader.verify("cli", generations=-1)


@pytest.mark.postgres
def test_train_and_evaluate_from_python_on_postgresql(postgres_url, by_command):  # noqa: F811
    with antmorph.open(postgres_url, write=True, create=True) as db:
        db.train("demo", seed=3, name="py", executor="serial", **SETTINGS)
        db.evaluate("py", "tiny", executor="serial", **EVALUATION)
        with antmorph.open(by_command) as theirs:
            assert _content(db, "py") == _content(theirs, "cli")
