"""`antmorph verify`: stored generations, merges and evaluation episodes replay bit for bit on
this install, a changed value or setting is named, and the database is never written.

Tiny real runs (population 4, 20 steps, hidden (4, 4)) on real SQLite files and a real
PostgreSQL server; a real run process SIGKILLed right after its second committed generation.
"""

from __future__ import annotations

import json
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
from contextlib import closing
from pathlib import Path

import processes
import pytest
from click.testing import CliRunner
from conftest import assert_one_error_line, digest
from stores import postgres_url  # noqa: F401  (the fixture)

from antmorph.store import RunStore, encode_float64
from antmorph.store.integrity import checksum
from antmorph.verify import spread, spread_across

pytestmark = pytest.mark.xdist_group("test_verify")  # `trained`, built once

DATA = Path(__file__).parent / "data"
TINY = [
    "--popsize",
    "4",
    "--episode-steps",
    "20",
    "--set",
    "hidden=4,4",
    "--checkpoint-every",
    "1",
    "--executor",
    "serial",
    "--quiet",
]
HEBBIAN = ["--preset", "demo", "--generations", "3", "--set", "n_rules=16", "--merge-at", "1"]
STATIC = ["--preset", "small-static", "--generations", "3", "--seed", "2"]
BODIES = ["--morphologies", "standard,FL-0.35,BR-0.36", "--episodes", "2", "--episode-steps", "20"]
SERIAL = ["--executor", "serial", "--quiet"]


def antmorph(*args: str):
    """The CLI in this process (module fixtures cannot take the function-scoped ``cli``)."""
    from antmorph.cli import main

    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, (args, result.stdout, result.stderr)
    return result


def files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def lines(result, kind: str) -> list[str]:
    return [line for line in result.stdout.splitlines() if line.startswith(kind)]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A static run and a Hebbian run with a merge, each evaluated on three bodies."""
    db = tmp_path_factory.mktemp("trained") / "runs.db"
    antmorph("run", *HEBBIAN, *TINY, "--name", "heb", "--db", db)
    antmorph("run", *STATIC, *TINY, "--name", "static", "--db", db)
    for run in ("heb", "static"):
        antmorph("evaluate", run, *BODIES, *SERIAL, "--db", db)
    sqlite3.connect(db).close()
    return db


@pytest.fixture
def copy(trained, tmp_path) -> Path:
    """The trained database in a directory of its own, for a test that changes it."""
    target = tmp_path / "runs.db"
    shutil.copyfile(trained, target)
    return target


# -- it replays -----------------------------------------------------------------------------------


EXECUTORS = {
    "serial": ["--executor", "serial"],
    "pool": ["--workers", "2"],
    "ray": ["--executor", "ray", "--workers", "2"],
}


@pytest.mark.parametrize(
    "executor",
    [
        pytest.param(
            args,
            id=name,
            marks=[]
            if name == "serial"
            else [pytest.mark.slow] + ([pytest.mark.ray] if name == "ray" else []),
        )
        for name, args in EXECUTORS.items()
    ],
)
def test_a_fresh_run_replays_bit_for_bit_and_the_file_is_untouched(cli, trained, executor):
    before, listing = digest(trained), files(trained.parent)
    result = cli("verify", "heb", "static", "--db", trained, *executor, "--quiet")
    assert result.exit_code == 0, result.stdout + result.stderr
    training = lines(result, "training")
    # the first, middle and last generation of each run, each from the state before it
    assert len(training) == 6 and all(" ok " in line for line in training), training
    assert "from the run's initial state" in training[0]
    assert "from the checkpoint after generation 1" in training[2]
    assert "4 fitnesses, env steps, σ and lr, rule count, ES state, assignment" in training[1]
    (merge,) = lines(result, "merge")
    assert "generation 0" in merge and " ok " in merge and "16 → 8 rules" in merge
    evaluation = lines(result, "evaluation")
    assert len(evaluation) == 10 and all(" ok " in line for line in evaluation)
    assert lines(result, "summaries") == [
        line for line in result.stdout.splitlines() if "generations 0–2" in line and " ok " in line
    ]  # every generation's mean, max, min and std against its fitness, one line per run
    assert result.stdout.splitlines()[-1].startswith("verdict: ok: 19 checks of 2 runs")
    assert digest(trained) == before and files(trained.parent) == listing


def test_a_backup_copy_not_in_wal_mode_is_read_read_only(cli, trained, tmp_path):
    """A read-write connection would switch the copy to WAL (its header's bytes change)."""
    backup = tmp_path / "backup.db"
    cli("db", "backup", str(backup), "--db", trained)
    before = digest(backup)
    result = cli("verify", "heb", "--db", backup, "--generations", "1", "--episodes", "1", *SERIAL)
    assert result.exit_code == 0, result.stdout + result.stderr
    assert digest(backup) == before and files(tmp_path) == ["backup.db"]


def test_the_json_keeps_every_check_and_the_provenance(cli, trained):
    result = cli("verify", "heb", "--db", trained, "--json", *SERIAL)
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["verdict"] == "ok"
    (run,) = report["runs"]
    kinds = [(check["kind"], check["status"]) for check in run["checks"]]
    assert (
        kinds
        == [("summaries", "ok")]
        + [("training", "ok")] * 3
        + [("merge", "ok")]
        + [("evaluation", "ok")] * 5
    )
    assert run["checks"][1]["generation"] == 0 and run["checks"][1]["differences"] == []
    session = run["provenance"]["sessions"][0]
    assert session["kind"] == "start"
    assert session["environment"]["versions"]["antmorph"] is not None
    assert session["environment"]["unrecorded"] == []  # numba and the CPU are recorded too
    here = run["provenance"]["this_install"]
    assert here["versions"]["numba"] is not None and here["unrecorded"] == []


NO_SUCH_CORE = "NoSuchCore"
"""An OpenBLAS core type no machine has: a faked record must differ from every install, or the
test's verdict depends on the machine (SkylakeX, the fake once used, is what many CPUs get)."""


def test_what_the_run_recorded_otherwise_is_named(cli, copy):
    """The provenance of the run's start, edited as if made elsewhere: each change is named."""
    with sqlite3.connect(copy) as connection:
        tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master")}
        for table in ["runs", "run_sessions"] if "run_sessions" in tables else ["runs"]:
            column = "id" if table == "runs" else "run_id"
            ((text,),) = connection.execute(
                f"SELECT provenance FROM {table} WHERE {column} = "
                "(SELECT id FROM runs WHERE name = 'heb')"
            ).fetchall()
            provenance = json.loads(text)
            provenance["versions"]["numpy"] = "1.0.0"
            provenance["cpu"] = {
                "model": "Other CPU",
                "flags": [*provenance["cpu"]["flags"], "fakeflag"],
            }
            for pool in provenance["threadpools"]:
                pool["architecture"] = NO_SUCH_CORE
            connection.execute(
                f"UPDATE {table} SET provenance = ? WHERE {column} = "
                "(SELECT id FROM runs WHERE name = 'heb')",
                (json.dumps(provenance),),
            )
    sqlite3.connect(copy).close()
    result = cli("verify", "heb", "--db", copy, "--generations", "1", "--episodes", "1", *SERIAL)
    assert result.exit_code == 0  # the numbers still replay: only what the run recorded changed
    (line,) = [line for line in lines(result, "provenance") if "differs from start" in line]
    report = json.loads(
        cli(
            "verify",
            "heb",
            "--db",
            copy,
            "--json",
            "--generations",
            "0",
            "--episodes",
            "0",
            *SERIAL,
        ).stdout
    )
    here = report["runs"][0]["provenance"]["this_install"]
    assert f"numpy 1.0.0 → {here['versions']['numpy']}" in line
    assert f"({NO_SUCH_CORE}) → " in line and "CPU model Other CPU → " in line
    assert "CPU flags 1 missing here: fakeflag → none new here" in line


def test_episodes_are_sampled_across_bodies_then_round_after_round(cli, trained):
    three = lines(
        cli("verify", "heb", "--db", trained, "--generations", "0", "--episodes", "3", *SERIAL),
        "evaluation",
    )
    assert [line.split()[1] for line in three] == ["standard", "FL-0.35", "BR-0.36"]
    four = lines(
        cli("verify", "heb", "--db", trained, "--generations", "0", "--episodes", "4", *SERIAL),
        "evaluation",
    )
    assert [" ".join(line.split()[1:3]) for line in four] == [
        "standard #0",
        "FL-0.35 #0",
        "BR-0.36 #0",
        "standard #1",
    ]
    assert spread(list(range(10)), 3) == [0, 4, 9]  # first, middle (round half to even), last
    assert spread_across([["a0", "a1"], ["b0"], ["c0"], ["d0"]], 2) == ["a0", "c0"]


KILLED_RUN = textwrap.dedent(
    """
    import sys
    from antmorph.evolution import loop
    from antmorph.exec import SerialExecutor
    from antmorph.evolution.config import RunConfig
    from antmorph.store import RunStore

    config = RunConfig.of("hebbian", hidden=(4, 4), n_rules=16, generations=5, popsize=4,
                       episode_steps=20, merge_at=(3,), checkpoint_every=2)

    def wait_after_second(report):  # called once the generation is committed
        if report.generation == 1:
            print("committed", report.generation, flush=True)
            sys.stdin.readline()  # killed here

    with RunStore(sys.argv[1]) as store:
        loop.start(store, config, 7, SerialExecutor(), name="killed",
                         listener=wait_after_second)
    """
)


def as_if_made_by_an_older_antmorph(db: Path, run: str) -> None:
    """Drop what antmorph 0.3 did not record (numba, the CPU) from the run's provenance."""
    with sqlite3.connect(db) as connection:
        ((text,),) = connection.execute("SELECT provenance FROM runs WHERE name = ?", (run,))
        provenance = json.loads(text)
        del provenance["versions"]["numba"], provenance["cpu"]
        connection.execute(
            "UPDATE runs SET provenance = ? WHERE name = ?", (json.dumps(provenance), run)
        )
    sqlite3.connect(db).close()


@pytest.mark.e2e
def test_a_run_killed_after_a_commit_and_resumed_replays(cli, tmp_path):
    db = tmp_path / "runs.db"
    process = subprocess.Popen(
        [sys.executable, "-c", KILLED_RUN, str(db)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert process.stdout.readline().split() == ["committed", "1"], process.stderr.read()
    process.send_signal(signal.SIGKILL)
    process.communicate(timeout=60)
    assert process.returncode == -signal.SIGKILL
    stale = cli("verify", "killed", "--db", db, "--generations", "9", *SERIAL)
    assert stale.exit_code == 0, stale.stdout + stale.stderr
    # generation 0 from the initial state; generation 1, the last, whose checkpoint before it
    # was not kept, from the replay of generation 0 (ending in the stored latest state)
    training = lines(stale, "training")
    assert [line.split()[2] for line in training] == ["0", "1"]
    assert "continued from the replay of generation 0" in training[1] and "ES state" in training[1]
    as_if_made_by_an_older_antmorph(db, "killed")
    resumed = cli("resume", "killed", *SERIAL, "--db", db)
    assert resumed.exit_code == 0 and "numba" not in resumed.stderr  # not recorded: not a change
    before = digest(db)
    result = cli("verify", "killed", "--db", db, "--generations", "9", *SERIAL)
    assert result.exit_code == 0, result.stdout + result.stderr
    training = lines(result, "training")
    # every generation after a kept checkpoint (every 2nd, and the merge's): 0 (from the start),
    # 2 (after 1, where the resume began), 3 (after the merge in 2), 4 (after 3)
    assert [line.split()[2] for line in training] == ["0", "2", "3", "4"]
    assert all(" ok " in line for line in training), training
    assert " ok " in lines(result, "merge")[0]
    if hasattr(RunStore, "provenance_history"):
        assert "resumed under" in result.stdout
    assert digest(db) == before


def test_the_schema_1_database_replays_after_an_upgrade(cli, tmp_path):
    db = tmp_path / "schema1.db"
    shutil.copyfile(DATA / "schema1.sqlite", db)
    cli("db", "upgrade", "--db", db)
    before = digest(db)
    result = cli("verify", "heb-s3", "static-s1", "heb-s3-8rules", "--db", db, *SERIAL)
    assert result.exit_code == 0, result.stdout + result.stderr
    # heb-s3: 0, 2 (after the merge) and its last, 3, on from 2; static-s1 and the branch
    # heb-s3-8rules: their first generation and their last on from it
    assert len(lines(result, "training")) == 7 and len(lines(result, "merge")) == 1
    assert "from merge event 1 it branched from" in result.stdout
    # schema 1 did not keep an evaluation's episode length: said, not guessed
    assert "stored before schema 2" in result.stdout
    assert "antmorph 0.1.0 → " in result.stdout  # the version it was made with, against this one
    assert digest(db) == before


# -- it finds what differs ------------------------------------------------------------------------


def alter_fitness(
    db: Path, run: str, generation: int, index: int, by: float | None = None, *, summaries=False
) -> float:
    """Change one stored fitness by ``by`` (default: one unit in the last place) with a
    matching checksum, as an attacker would; ``summaries``: and the generation's summary
    columns to match (computed as the store computes them), so that only a replay can tell."""
    import numpy as np

    from antmorph.store.runs import fitness_summary

    with closing(sqlite3.connect(db)) as connection, connection:
        (blob,) = connection.execute(
            "SELECT fitness FROM generations JOIN runs ON runs.id = run_id "
            "WHERE runs.name = ? AND generation = ?",
            (run, generation),
        ).fetchone()
        fitness = np.frombuffer(blob, "<f8").copy()
        fitness[index] = np.nextafter(fitness[index], np.inf) if by is None else fitness[index] + by
        altered = encode_float64(fitness)
        derived = fitness_summary(fitness) if summaries else {}
        assignments = "".join(f", {column} = :{column}" for column in derived)
        connection.execute(
            f"UPDATE generations SET fitness = :fitness, fitness_crc32 = :crc{assignments} "
            "WHERE generation = :generation AND run_id = (SELECT id FROM runs WHERE name = :run)",
            {"fitness": altered, "crc": checksum(altered), "generation": generation, "run": run}
            | derived,
        )
    return float(fitness[index])


def test_an_altered_fitness_fails_naming_the_generation_and_the_value(cli, copy):
    altered = alter_fitness(copy, "heb", 1, 2, summaries=True)
    assert cli("db", "check", "--db", copy).exit_code == 0  # checksum, summaries: only a replay
    before = digest(copy)
    result = cli("verify", "heb", "--db", copy, *SERIAL)
    assert result.exit_code == 1, result.stderr
    (line,) = [line for line in lines(result, "training") if "DIFFERS" in line]
    assert line.split()[:3] == ["training", "generation", "1"]
    assert f"fitness[2]: stored {altered!r} replayed " in line
    assert result.stdout.splitlines()[-1].startswith("verdict: DIFFERS: 1 of 10 checks")
    assert "training generation 1 (fitness)" in result.stdout.splitlines()[-1]
    report = json.loads(cli("verify", "heb", "--db", copy, "--json", *SERIAL).stdout)
    assert report["verdict"] == "differs"
    (bad,) = [check for check in report["runs"][0]["checks"] if check["status"] == "differs"]
    assert (bad["generation"], bad["differences"][0]["index"]) == (1, 2)
    assert bad["differences"][0]["stored"] == altered
    assert digest(copy) == before


def test_an_altered_fitness_in_the_last_generation_fails_whatever_is_sampled(cli, copy):
    """Issue 31: `--generations 1` replayed generation 1 of 0–2 only, so a fitness changed in
    the last generation (checksum recomputed) gave verdict ok."""
    altered = alter_fitness(copy, "heb", 2, 1, summaries=True)
    before = digest(copy)
    result = cli("verify", "heb", "--db", copy, "--generations", "1", "--episodes", "0", *SERIAL)
    assert result.exit_code == 1, result.stdout + result.stderr
    training = lines(result, "training")
    assert [line.split()[2] for line in training] == ["1", "2"]  # the sample, and the last
    (line,) = [line for line in training if "DIFFERS" in line]
    assert line.split()[:3] == ["training", "generation", "2"]
    assert f"fitness[1]: stored {altered!r} replayed " in line
    assert digest(copy) == before


def test_the_last_generation_is_replayed_on_from_the_last_state_kept_before_it(cli, tmp_path):
    """A snapshot every 3 generations of 5 keeps the states after generations 2 and 4: the
    state before generation 4 is gone, so generation 4 was never replayed. It is replayed on
    from generation 3's replay, and ends in the stored latest state."""
    db = tmp_path / "runs.db"
    antmorph(
        "run", *STATIC[:2], "--generations", "5", *TINY, "--checkpoint-every", "3",
        "--name", "five", "--db", db,
    )  # fmt: skip
    result = cli("verify", "five", "--db", db, "--generations", "1", *SERIAL)
    assert result.exit_code == 0, result.stdout + result.stderr
    training = lines(result, "training")
    assert [line.split()[2] for line in training] == ["3", "4"]
    assert "from the checkpoint after generation 2" in training[0]
    assert "continued from the replay of generation 3" in training[1]
    assert "ES state" in training[1] and " ok " in training[1]  # the stored latest state
    alter_fitness(db, "five", 4, 0, by=1e-9, summaries=True)
    before = digest(db)
    altered = cli("verify", "five", "--db", db, "--generations", "1", *SERIAL)
    assert altered.exit_code == 1
    (line,) = [line for line in lines(altered, "training") if "DIFFERS" in line]
    assert line.split()[:3] == ["training", "generation", "4"] and "fitness[0]" in line
    assert digest(db) == before


def test_a_fitness_changed_where_no_replay_samples_it_is_named_by_its_summaries(cli, copy):
    """Issue 31: a fitness changed by 1e-9 (checksum recomputed) in a generation verify does
    not replay passed verify and db check, while the generation's mean no longer fits it."""
    alter_fitness(copy, "heb", 0, 1, by=1e-9)
    before = digest(copy)
    result = cli("verify", "heb", "--db", copy, "--generations", "1", "--episodes", "0", *SERIAL)
    assert result.exit_code == 1, result.stdout
    assert "0" not in [line.split()[2] for line in lines(result, "training")]  # not replayed
    (line,) = lines(result, "summaries")
    assert line.split()[:4] == ["summaries", "generations", "0–2", "DIFFERS"]
    assert "generation 0 fitness_mean: stored " in line
    assert "summaries generations 0–2 (generation 0 fitness_mean)" in result.stdout
    checked = cli("db", "check", "--db", copy)
    assert checked.exit_code == 1
    # the mean and std move; the max or min too if the changed one is either
    assert "generations.fitness_mean, " in checked.stdout or "fitness_mean and " in checked.stdout
    assert " of run 'heb' (id 1), generation 0, are " in checked.stdout
    assert digest(copy) == before


@pytest.mark.parametrize("column", ["fitness_mean", "fitness_max"])
def test_a_summary_column_edited_alone_is_named_by_verify_and_db_check(cli, copy, column):
    """Issue 31: the summary columns have no checksum; `runs`' best mean and the report's
    curves are drawn from them, and an edit of one alone passed both checks."""
    with closing(sqlite3.connect(copy)) as connection, connection:
        (stored,) = connection.execute(
            f"SELECT {column} FROM generations WHERE run_id = 1 AND generation = 1"
        ).fetchone()
        connection.execute(
            f"UPDATE generations SET {column} = 106.06 WHERE run_id = 1 AND generation = 1"
        )
    before = digest(copy)
    result = cli("verify", "heb", "--db", copy, "--generations", "0", "--episodes", "0", *SERIAL)
    assert result.exit_code == 1
    (line,) = lines(result, "summaries")
    assert f"generation 1 {column}: stored 106.06 replayed {stored!r}" in line
    report = json.loads(cli("verify", "heb", "--db", copy, "--json", *SERIAL).stdout)
    (bad,) = [check for check in report["runs"][0]["checks"] if check["status"] == "differs"]
    assert (bad["kind"], bad["generation"]) == ("summaries", 1)
    checked = cli("db", "check", "--db", copy)
    assert checked.exit_code == 1 and checked.stdout.count("\n") == 1, checked.stdout
    assert (
        f"generations.{column} of run 'heb' (id 1), generation 1, is 106.06 where its fitness "
        f"vector gives {stored!r}" in checked.stdout
    )
    assert digest(copy) == before


def test_an_altered_evaluation_score_fails_naming_the_episode(cli, copy):
    with sqlite3.connect(copy) as connection:
        connection.execute(
            "UPDATE evaluations SET score = score + 0.5 WHERE morphology = 'FL-0.35' AND "
            "episode = 1 AND batch_id IN (SELECT evaluation_batches.id FROM evaluation_batches "
            "JOIN runs ON runs.id = run_id WHERE runs.name = 'static')"
        )
    sqlite3.connect(copy).close()
    before = digest(copy)
    result = cli("verify", "static", "--db", copy, "--episodes", "6", *SERIAL)
    assert result.exit_code == 1
    (line,) = [line for line in lines(result, "evaluation") if "DIFFERS" in line]
    assert "FL-0.35 #1" in line and "score: stored " in line and "progress" not in line
    assert all(" ok " in line for line in lines(result, "training"))
    assert "evaluation FL-0.35 #1 (score)" in result.stdout.splitlines()[-1]
    assert digest(copy) == before


def test_a_forced_port_version_or_training_protocol_differs(cli, trained, tmp_path):
    before = digest(trained)
    port = cli("verify", "heb", "--db", trained, "--force-port-version", "1", *SERIAL)
    assert port.exit_code == 1
    assert "port version 1 forced (the run's: 2)" in port.stdout
    assert all("DIFFERS" in line for line in lines(port, "training") + lines(port, "evaluation"))
    assert " ok " in lines(port, "merge")[0]  # K-Means does not depend on the body
    assert port.stdout.splitlines()[-1].startswith("verdict: DIFFERS")
    assert digest(trained) == before
    db = tmp_path / "hml.db"  # the HML protocol needs more steps than its 40-step burn-in
    antmorph(
        "run",
        "--preset",
        "small-static",
        "--generations",
        "1",
        "--popsize",
        "4",
        "--episode-steps",
        "45",
        "--set",
        "hidden=4,4",
        *SERIAL,
        "--name",
        "long",
        "--db",
        db,
    )
    protocol = cli("verify", "long", "--db", db, "--force-training-protocol", "hml", *SERIAL)
    assert protocol.exit_code == 1
    assert "training protocol hml forced (the run's: antbullet)" in protocol.stdout
    (line,) = lines(protocol, "training")
    assert "DIFFERS  fitness[0]: stored " in line
    same = cli("verify", "long", "--db", db, "--force-training-protocol", "antbullet", *SERIAL)
    assert same.exit_code == 0, same.stdout


def test_user_errors_are_one_line_and_leave_the_file_alone(cli, trained):
    before = digest(trained)
    cases = [
        (("verify", "nope"), "no run with name 'nope'"),
        (("verify", "heb", "99"), "no run with id 99"),
        (("verify", "heb", "--force-port-version", "9"), "port version"),
        (("verify", "heb", "--force-training-protocol", "nope"), "unknown training protocol"),
        (("verify", "static", "--force-training-protocol", "hml"), "40 burn-in steps"),
        (("verify", "heb", "--episodes", "-1"), "--episodes"),
    ]
    for args, fragment in cases:
        assert_one_error_line(cli(*args, "--db", trained, *SERIAL), fragment)
    assert digest(trained) == before
    missing = trained.parent / "none.db"
    assert_one_error_line(cli("verify", "heb", "--db", missing), "no antmorph database")
    assert not missing.exists()


# -- PostgreSQL -----------------------------------------------------------------------------------


def postgres_content(url: str) -> dict[str, tuple[int, str]]:
    """Every table's row count and a hash of all its rows."""
    import psycopg
    from sqlalchemy.engine import make_url

    plain = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    with psycopg.connect(plain) as connection:
        tables = [
            row[0]
            for row in connection.execute(
                "SELECT tablename FROM pg_tables WHERE schemaname = 'public' ORDER BY tablename"
            )
        ]
        rows = "md5(coalesce(string_agg(t::text, ',' ORDER BY t::text), ''))"
        return {
            table: connection.execute(f'SELECT count(*), {rows} FROM "{table}" t').fetchone()
            for table in tables
        }


@pytest.mark.postgres
def test_it_replays_on_postgresql_and_writes_nothing(cli, postgres_url):  # noqa: F811
    antmorph("run", *HEBBIAN, *TINY, "--name", "heb", "--db", postgres_url)
    antmorph("evaluate", "heb", *BODIES, *SERIAL, "--db", postgres_url)
    before = postgres_content(postgres_url)
    assert before["generations"][0] == 3
    result = cli("verify", "heb", "--db", postgres_url, *SERIAL)
    assert result.exit_code == 0, result.stdout + result.stderr
    assert result.stdout.splitlines()[-1].startswith("verdict: ok: 10 checks of 1 run")
    assert postgres_content(postgres_url) == before


@pytest.mark.e2e
def test_a_fresh_verify_process_names_no_blas_change_that_is_none(trained):
    """The BLAS libraries a provenance lists are those loaded in its process at that moment; a
    `verify` process that has not loaded scipy's own OpenBLAS yet (a static run needs no
    K-Means) must not report the run's two libraries against its one as a change."""
    result = processes.antmorph(
        "verify", "static", *SERIAL, "--episodes", "1", db=trained, timeout=300
    )
    assert result.returncode == 0, result.stderr
    assert "BLAS" in "".join(lines(result, "provenance  this install"))
    assert not [line for line in lines(result, "provenance  differs") if "BLAS" in line]
