"""Every mistake and every machine failure of issue 10 is one `error:` line, exit status 1, and
an untouched database; workers die with their master; Ctrl-C counts what is stored.

Real `antmorph` processes on real SQLite files; a real PostgreSQL server (started here as the
`postgres` user, on a unix socket in a temporary directory, with password authentication) for
the connection errors.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import processes
import pytest
from conftest import antmorph_here, assert_one_error_line, digest
from processes import descendants

QUICK = [
    "--preset",
    "demo",
    "--generations",
    "2",
    "--popsize",
    "4",
    "--episode-steps",
    "30",
    "--set",
    "n_rules=16",
    "--merge-at",
    "1",
    "--executor",
    "serial",
    "--quiet",
]
PG_BIN = Path("/usr/lib/postgresql/15/bin")


def antmorph(*args: str, **popen) -> subprocess.CompletedProcess:
    """In this process (tests/conftest.py), unless the test needs a real one (``popen``: a
    resource limit, another environment): then a fresh interpreter (tests/processes.py)."""
    return processes.antmorph(*args, **popen) if popen else antmorph_here(*args)


@pytest.fixture
def stored(trained_copy) -> Path:
    """A database with finished runs (run 1 'mine' with a merge), alone in its directory and
    folded into one file (no -wal): a copy of the session's ``trained_db``."""
    return trained_copy


# -- the database named by --db -------------------------------------------------------------------


def test_a_directory_an_empty_name_and_unknown_urls_are_one_line(stored, monkeypatch):
    before = digest(stored)
    cases = [
        (("runs", "--db", str(stored.parent)), "is a directory"),
        (("run", *QUICK, "--db", str(stored.parent)), "is a directory"),
        (("runs", "--db", ""), "--db is empty"),
        (("runs", "--db", "bogus://x"), "unknown kind of database 'bogus'"),
        (("runs", "--db", "://nothing"), "is not a file path or a database URL"),
        (("runs", "--db", "postgresql+psycopg2://me@localhost/x"), "psycopg2"),
    ]
    monkeypatch.chdir(stored.parent)
    for args, fragment in cases:
        assert_one_error_line(antmorph(*args), fragment)
    assert digest(stored) == before
    assert sorted(p.name for p in stored.parent.iterdir()) == ["runs.db"]


def test_a_missing_directory_is_never_created(tmp_path):
    missing = tmp_path / "nonexistent" / "dir" / "x.db"
    line = assert_one_error_line(antmorph("run", *QUICK, "--db", str(missing)), "does not exist")
    assert str(missing.parent) in line
    assert not (tmp_path / "nonexistent").exists()
    not_a_directory = assert_one_error_line(
        antmorph("run", *QUICK, "--db", "/dev/null/x.db"), "is not a directory"
    )
    assert "/dev/null" in not_a_directory


@pytest.mark.e2e
def test_a_missing_postgresql_driver_names_the_extra(tmp_path):
    """psycopg absent (shadowed by a module that fails to import, as an uninstalled one does)."""
    fake = tmp_path / "no-psycopg" / "psycopg"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'psycopg'\")\n")
    env = {**os.environ, "PYTHONPATH": str(fake.parent)}
    for url in ("postgresql://me@localhost/runs", "postgresql+psycopg://me@localhost/runs"):
        assert_one_error_line(antmorph("runs", "--db", url, env=env), "antmorph[postgres]")


@pytest.mark.e2e
def test_disk_full_while_the_schema_is_created(tmp_path):
    """A file-size limit (EFBIG, as a full disk gives ENOSPC) while the first run creates the
    schema; the file left behind holds no schema, so the same command works once there is room."""
    db = tmp_path / "full.db"

    def small_files() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a killed process
        resource.setrlimit(resource.RLIMIT_FSIZE, (16384, 16384))

    full = antmorph("run", *QUICK, "--db", str(db), preexec_fn=small_files)
    assert_one_error_line(full, str(db))
    result = antmorph("run", *QUICK, "--name", "later", "--db", str(db))
    assert result.returncode == 0, result.stderr
    assert "later" in antmorph("runs", "--db", str(db)).stdout


def test_writing_to_a_full_device_or_an_impossible_directory(stored):
    before = digest(stored)
    assert_one_error_line(
        antmorph("export", "mine", "-o", "/dev/full", "--db", str(stored)), "No space left"
    )
    report = antmorph("report", "--plots", "/dev/null/x", "--db", str(stored))
    assert_one_error_line(report, "/dev/null/x", "Not a directory")
    assert digest(stored) == before


# -- options ------------------------------------------------------------------------------------


def test_seeds_are_bounded_by_what_the_store_holds(stored, tmp_path):
    before = digest(stored)
    too_large = antmorph("run", *QUICK, "--seed", str(2**63), "--db", str(stored))
    assert_one_error_line(too_large, "--seed", str(2**63 - 1))
    assert digest(stored) == before
    db = tmp_path / "largest.db"
    largest = antmorph(
        "run",
        *QUICK,
        "--generations",
        "1",
        "--merge-at",
        "none",
        "--seed",
        str(2**63 - 1),
        "--db",
        str(db),
    )
    assert largest.returncode == 0, largest.stderr
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT seed FROM runs").fetchone()[0] == 2**63 - 1


def test_too_many_workers_are_refused_before_anything_starts(stored, tmp_path):
    from antmorph.exec.base import available_cores
    from antmorph.exec.factory import WORKERS_PER_CORE_LIMIT

    too_many = str(WORKERS_PER_CORE_LIMIT * available_cores() + 1)  # 1000 ran on 250 cores
    before = digest(stored)
    db = tmp_path / "new.db"
    for target in (stored, db):
        assert_one_error_line(
            antmorph("run", *QUICK[:-3], "--workers", too_many, "--db", str(target)),
            f"--workers {too_many}",
            "per core",
        )
    assert digest(stored) == before and not db.exists()


def test_more_workers_than_cores_warn_and_a_sane_count_is_silent():
    from antmorph.cli.options import check_workers
    from antmorph.exec.base import available_cores
    from antmorph.exec.factory import WORKERS_PER_CORE_LIMIT

    cores = available_cores()
    said: list[str] = []
    assert check_workers(cores, warn=said.append) == cores and said == []
    assert check_workers(cores + 1, warn=said.append) == cores + 1
    assert len(said) == 1 and "cores" in said[0]
    with pytest.raises(ValueError, match="per core"):
        check_workers(WORKERS_PER_CORE_LIMIT * cores + 1)


def test_merges_out_of_order_are_refused_with_the_sorted_suggestion(stored):
    before = digest(stored)
    for args in (("--merge-at", "5,3"), ("--set", "merge_at=5,3"), ("--merge-at", "3,3")):
        result = antmorph("run", "--generations", "9", *args, "--db", str(stored))
        line = assert_one_error_line(result)
        assert "3,5?" in line or "3?" in line, line
    assert digest(stored) == before


def test_click_usage_errors_are_one_line_too(stored):
    before = digest(stored)
    for args in (("run", "--bogus"), ("no-such-command",), ("run", "--popsize", "x")):
        assert_one_error_line(antmorph(*args, "--db", str(stored)), "--help")
    # before any command, where click itself would print three lines and exit 2
    for args in (("--bogus", "runs"), ("-x",), ("--versio",)):
        assert_one_error_line(antmorph(*args), "(see `")
    assert digest(stored) == before


def test_a_command_option_before_the_command_says_where_it_goes(stored):
    """`antmorph --db X runs` (as `git -C X status` would be) is refused with the line that
    works, which then does; an option no command takes gets click's own message."""
    before = digest(stored)
    line = assert_one_error_line(antmorph("--db", str(stored), "runs", "--json"))
    fixed = line.split("`")[1]
    assert fixed == f"antmorph runs --db {stored} --json"
    assert json.loads(antmorph(*fixed.split()[1:]).stdout)[0]["name"] == "mine"
    study = assert_one_error_line(antmorph("--db", str(stored), "study", "list"))
    assert study.endswith(f"`antmorph study list --db {stored}`")
    assert_one_error_line(antmorph("--json"), "--json is an option of a command")
    assert digest(stored) == before


# -- PostgreSQL ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def postgres():
    """(socket directory, password) of a PostgreSQL 15 server with password authentication,
    listening on a unix socket only; stopped and removed at the end."""
    if not (PG_BIN / "initdb").exists() or shutil.which("runuser") is None:
        pytest.skip(f"no PostgreSQL server binaries at {PG_BIN}")
    if os.geteuid() != 0:
        pytest.skip("starting the PostgreSQL server as the postgres user needs root")
    directory = Path(tempfile.mkdtemp(prefix="antmorph-pg-"))
    password = "right-password"
    (directory / "pw").write_text(password + "\n")
    shutil.chown(directory, "postgres")
    shutil.chown(directory / "pw", "postgres")
    as_postgres = ["runuser", "-u", "postgres", "--"]

    def pg(tool: str, *args: str) -> None:
        subprocess.run(
            [*as_postgres, str(PG_BIN / tool), *args], check=True, capture_output=True, timeout=120
        )

    try:
        pg(
            "initdb",
            "-D",
            f"{directory}/data",
            "-U",
            "antmorph",
            "-A",
            "scram-sha-256",
            f"--pwfile={directory}/pw",
            "--no-sync",
        )
        pg(
            "pg_ctl",
            "-D",
            f"{directory}/data",
            "-l",
            f"{directory}/log",
            "-w",
            "-o",
            f"-k {directory} -c listen_addresses='' -p 5432 -c fsync=off",
            "start",
        )
        subprocess.run(
            [
                *as_postgres,
                str(PG_BIN / "createdb"),
                "-h",
                str(directory),
                "-U",
                "antmorph",
                "runs",
            ],
            check=True,
            capture_output=True,
            timeout=60,
            env={**os.environ, "PGPASSWORD": password},
        )
        yield directory, password
    finally:
        if (directory / "data" / "postmaster.pid").exists():
            stop = [str(PG_BIN / "pg_ctl"), "-D", f"{directory}/data", "-m", "fast", "-w", "stop"]
            subprocess.run([*as_postgres, *stop], capture_output=True, timeout=120)
        shutil.rmtree(directory, ignore_errors=True)


@pytest.mark.postgres
def test_postgresql_connection_errors_are_one_line(postgres):
    directory, password = postgres
    right = f"postgresql://antmorph:{password}@/runs?host={directory}"
    cases = [
        (right.replace(password, "wrong"), "password authentication failed"),
        (f"{right}&port=5999", "No such file or directory"),
        (right.replace("/runs?", "/no_such_db?"), "no_such_db"),
    ]
    for (url, fragment), command in zip(cases, (("run", *QUICK), ("runs",), ("runs",))):
        line = assert_one_error_line(antmorph(*command, "--db", url), "cannot open", fragment)
        assert "wrong" not in line  # the password is never printed
    first = antmorph("run", *QUICK, "--name", "on-postgres", "--db", right)  # the right one works
    assert first.returncode == 0, first.stderr
    assert antmorph("export", "on-postgres", "--db", right).returncode == 0


# -- processes ----------------------------------------------------------------------------------


def running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def committed_generations(db: Path) -> int:
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as connection:
            return connection.execute("SELECT count(*) FROM generations").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


@pytest.mark.e2e
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_workers_die_with_their_master_quietly(tmp_path):
    db = tmp_path / "runs.db"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "antmorph",
            "run",
            "--preset",
            "demo",
            "--generations",
            "20",
            "--popsize",
            "8",
            "--episode-steps",
            "400",
            "--merge-at",
            "none",
            "--workers",
            "2",
            "--db",
            str(db),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 300
    while committed_generations(db) < 1:
        assert process.poll() is None, process.communicate()[1]
        assert time.time() < deadline, "the run made no progress"
        time.sleep(0.05)
    time.sleep(0.3)  # into the next generation: both workers are busy with a chunk
    workers = descendants(process.pid)
    assert len(workers) >= 3  # the forkserver and its two workers
    process.kill()
    _, stderr = process.communicate(timeout=60)
    deadline = time.time() + 5
    while any(running(pid) for pid in workers) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(running(pid) for pid in workers), "workers outlived their master"
    time.sleep(0.5)  # anything a worker would still print
    assert "Traceback" not in stderr and "BrokenPipe" not in stderr, stderr


@pytest.mark.e2e
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_three_worker_deaths_in_one_generation_are_one_line(tmp_path):
    db = tmp_path / "runs.db"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "antmorph",
            "run",
            "--preset",
            "demo",
            "--generations",
            "3",
            "--popsize",
            "8",
            "--episode-steps",
            "300",
            "--merge-at",
            "none",
            "--workers",
            "1",
            "--quiet",
            "--db",
            str(db),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    killed: set[int] = set()

    def kill_workers() -> None:  # the forkserver's children, as soon as they appear
        while process.poll() is None:
            for child in descendants(process.pid):
                if child not in killed and _is_worker(child):
                    killed.add(child)
                    os.kill(child, signal.SIGKILL)
            time.sleep(0.02)

    killer = threading.Thread(target=kill_workers, daemon=True)
    killer.start()
    _, stderr = process.communicate(timeout=300)
    killer.join(timeout=10)
    result = subprocess.CompletedProcess(process.args, process.returncode, "", stderr)
    assert_one_error_line(result, "3 worker processes died", "killed by SIGKILL")
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT status FROM runs").fetchone()[0] == "FAILED"


def _is_worker(pid: int) -> bool:
    """A pool worker: a child of the forkserver (the master's other child, the resource
    tracker, has its own command line)."""
    try:
        parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        command = Path(f"/proc/{parent}/cmdline").read_bytes()
    except (OSError, ValueError):
        return False
    return b"forkserver" in command and b"resource_tracker" not in command


# -- Ctrl-C ------------------------------------------------------------------------------------


@pytest.mark.parametrize("merging", [True, False])
def test_ctrl_c_between_the_update_and_its_commit_counts_what_is_stored(tmp_path, merging):
    """Ctrl-C lands after the ES update (and the merge) of generation 2, before its commit:
    2 generations are stored, not 3."""
    from antmorph.evolution import loop
    from antmorph.evolution.presets import get_preset
    from antmorph.exec import SerialExecutor
    from antmorph.store import RunStore

    config = get_preset("demo").replace(
        generations=5, popsize=2, episode_steps=10, n_rules=8, merge_at=(3,) if merging else ()
    )
    with RunStore(tmp_path / "runs.db") as store, SerialExecutor() as executor:
        record = store.record_generation

        def interrupted_at_the_third(run_id, generation, *args, **kwargs):
            if generation.generation == 2:
                raise KeyboardInterrupt
            return record(run_id, generation, *args, **kwargs)

        store.record_generation = interrupted_at_the_third
        with pytest.raises(loop.RunInterruptedError) as raised:
            loop.start(store, config, 0, executor, name="stopped")
        assert raised.value.generation == 2
        assert store.latest_checkpoint(raised.value.run_id).generation == 1


# -- a run still training, Ctrl-C anywhere, files written whole (issue 18) --------------------


def _held_by_this_process(db: Path) -> None:
    """Make the database's run RUNNING, held by this (live) process: a run still training."""
    from antmorph.store.liveness import this_process

    me = this_process()
    connection = sqlite3.connect(db)
    with connection:
        connection.execute(
            "UPDATE runs SET status = 'RUNNING', ended_at = NULL, holder_host = ?, "
            "holder_pid = ?, holder_start = ?",
            (me.host, me.pid, me.start),
        )
    connection.close()  # the last connection: the -wal is folded into the file


def test_a_run_still_training_is_evaluated_only_at_a_kept_generation(tmp_path, cli):
    from conftest import assert_one_error_line as one_line

    db = tmp_path / "runs.db"
    assert cli("run", *QUICK, "--name", "busy", "--db", db).exit_code == 0  # merge after gen 0
    _held_by_this_process(db)
    tiny = [
        "--protocol",
        "tiny",
        "--morphologies",
        "standard",
        "--episodes",
        "2",
        "--episode-steps",
        "10",
        "--executor",
        "serial",
        "--quiet",
        "--db",
        db,
    ]
    before = digest(db)
    one_line(
        cli("evaluate", "busy", *tiny),
        "run 1 (busy) is still training",
        "the latest kept checkpoint is generation 0",
        "--generation 0",
    )
    one_line(
        cli("evaluate", "busy", *tiny, "--generation", "1"),
        "kept no checkpoint of generation 1",
        "still training",
        "kept generations: 0",
    )
    assert digest(db) == before
    scored = cli("evaluate", "busy", *tiny, "--generation", "0", "--json")
    assert scored.exit_code == 0, scored.stderr
    assert "run 1 (busy) is still training: scoring the ES mean of generation 0" in scored.stderr
    [summary] = json.loads(scored.stdout)
    assert summary["generation"] == 0 and summary["complete"], summary


@pytest.mark.e2e
def test_ctrl_c_while_the_command_line_loads_is_one_line(tmp_path):
    """SIGINT right after the spawn, once numpy is loaded (click, rich, numba still to come),
    once MuJoCo's library is mapped (whose initialisation reports Ctrl-C as an ImportError)."""
    from processes import finish, has_loaded, start, wait_until

    db = tmp_path / "runs.db"
    for moment in ("spawned", "_multiarray_umath", "libmujoco"):
        process = start("runs", db=db)
        if moment != "spawned":
            wait_until(lambda p=process, m=moment: has_loaded(p.pid, m), process, moment)
        process.send_signal(signal.SIGINT)
        result = finish(process)
        assert "Traceback" not in result.stderr and "Error" not in result.stderr, result.stderr
        if moment == "spawned" and result.returncode == -signal.SIGINT:
            assert result.stderr == ""  # ended by SIGINT before Python's own handler was set
            continue
        assert result.returncode == 130, (moment, result.stderr)
        assert result.stderr.splitlines() == [
            "interrupted during start-up: nothing was read or stored"
        ], moment
    assert not db.exists()


@pytest.mark.e2e
def test_ctrl_c_in_evaluate_is_one_line_and_the_same_command_continues(tmp_path, cli):
    """A terminal's Ctrl-C (SIGINT to the whole process group: master, forkserver, workers)
    after the first committed chunk of episodes."""
    from processes import finish, query, start, wait_until

    db = tmp_path / "runs.db"
    assert cli("run", *QUICK, "--name", "one", "--db", db).exit_code == 0
    command = [
        "evaluate",
        "one",
        "--protocol",
        "big",
        "--morphologies",
        "standard,FL-0.35",
        "--episodes",
        "100",
        "--episode-steps",
        "30",
        "--workers",
        "2",
        "--quiet",
    ]
    process = start(*command, db=db, start_new_session=True)
    wait_until(
        lambda: query(db, "SELECT count(*) FROM evaluations")[0][0] >= 100,
        process,
        "the first committed chunk",
    )
    os.killpg(process.pid, signal.SIGINT)
    result = finish(process)
    assert result.returncode == 130, result.stderr
    [line] = result.stderr.splitlines()
    assert (
        line.startswith("interrupted: run 1 (one): ")
        and "of 200 episodes of protocol big "
        "stored; the same command continues: `antmorph evaluate one --protocol big"
        in line
    ), line
    stored = int(line.split(": ")[2].split(" of ")[0])
    assert 100 <= stored <= 200  # 200: the signal landed in a finalizer in the last chunk
    again = antmorph(*command, "--json", "--db", str(db))
    assert again.returncode == 0, again.stderr
    [summary] = json.loads(again.stdout)
    assert summary["complete"] and summary["added"] == 200 - stored


@pytest.mark.e2e
def test_ctrl_c_in_a_run_with_workers_is_one_line(tmp_path):
    from processes import SLOW, finish, start, wait_until, workers

    db = tmp_path / "runs.db"
    process = start(
        "run",
        *SLOW,
        "--generations",
        "3",
        "--workers",
        "2",
        "--name",
        "c",
        db=db,
        start_new_session=True,
    )
    wait_until(lambda: workers(process.pid), process, "a worker")  # still starting
    os.killpg(process.pid, signal.SIGINT)
    result = finish(process)
    assert result.returncode == 130, result.stderr
    assert result.stderr.splitlines() == [
        f"interrupted: run 1 (c): 0 of 3 generations stored; continue with `antmorph resume 1 "
        f"--db {db}`"
    ]


def _interrupted_at_a_line(command: list[str], db: Path, line: str) -> list[str]:
    """``antmorph COMMAND --log-format text`` as a real process, Ctrl-C to its process group
    once a progress line holding ``line`` is on its stderr: every line it printed."""
    from processes import finish, start

    process = start(*command, "--log-format", "text", db=db, start_new_session=True)
    seen = []
    for text in process.stderr:  # the event is the line itself, read as it comes
        seen.append(text)
        if line in text:
            os.killpg(process.pid, signal.SIGINT)
            break
    result = finish(process)
    assert result.returncode == 130, (seen, result.stderr)
    return [text.rstrip("\n") for text in [*seen, *result.stderr.splitlines(keepends=True)]]


@pytest.mark.e2e
def test_after_ctrl_c_each_progress_line_is_printed_once(tmp_path, cli):
    """Issue 35 reported the last progress line of `run` and `evaluate` twice after Ctrl-C
    with ``--log-format text``; each is printed once, then the one ``interrupted:`` line."""
    from processes import SLOW

    db = tmp_path / "runs.db"
    run = ["run", *[a for a in SLOW if a != "--quiet"], "--workers", "2", "--name", "r"]
    lines = _interrupted_at_a_line(run, db, "generation 1 done")
    progress = [line for line in lines if " done (" in line]
    assert len(progress) == len(set(progress)) >= 2, lines
    assert lines[-1].startswith("interrupted: run 1 (r): ") and len(lines) == len(progress) + 1
    evaluate = ["evaluate", "r", "--protocol", "long", "--morphologies", "standard,FL-0.35"]
    evaluate += ["--episodes", "500", "--episode-steps", "200", "--workers", "2"]
    lines = _interrupted_at_a_line(evaluate, db, "evaluate run 1 (r) episode ")
    progress = [line for line in lines if " episode " in line]
    assert len(progress) == len(set(progress)) >= 1, lines
    assert lines[-1].startswith("interrupted: ") and len(lines) == len(progress) + 1, lines


# -- SIGTERM is Ctrl-C (issue 31): what `kill`, `systemctl stop` and a scheduler send ---------


def _one_interrupted_line(result, *fragments: str) -> str:
    """Exit status 143 (128 + SIGTERM), one `interrupted:` line, no traceback."""
    assert result.returncode == 143, result.stderr
    [line] = result.stderr.splitlines()
    assert line.startswith("interrupted: ") and "Traceback" not in result.stderr, line
    for fragment in fragments:
        assert fragment in line, line
    return line


@pytest.mark.e2e
def test_sigterm_stops_run_and_resume_as_ctrl_c_does(tmp_path):
    """Before: the master died at once, without a line, and left the run RUNNING under a dead
    holder (STALE)."""
    from processes import SLOW, committed, finish, run_row, start, wait_until

    db = tmp_path / "runs.db"
    again = f"continue with `antmorph resume 1 --db {db}`"
    serial = ("--generations", "40", "--executor", "serial", "--name", "t")
    process = start("run", *SLOW, *serial, db=db)
    wait_until(lambda: committed(db) >= 2, process, "the second committed generation")
    process.send_signal(signal.SIGTERM)
    _one_interrupted_line(finish(process), "interrupted: run 1 (t): ", "of 40 generations", again)
    stored = committed(db)
    assert 2 <= stored < 40 and run_row(db)[2] == "INTERRUPTED"
    process = start("resume", "t", "--executor", "serial", "--quiet", db=db)
    wait_until(lambda: committed(db) > stored, process, "a generation of the resumed run")
    process.send_signal(signal.SIGTERM)
    _one_interrupted_line(finish(process), f"{committed(db)} of 40 generations stored", again)
    assert run_row(db)[2] == "INTERRUPTED"


@pytest.mark.e2e
def test_sigterm_to_a_run_and_its_workers_is_one_line_and_leaves_no_process(tmp_path):
    """`systemctl stop` and a scheduler signal the whole process group: the forkserver and the
    workers ignore SIGTERM as they ignore Ctrl-C, and the master stops them."""
    from processes import SLOW, committed, finish, gone_within, run_row, start, wait_until

    db = tmp_path / "runs.db"
    process = start(
        "run", *SLOW, "--generations", "40", "--workers", "2", db=db, start_new_session=True
    )
    wait_until(lambda: committed(db) >= 1, process, "the first committed generation")
    children = descendants(process.pid)
    os.killpg(process.pid, signal.SIGTERM)
    _one_interrupted_line(finish(process), "of 40 generations stored; continue with")
    assert run_row(db)[2] == "INTERRUPTED"
    assert gone_within(children) is not None, children


@pytest.mark.e2e
def test_sigterm_in_evaluate_is_one_line_and_the_same_command_continues(tmp_path, cli):
    from processes import finish, query, start, wait_until

    db = tmp_path / "runs.db"
    assert cli("run", *QUICK, "--name", "one", "--db", db).exit_code == 0
    command = ["evaluate", "one", "--protocol", "big", "--morphologies", "standard,FL-0.35"]
    command += ["--episodes", "100", "--episode-steps", "30", "--executor", "serial", "--quiet"]
    process = start(*command, db=db)
    wait_until(
        lambda: query(db, "SELECT count(*) FROM evaluations")[0][0] >= 100,
        process,
        "the first committed chunk",
    )
    process.send_signal(signal.SIGTERM)
    line = _one_interrupted_line(
        finish(process),
        "interrupted: run 1 (one): ",
        "of 200 episodes of protocol big stored; the same command continues: `antmorph evaluate",
    )
    stored = int(line.split(": ")[2].split(" of ")[0])
    assert 100 <= stored <= 200  # 200: the signal landed in a finalizer in the last chunk


DROPPED_SENDS_SIGTERM = """
import os, runpy, signal, sys, threading

class Dropped:
    def __del__(self):  # the handler runs here, and Python cannot raise out of a finalizer
        os.kill(os.getpid(), signal.SIGTERM)
        sum(range(1000))
"""
"""The start of a wrapper of the command line: an object whose finalizer sends SIGTERM."""

RUN_THE_COMMAND_LINE = """
runpy.run_module("antmorph", run_name="__main__", alter_sys=True)
"""


def _command_line_arranged(arrangement: str, *args: str):
    """``antmorph ARGS`` as a real process, with only ``arrangement`` (code that decides where a
    ``Dropped()`` is dropped) added before the command line runs."""
    import subprocess
    import sys

    from processes import default_sigint

    script = DROPPED_SENDS_SIGTERM + arrangement + RUN_THE_COMMAND_LINE
    return subprocess.run(
        [sys.executable, "-c", script, *args],
        capture_output=True,
        text=True,
        timeout=600,
        preexec_fn=default_sigint,
    )


SIGNAL_IN_A_FINALIZER = """
from antmorph.store.evaluations import EvaluationRepository
record = EvaluationRepository.record_evaluation
def first_then_signal(self, *args, **kwargs):
    batch = record(self, *args, **kwargs)
    if not getattr(first_then_signal, "sent", False):
        first_then_signal.sent = True
        Dropped()  # dropped at once: SIGTERM arrives inside its finalizer
    return batch
EvaluationRepository.record_evaluation = first_then_signal
"""
"""The real command line, where SIGTERM lands in a finalizer just after the first chunk's commit
(the way a weakref callback caught it once): only that is arranged, from outside."""


@pytest.mark.e2e
def test_sigterm_that_lands_in_a_finalizer_still_stops_evaluate(tmp_path, cli):
    """Before: Python swallowed the KeyboardInterrupt ("Exception ignored in …", a traceback on
    stderr), and `evaluate` carried on to its 200th episode and exited 0, as if never signalled.
    Now the interrupt waits for the next progress update, after the first chunk's commit."""
    from processes import query

    db = tmp_path / "runs.db"
    assert cli("run", *QUICK, "--name", "one", "--db", db).exit_code == 0
    command = ["evaluate", "one", "--protocol", "big", "--morphologies", "standard,FL-0.35"]
    command += ["--episodes", "100", "--episode-steps", "30", "--executor", "serial", "--quiet"]
    result = _command_line_arranged(SIGNAL_IN_A_FINALIZER, *command, "--db", str(db))
    _one_interrupted_line(result, "interrupted: run 1 (one): 100 of 200 episodes of protocol big")
    assert query(db, "SELECT count(*) FROM evaluations")[0][0] == 100
    again = cli(*command, "--db", db)
    assert again.exit_code == 0, again.stderr
    assert query(db, "SELECT count(*) FROM evaluations")[0][0] == 200


SLOW_STUDY = ["--scale", "quick", "--seeds", "1", "--models", "abcd", "--protocol", "one"]
SLOW_STUDY += ["--morphologies", "standard", "--episodes", "1", "--episode-steps", "15"]
SLOW_STUDY += ["--set", "popsize=4", "--set", "episode_steps=400", "--set", "generations=40"]
SLOW_STUDY += ["--set", "hidden=4,4", "--no-figures"]
"""A study of three tasks whose run takes seconds (40 generations of 4 × 400 steps): time for a
signal to land while it trains."""


@pytest.mark.e2e
def test_sigterm_in_study_run_stops_its_tasks_as_ctrl_c_does(tmp_path, cli):
    from processes import committed, finish, run_row, start, wait_until

    db = tmp_path / "study.db"
    report = ["--report-dir", str(tmp_path / "report")]
    assert cli("study", "create", "s", *SLOW_STUDY, *report, "--db", db).exit_code == 0
    process = start("study", "run", "s", "--executor", "serial", "--quiet", db=db)
    wait_until(lambda: committed(db) >= 1, process, "the study's first committed generation")
    process.send_signal(signal.SIGTERM)
    result = finish(process)
    assert "Traceback" not in result.stderr, result.stderr
    last = result.stderr.splitlines()[-1]
    assert last == f"interrupted: 0/3 tasks done; continue with `antmorph study run s --db {db}`"
    # Before the runner waited on its slots' Events, the interrupt landed in Thread.join, which
    # CPython 3.11 then took for the slot's end: a crash at exit, or the run left RUNNING.
    assert result.returncode == 143, result.stderr
    assert run_row(db)[2] == "INTERRUPTED"


SIGNAL_IN_A_FINALIZER_WHILE_A_STUDY_WAITS = """
from antmorph.store.runs import RunRepository
committed = threading.Event()
record = RunRepository.record_generation
def record_then_say_so(self, *args, **kwargs):
    done = record(self, *args, **kwargs)
    committed.set()
    return done
RunRepository.record_generation = record_then_say_so

wait = threading.Event.wait
def wait_in_main(self, timeout=None):
    if (threading.current_thread() is threading.main_thread() and committed.is_set()
            and not getattr(wait_in_main, "sent", False)):
        wait_in_main.sent = True
        Dropped()  # dropped at once, in the main thread: SIGTERM arrives inside its finalizer
    return wait(self, timeout)
threading.Event.wait = wait_in_main
"""
"""The real command line running a study, where SIGTERM lands in a finalizer in the main thread
(which only waits for the study's slots) once a slot has committed a generation."""


@pytest.mark.e2e
def test_sigterm_that_lands_in_a_finalizer_still_stops_study_run(tmp_path, cli):
    """The study's progress comes from its slots' threads, so the progress update is no safe
    point for it: without the one in the runner's wait, Python swallowed the interrupt ("Exception
    ignored in …") and the study ran its 40 generations, its evaluation and its report, and
    exited 0. Now it stops as after any SIGTERM, and the same command finishes it."""
    from processes import run_row

    db = tmp_path / "study.db"
    report = ["--report-dir", str(tmp_path / "report")]
    assert cli("study", "create", "s", *SLOW_STUDY, *report, "--db", db).exit_code == 0
    command = ["study", "run", "s", "--executor", "serial", "--quiet", "--db", str(db)]
    result = _command_line_arranged(SIGNAL_IN_A_FINALIZER_WHILE_A_STUDY_WAITS, *command)
    assert result.returncode == 143, result.stderr
    assert "Traceback" not in result.stderr and "Exception ignored" not in result.stderr
    last = result.stderr.splitlines()[-1]
    assert last == f"interrupted: 0/3 tasks done; continue with `antmorph study run s --db {db}`"
    assert run_row(db)[2] == "INTERRUPTED"
    again = cli(*command[:-2], "--db", db)
    assert again.exit_code == 0, again.stderr
    assert run_row(db)[2] == "FINISHED"


SIGNAL_IN_A_FINALIZER_WHILE_EXPORTING = """
import antmorph.report.export as export
read = export.export_run
def read_then_signal(*args, **kwargs):
    data = read(*args, **kwargs)
    Dropped()  # dropped at once: SIGTERM arrives inside its finalizer, after every read
    return data
export.export_run = read_then_signal
"""
"""The real command line, where SIGTERM lands in a finalizer once `export` has read the run: the
only safe points left are the file's rename and the command's end."""


@pytest.mark.e2e
def test_sigterm_that_lands_in_a_finalizer_still_stops_export(stored, tmp_path):
    """Before: Python swallowed the interrupt, and `export -o FILE` wrote FILE and exited 0 as if
    never signalled. Now FILE stays as it was, and to stdout the export ends with exit 143."""
    before = digest(stored)
    exports = tmp_path / "exports"
    exports.mkdir()
    out = exports / "out.json"
    out.write_text("the previous export\n")
    command = ["export", "mine", "--db", str(stored)]
    arranged = SIGNAL_IN_A_FINALIZER_WHILE_EXPORTING
    to_file = _command_line_arranged(arranged, *command, "-o", str(out))
    _one_interrupted_line(to_file, "nothing was changed, and no file is left half-written")
    assert "Exception ignored" not in to_file.stderr
    assert out.read_text() == "the previous export\n"
    assert [p.name for p in exports.iterdir()] == ["out.json"]  # no partial file
    to_stdout = _command_line_arranged(arranged, *command)
    _one_interrupted_line(to_stdout, "nothing was changed")
    assert to_stdout.stdout == antmorph(*command).stdout  # printed whole before the stop
    assert digest(stored) == before


SIGNAL_IN_A_FINALIZER_WHILE_BACKING_UP = """
from antmorph.store.admin import AdminRepository
source = AdminRepository._backup_source
def source_then_signal(self, path):
    connection = source(self, path)
    Dropped()  # dropped at once: SIGTERM arrives inside its finalizer, before the copy
    return connection
AdminRepository._backup_source = source_then_signal
"""


@pytest.mark.e2e
def test_sigterm_that_lands_in_a_finalizer_still_stops_db_backup(stored, tmp_path):
    """Before: `db backup` copied the database, kept DEST and exited 0 as if never signalled.
    Now DEST is not made, nothing is left beside it, and the line says so."""
    before = digest(stored)
    backups = tmp_path / "backups"
    backups.mkdir()
    copy = backups / "copy.db"
    arranged = SIGNAL_IN_A_FINALIZER_WHILE_BACKING_UP
    result = _command_line_arranged(arranged, "db", "backup", str(copy), "--db", str(stored))
    _one_interrupted_line(result, "interrupted: nothing was changed, and no backup file is left")
    assert list(backups.iterdir()) == []
    assert digest(stored) == before


def small_files() -> None:
    """A 4 KiB file-size limit: a write beyond it fails (EFBIG, as a full disk gives ENOSPC)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a killed process
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))


@pytest.mark.e2e
def test_export_to_a_full_file_system_leaves_no_file(stored, tmp_path):
    """A file-size limit below the export's size: no new file, no temporary file, and a file
    that was there before keeps its content."""
    assert len(antmorph("export", "mine", "--db", str(stored)).stdout) > 4096
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.json").write_text("the previous export\n")
    # The database's -wal and -shm exist already (this connection): opening it writes nothing.
    with sqlite3.connect(stored) as keep:
        keep.execute("SELECT count(*) FROM runs").fetchall()
        for name in ("new.json", "old.json"):
            result = antmorph(
                "export", "mine", "-o", str(out / name), "--db", str(stored), preexec_fn=small_files
            )
            assert_one_error_line(result, str(out / name), "File too large")
    assert sorted(p.name for p in out.iterdir()) == ["old.json"]
    assert (out / "old.json").read_text() == "the previous export\n"
    written = antmorph("export", "mine", "-o", str(out / "new.json"), "--db", str(stored))
    assert written.returncode == 0 and (out / "new.json").read_text() == antmorph(
        "export", "mine", "--db", str(stored)
    ).stdout.rstrip("\n")


@pytest.mark.e2e
def test_a_figure_on_a_full_file_system_is_one_line_naming_it_and_leaves_no_file(stored, tmp_path):
    plots = tmp_path / "plots"
    with sqlite3.connect(stored) as keep:  # its -wal and -shm exist: opening it writes nothing
        keep.execute("SELECT count(*) FROM runs").fetchall()
        result = antmorph(
            "report", "--plots", str(plots), "--db", str(stored), preexec_fn=small_files
        )
    assert_one_error_line(result, str(plots), "File too large")
    assert [p for p in plots.rglob("*") if p.is_file()] == []
