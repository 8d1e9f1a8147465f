"""The store through the real command line, on a SQLite file and on a real PostgreSQL server:
liveness-aware resume after SIGKILL, snapshots that never tear, checksums, old databases,
read-only directories and backups. Real processes throughout; nothing is mocked."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import processes
import pytest
from conftest import antmorph_here, assert_one_error_line, digest
from stores import database_url  # noqa: F401  (the backend fixture)

from antmorph.report.export import export_run
from antmorph.store import GenerationRecord, RunStatus, RunStore

TINY = [
    "--preset",
    "demo",
    "--generations",
    "6",
    "--popsize",
    "6",
    "--episode-steps",
    "60",
    "--merge-at",
    "2,4",
    "--seed",
    "11",
]
SCHEMA1 = Path(__file__).parent / "data" / "schema1.sqlite"


def antmorph(*args: str, db: str, check: bool = True, stdin: str | None = None):
    """In this process (tests/conftest.py), listings 200 columns wide (not cut to a narrow
    terminal); the runs that are killed or must be alive are real processes."""
    return antmorph_here(*args, db=db, check=check, input=stdin, columns=200)


def one_line_error(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


def content(db: str, run: str) -> dict:
    return json.loads(antmorph("export", run, "--content-only", db=db).stdout)


def generations_stored(db: str) -> int:
    try:
        with RunStore(db, create=False) as store:
            return sum(
                0 if s.last_generation is None else s.last_generation + 1 for s in store.list_runs()
            )
    except Exception:  # not created yet
        return 0


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    """The uninterrupted run, on SQLite, in one serial process."""
    db = str(tmp_path_factory.mktemp("reference") / "runs.db")
    antmorph("run", *TINY, "--executor", "serial", "--name", "straight", db=db)
    return content(db, "straight")


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.render
def test_sigkill_then_immediate_resume_branch_evaluate_report(
    reference,
    database_url,  # noqa: F811
    tmp_path,
):
    db = database_url
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "antmorph",
            "run",
            *TINY,
            "--executor",
            "serial",
            "--name",
            "killed",
            "--db",
            db,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 300
    while generations_stored(db) < 2:
        assert process.poll() is None, process.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=60)
    listed = json.loads(antmorph("runs", "--json", db=db).stdout)
    assert [(run["name"], run["state"]) for run in listed] == [("killed", "STALE")]
    assert listed[0]["holder"].startswith(f"{process.pid}@")
    # No flag and no waiting: the holder is gone from this host.
    antmorph("resume", "killed", "--executor", "serial", db=db)
    assert content(db, "killed") == reference  # same content as SQLite's uninterrupted run
    with RunStore(db, create=False) as store:
        first_merge = store.merge_events(store.get_run("killed").id)[0]
    antmorph(
        "branch",
        "--from-merge",
        str(first_merge.id),
        "--executor",
        "serial",
        "--name",
        "branch",
        db=db,
    )
    branch = content(db, "branch")
    assert [g["generation"] for g in branch["generations"]] == list(range(2, 6))  # after merge 1
    antmorph(
        "evaluate",
        "branch",
        "--episodes",
        "1",
        "--episode-steps",
        "20",
        "--morphologies",
        "standard,FL-0.35",
        "--executor",
        "serial",
        db=db,
    )
    reported = antmorph(
        "report", "--plots", str(tmp_path / "plots"), "--strip-steps", "20", db=db
    ).stdout
    assert "branch" in reported
    assert (tmp_path / "plots" / "training_curves.png").exists()


@pytest.mark.e2e
def test_a_live_run_is_refused_naming_its_process(database_url):  # noqa: F811
    db = database_url
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "antmorph",
            "run",
            *TINY,
            "--generations",
            "5000",
            "--merge-at",
            "none",
            "--executor",
            "serial",
            "--name",
            "alive",
            "--db",
            db,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 300
        while generations_stored(db) < 1:
            assert process.poll() is None, process.stderr.read()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        for flags in ((), ("--force",)):
            refused = one_line_error(antmorph("resume", "alive", *flags, db=db, check=False))
            assert f"process {process.pid} on this host" in refused
        refused = one_line_error(antmorph("rm", "alive", "--yes", db=db, check=False))
        assert f"process {process.pid}" in refused
        assert process.poll() is None  # nothing disturbed it
    finally:
        process.kill()
        process.wait(timeout=60)


WRITER = textwrap.dedent(
    """
    import sys
    import time
    import numpy as np
    from antmorph.evolution.es import ESState
    from antmorph.store import GenerationRecord, RunStore

    url, generations = sys.argv[1], int(sys.argv[2])
    size = 64
    with RunStore(url) as db:
        run_id = db.create_run(name="written", config={"generations": generations}, seed=0,
                               initial_assignment=None)
        print(run_id, flush=True)
        for g in range(generations):
            fitness = np.full(8, float(g))
            state = ESState(np.full(size, float(g)), np.zeros(size), np.zeros(size), g, 0.1,
                            0.1, g + 1)
            db.record_generation(run_id, GenerationRecord(g, fitness, 0.1, 0.1, 0, 10, 0.0),
                                 state.to_bytes())
            time.sleep(0.02)
    """
)


@pytest.mark.e2e
def test_export_during_writes_never_sees_a_torn_snapshot(database_url):  # noqa: F811
    """Each export's final mean comes from the checkpoint of its last generation."""
    RunStore(database_url).close()
    writer = subprocess.Popen(
        [sys.executable, "-c", WRITER, database_url, "100000"], stdout=subprocess.PIPE, text=True
    )
    try:
        run_id = int(writer.stdout.readline())
        reads, seen = 0, set()
        deadline = time.monotonic() + 90
        with RunStore(database_url, create=False) as store:
            while (reads < 300 or len(seen) < 20) and time.monotonic() < deadline:
                data = export_run(store, run_id, content_only=True)
                generations = [g["generation"] for g in data["generations"]]
                if not generations:
                    continue
                assert generations == list(range(len(generations)))
                last = generations[-1]
                assert data["run"]["final_mean"][0] == float(last), (reads, last)
                assert data["generations"][-1]["fitness"][0] == float(last)
                reads += 1
                seen.add(last)
        assert reads >= 300 and len(seen) >= 20, (reads, len(seen))  # reads raced real writes
        for _ in range(3):  # and the command itself
            exported = json.loads(antmorph("export", str(run_id), db=database_url).stdout)
            assert exported["run"]["final_mean"][0] == exported["generations"][-1]["generation"]
    finally:
        writer.kill()
        writer.wait(timeout=60)


def flip_a_bit_in_the_first_merge_checkpoint(path: str) -> None:
    with sqlite3.connect(path) as raw:
        [(key, blob)] = raw.execute(
            "SELECT id, state FROM checkpoints WHERE kept = 'merge' ORDER BY generation LIMIT 1"
        ).fetchall()
        damaged = bytearray(blob)
        damaged[len(damaged) // 3] ^= 0x01
        raw.execute("UPDATE checkpoints SET state = ? WHERE id = ?", (bytes(damaged), key))


def test_a_flipped_bit_stops_branch_and_db_check_lists_it(tmp_path):
    db = str(tmp_path / "runs.db")
    antmorph(
        "run",
        *TINY,
        "--generations",
        "3",
        "--merge-at",
        "2",
        "--executor",
        "serial",
        "--name",
        "hit",
        db=db,
    )
    assert json.loads(antmorph("db", "check", "--json", db=db).stdout) == {
        "database": db,
        "ok": True,
        "problems": [],
    }
    flip_a_bit_in_the_first_merge_checkpoint(db)
    with sqlite3.connect(db) as raw:  # SQLite's own check cannot see it
        assert raw.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    refused = one_line_error(antmorph("branch", "--from-merge", "1", db=db, check=False))
    assert "checkpoints.state of run 'hit' (id 1), generation 1" in refused
    checked = antmorph("db", "check", db=db, check=False)
    assert checked.returncode == 1
    assert checked.stdout.strip().splitlines() == [
        f"corrupt data in {db}: checkpoints.state of run 'hit' (id 1), generation 1, does not "
        "match its checksum"
    ]
    as_json = antmorph("db", "check", "--json", db=db, check=False)
    assert as_json.returncode == 1
    assert json.loads(as_json.stdout) == {
        "database": db,
        "ok": False,
        "problems": checked.stdout.strip().splitlines(),
    }
    assert len(json.loads(antmorph("runs", "--json", db=db).stdout)) == 1  # nothing branched


def test_a_schema1_database_says_upgrade_then_reads_everything(tmp_path):
    db = str(tmp_path / "old.db")
    Path(db).write_bytes(SCHEMA1.read_bytes())
    message = one_line_error(antmorph("runs", db=db, check=False))
    assert f"antmorph db upgrade --db {db}" in message
    upgraded = antmorph("db", "upgrade", db=db)
    assert "schema 1 → 6" in upgraded.stdout
    again = json.loads(antmorph("db", "upgrade", "--json", db=db).stdout)
    assert again == {"database": db, "from_schema": 6, "schema": 6, "upgraded": False}
    assert antmorph("db", "check", db=db).returncode == 0
    listed = json.loads(antmorph("runs", "--json", db=db).stdout)
    assert [run["name"] for run in listed] == ["heb-s3", "static-s1", "heb-s3-8rules"]
    for run in listed:
        exported = json.loads(antmorph("export", str(run["id"]), db=db).stdout)
        assert exported["generations"][-1]["generation"] == run["generations_done"] - 1
    assert "heb-s3-8rules" in antmorph("show", "heb-s3", db=db).stdout
    assert "Table 1" in antmorph("report", db=db).stdout


def test_read_commands_work_in_a_read_only_directory(tmp_path):
    from test_store import read_only_directory

    directory = read_only_directory(tmp_path)
    writable = tmp_path / "data"
    try:
        antmorph(
            "run",
            *TINY,
            "--generations",
            "1",
            "--merge-at",
            "none",
            "--executor",
            "serial",
            "--name",
            "ro",
            db=str(writable / "runs.db"),
        )
        if directory == writable:
            writable.chmod(0o555)
        db = str(directory / "runs.db")
        assert "ro" in antmorph("runs", db=db).stdout
        assert "ro" in antmorph("show", "ro", db=db).stdout
        assert json.loads(antmorph("export", "ro", db=db).stdout)["run"]["name"] == "ro"
        refused = one_line_error(antmorph("rename", "ro", "other", db=db, check=False))
        assert "read-only here" in refused
        assert sorted(p.name for p in directory.iterdir()) == ["runs.db"]
    finally:
        if directory != writable:
            subprocess.run(["umount", "--lazy", str(directory)], check=False)
        else:
            writable.chmod(0o755)


def test_backup_of_a_live_database_is_one_file_that_opens(tmp_path):
    db = str(tmp_path / "runs.db")
    antmorph(
        "run",
        *TINY,
        "--generations",
        "2",
        "--merge-at",
        "1",
        "--executor",
        "serial",
        "--name",
        "kept",
        db=db,
    )
    copy = tmp_path / "backup.db"
    antmorph("db", "backup", str(copy), db=db)
    assert not Path(f"{copy}-wal").exists()
    assert content(str(copy), "kept") == content(db, "kept")
    scripted = tmp_path / "scripted.db"
    done = json.loads(antmorph("db", "backup", str(scripted), "--json", db=db).stdout)
    assert done == {"database": db, "destination": str(scripted), "bytes": scripted.stat().st_size}
    assert content(str(scripted), "kept") == content(db, "kept")
    again = one_line_error(antmorph("db", "backup", str(copy), db=db, check=False))
    assert "never overwrites" in again
    if os.environ.get("ANTMORPH_TEST_PG_URL"):
        refused = one_line_error(
            antmorph(
                "db",
                "backup",
                str(tmp_path / "pg.db"),
                db=os.environ["ANTMORPH_TEST_PG_URL"],
                check=False,
            )
        )
        assert "pg_dump" in refused


def test_zero_generation_runs_and_markup_names_show_and_export(tmp_path):
    db = str(tmp_path / "runs.db")
    with RunStore(db) as store:
        empty = store.create_run(
            name="[/]", config={"generations": 5}, seed=1, initial_assignment=np.arange(4)
        )
        failed = store.create_run(name="[bold red]x", config={}, seed=2, initial_assignment=None)
        store.set_status(failed, "FAILED")
    listed = antmorph("runs", db=db).stdout
    assert "[/]" in listed and "[bold red]x" in listed
    assert "no generation stored yet" in antmorph("show", "[/]", db=db).stdout
    exported = json.loads(antmorph("export", str(empty), db=db).stdout)
    assert exported["generations"] == [] and exported["run"]["final_mean"] is None
    assert antmorph("export", "[bold red]x", "--format", "csv", db=db).returncode == 0
    assert "Traceback" not in antmorph("report", db=db, check=False).stderr


def test_each_start_branch_and_resume_keeps_its_provenance_and_show_lists_them(tmp_path, cli):
    """Before schema 5 a run kept the provenance of its start only: a resume under another
    setting (here OMP_NUM_THREADS) left no trace."""
    from antmorph.evolution import loop
    from antmorph.evolution.config import RunConfig
    from antmorph.exec import SerialExecutor

    db = str(tmp_path / "runs.db")
    config = RunConfig.of(
        "hebbian",
        hidden=(4, 4),
        n_rules=16,
        generations=3,
        popsize=4,
        episode_steps=15,
        merge_at=(1,),
    )

    def stop_after_the_first(report) -> None:  # Ctrl-C once generation 0 is committed
        raise KeyboardInterrupt

    with RunStore(db) as store, SerialExecutor() as executor:
        with pytest.raises(loop.RunInterruptedError):
            loop.start(store, config, 5, executor, name="twice", listener=stop_after_the_first)
        first = store.provenance_history(store.get_run("twice").id)
    environment = {"OMP_NUM_THREADS": "1" if os.environ.get("OMP_NUM_THREADS") != "1" else "2"}
    resumed = cli("resume", "twice", "--executor", "serial", "--quiet", "--db", db, env=environment)
    assert resumed.exit_code == 0, resumed.stderr
    with RunStore(db, create=False) as store:
        run = store.get_run("twice")
        [event] = store.merge_events(run.id)
        history = store.provenance_history(run.id)
    assert [(r.kind, r.generation) for r in history] == [("start", 0), ("resume", 1)]
    assert history[0] == first[0] and history[0].provenance == run.provenance
    assert history[1].provenance["thread_env"]["OMP_NUM_THREADS"] == environment["OMP_NUM_THREADS"]
    assert history[1].at > history[0].at
    branched = cli(
        "branch",
        "--from-merge",
        event.id,
        "--generations",
        "4",  # the parent's 3 would repeat the parent
        "--name",
        "twig",
        "--executor",
        "serial",
        "--quiet",
        "--db",
        db,
    )
    assert branched.exit_code == 0, branched.stderr
    with RunStore(db, create=False) as store:
        [twig] = store.provenance_history(store.get_run("twig").id)
    assert (twig.kind, twig.generation) == ("branch", event.generation + 1)

    shown = cli("show", "twice", "--db", db, env={"COLUMNS": "300"}).stdout
    lines = [line.strip() for line in shown.splitlines()]
    start = next(line for line in lines if line.startswith("start "))
    assert "at generation 0:" in start and f"antmorph {run.provenance['versions']['antmorph']}" in (
        start
    )
    resume = next(line for line in lines if line.startswith("resume "))
    before = os.environ.get("OMP_NUM_THREADS")
    assert "at generation 1: changed: " in resume  # and the commit, if one came in between
    assert f"OMP_NUM_THREADS {before} -> {environment['OMP_NUM_THREADS']}" in resume


@pytest.mark.e2e
def test_run_and_resume_of_one_install_record_one_provenance(tmp_path):
    """Issue 31: the thread pools were stored in the order their libraries loaded, which a
    `run` and a `resume` process of the same install do not share, and with absolute paths."""
    db = tmp_path / "runs.db"
    serial = ("--executor", "serial", "--name", "twice")
    process = processes.start("run", *processes.SLOW, "--generations", "3", *serial, db=db)
    processes.wait_until(lambda: processes.committed(db) >= 1, process, "a committed generation")
    process.send_signal(signal.SIGINT)
    assert processes.finish(process).returncode == 130
    resumed = processes.antmorph("resume", "twice", "--executor", "serial", "--quiet", db=db)
    assert resumed.returncode == 0, resumed.stderr
    with RunStore(db, create=False) as store:
        start, resume = store.provenance_history(store.get_run("twice").id)
    assert (start.kind, resume.kind) == ("start", "resume")
    for key in ("threadpools", "executable", "versions", "cpu"):
        assert start.provenance[key] == resume.provenance[key], key
    recorded = json.dumps([start.provenance, resume.provenance])
    assert f'"{sys.prefix}' not in recorded  # paths under the environment are relative to it


BACKUP_STATE_BYTES = 2 << 20  # 2 MiB checkpoints: each commit makes the writer checkpoint its WAL
BACKUP_PREFILL = 50  # generations before the backup: a copy long enough for the writer to start

BACKUP_WRITER = textwrap.dedent("""
    import select, sys
    import numpy as np
    from antmorph.store import GenerationRecord, RunStatus, RunStore

    path, run_id, generation = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    print("ready", flush=True)
    sys.stdin.readline()  # the backup has begun: only now open the file (and create its -wal)
    with RunStore(path, create=False) as store:
        store.resume_run(run_id)  # this process holds the run from here on
        while not select.select([sys.stdin], [], [], 0)[0]:  # until the test says stop
            state = np.random.default_rng(generation).bytes(int(sys.argv[4]))
            record = GenerationRecord(generation, np.full(4, float(generation)), 0.1, 0.1, 0,
                                      10, 0.0)
            store.record_generation(run_id, record, state, keep_every=1)
            print(generation, flush=True)
            generation += 1
""")


def backup_state(generation: int) -> bytes:
    return np.random.default_rng(generation).bytes(BACKUP_STATE_BYTES)


@pytest.mark.e2e
@pytest.mark.parametrize("attempt", range(3))
def test_a_backup_while_a_writer_starts_is_one_commit_point_of_the_source(tmp_path, attempt):
    """The source has no -wal when the backup opens it (every connection closed), and a writer
    in another process starts once the copy has begun, committing a generation (and
    checkpointing its WAL into the file) again and again. A source opened `immutable=1` was
    copied while those checkpoints rewrote its pages: torn copies that were called checked."""
    db, copy = tmp_path / "runs.db", tmp_path / "copy.db"
    with RunStore(db) as store:
        run_id = store.create_run(
            name="live", config={"generations": 10**6}, seed=0, initial_assignment=None
        )
        for generation in range(BACKUP_PREFILL):
            record = GenerationRecord(
                generation, np.full(4, float(generation)), 0.1, 0.1, 0, 10, 0.0
            )
            store.record_generation(run_id, record, backup_state(generation), keep_every=1)
        store.set_status(run_id, RunStatus.INTERRUPTED)  # for the writer to resume
    assert not Path(f"{db}-wal").exists()  # the last connection folded it in
    writer = subprocess.Popen(
        [
            sys.executable,
            "-c",
            BACKUP_WRITER,
            str(db),
            str(run_id),
            str(BACKUP_PREFILL),
            str(BACKUP_STATE_BYTES),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert writer.stdout.readline().strip() == "ready"
        backup = subprocess.Popen(
            [sys.executable, "-m", "antmorph", "db", "backup", str(copy), "--db", str(db)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        while backup.poll() is None and not Path(f"{copy}.partial").exists():
            time.sleep(0.001)  # the event: the copy has begun
        writer.stdin.write("go\n")
        writer.stdin.flush()
        first = writer.stdout.readline().strip()  # the writer's first commit
        out, err = backup.communicate()
    finally:
        writer.stdin.write("stop\n")
        writer.stdin.close()
        rest = writer.stdout.read().split()
        writer.wait()
    assert backup.returncode == 0, err
    assert writer.returncode == 0 and first == str(BACKUP_PREFILL)
    assert antmorph("db", "check", db=str(copy)).returncode == 0
    with RunStore(copy, create=False) as store, store.reading():
        curves = store.generations(run_id)
        last = int(curves.generation[-1])
        assert BACKUP_PREFILL - 1 <= last <= BACKUP_PREFILL + len(rest)
        assert curves.generation.tolist() == list(range(last + 1))
        assert curves.fitness.tolist() == [[float(g)] * 4 for g in range(last + 1)]
        kept = store.kept_checkpoints(run_id)
        assert sorted(kept) == list(range(last + 1))
        assert all(kept[g].state == backup_state(g) for g in (0, last // 2, last))


SCHEMA4 = Path(__file__).parent / "data" / "schema4.sqlite"


@pytest.fixture(scope="module")
def sound_db(tmp_path_factory) -> Path:
    """Real runs made by antmorph 0.3.0 (merges, a branch, evaluations), upgraded."""
    path = tmp_path_factory.mktemp("sound") / "runs.db"
    path.write_bytes(SCHEMA4.read_bytes())
    antmorph("db", "upgrade", db=str(path))
    sqlite3.connect(path).close()  # one file: the digests below see every byte
    return path


def damage(sound: Path, tmp_path: Path, statement: str, *parameters) -> Path:
    """A copy of the sound database with one row changed as a hand edit or a bad tool would;
    a changed blob gets its matching checksum (``?crc`` stands for it)."""
    import zlib

    path = tmp_path / "damaged.db"
    path.write_bytes(sound.read_bytes())
    raw = sqlite3.connect(path)
    blob = next((p for p in parameters if isinstance(p, bytes)), None)
    with raw:
        raw.execute(statement, [zlib.crc32(blob) if p == "?crc" else p for p in parameters])
    raw.close()  # the last connection folds the change into the one file
    return path


def test_damaged_records_are_named_by_readers_and_found_by_db_check(sound_db, tmp_path, cli):
    """A config that is not JSON made every command fail with a parser message naming no run,
    an empty fitness blob with its own CRC failed with numpy's reshape, and db check saw
    neither (nor any other blob of the wrong shape)."""
    from antmorph.evolution.es import ESState
    from antmorph.store.arrays import encode_array

    assert cli("db", "check", "--db", sound_db).exit_code == 0  # real runs: no false alarm

    path = damage(
        sound_db,
        tmp_path,
        "UPDATE runs SET config = substr(config, 1, 20) WHERE name = 'static-s1'",
    )
    before = digest(path)
    listed = cli("runs", "--json", "--db", path)
    assert [run["name"] for run in json.loads(listed.stdout)] == ["heb-s3", "heb-s3-8rules"]
    assert_one_error_line(listed, "run 2 (static-s1): stored config is not valid JSON")
    for command in (("show", "static-s1"), ("export", "2")):
        assert_one_error_line(
            cli(*command, "--db", path), "run 2 (static-s1): stored config is not valid JSON"
        )
    assert "heb-s3" in cli("show", "heb-s3", "--db", path).stdout  # the others still read
    checked = cli("db", "check", "--db", path)
    assert checked.exit_code == 1
    assert "run 2 (static-s1): stored config is not valid JSON" in checked.stdout
    assert digest(path) == before
    assert cli("rm", "static-s1", "--db", path).exit_code == 0  # a damaged run can be deleted
    assert cli("runs", "--db", path).exit_code == 0

    path = damage(
        sound_db,
        tmp_path,
        "UPDATE generations SET fitness = ?, fitness_crc32 = ? WHERE run_id = 1 AND generation = 1",
        b"",
        "?crc",
    )
    for command in ("show", "export"):
        line = assert_one_error_line(
            cli(command, "heb-s3", "--db", path), "run 1 (heb-s3)", "generation 1 holds 0 values"
        )
        assert "reshape" not in line

    es_state = ESState(np.zeros(7), np.zeros(7), np.zeros(7), 1, 0.1, 0.1, 2).to_bytes()
    table = encode_array(np.zeros((3, 5)))
    cases = [
        (  # with its hash made to match: else that mismatch is a second line
            "UPDATE runs SET config = ?, config_hash = ? WHERE id = 2",
            edited_config(sound_db, 2, popsize=3),
            "run 2 (static-s1): stored config is not a valid RunConfig (popsize must be even",
        ),
        (
            "UPDATE generations SET fitness = ?, fitness_crc32 = ? WHERE run_id = 1 AND "
            "generation = 1",
            (b"", "?crc"),
            "generations.fitness of run 'heb-s3' (id 1), generation 1, holds 0 fitness values, "
            "not the config's popsize 4",
        ),
        (
            "UPDATE checkpoints SET state = ?, state_crc32 = ? WHERE run_id = 2",
            (es_state, "?crc"),
            "checkpoints.state of run 'static-s1' (id 2), generation 1, holds 7 parameters; the "
            "network then had",
        ),
        (
            "UPDATE merge_events SET rule_table_after = ?, rule_table_after_crc32 = ? WHERE "
            "run_id = 1",
            (table, "?crc"),
            "merge_events.rule_table_after of run 'heb-s3' (id 1), generation 1, has shape (3, 5), "
            "not (8, 5)",
        ),
        (
            "UPDATE rule_assignments SET rule_index = ?, rule_index_crc32 = ? WHERE run_id = 1 AND "
            "version = 1",
            (encode_array(np.full(160, 8, dtype=np.uint8)), "?crc"),
            "rule_assignments.rule_index of run 'heb-s3' (id 1), assignment version 1 (generation "
            "1), names rule 8; the run then had 8 rules",
        ),
        (
            "UPDATE run_sessions SET provenance = '{' WHERE run_id = 3",
            (),
            "table run_sessions row 3: stored provenance is not valid JSON",
        ),
    ]
    for statement, parameters, expected in cases:
        path = damage(sound_db, tmp_path, statement, *parameters)
        checked = cli("db", "check", "--db", path)
        assert checked.exit_code == 1 and checked.stdout.count("\n") == 1, checked.stdout
        assert expected in checked.stdout, checked.stdout


def edited_config(sound: Path, run_id: int, **changes) -> tuple[str, str]:
    """The run's stored config with ``changes``, and the config_hash that matches it."""
    from antmorph.store import config_hash

    with closing(sqlite3.connect(sound)) as raw:
        (text,) = raw.execute("SELECT config FROM runs WHERE id = ?", (run_id,)).fetchone()
    config = json.loads(text) | changes
    return json.dumps(config), config_hash(config)


def nan_state(sound: Path, run_id: int, generation: int) -> bytes:
    """The run's stored ES state of ``generation`` with a NaN in its mean, as a resume after a
    diverged update, or a hand edit, would leave it."""
    from antmorph.evolution.es import ESState

    with closing(sqlite3.connect(sound)) as raw:
        (blob,) = raw.execute(
            "SELECT state FROM checkpoints WHERE run_id = ? AND generation = ?",
            (run_id, generation),
        ).fetchone()
    state = ESState.from_bytes(bytes(blob))
    state.mean[0] = np.nan
    return state.to_bytes()


def test_db_check_names_the_history_states_hashes_and_summaries_a_hand_edit_broke(
    sound_db, tmp_path, cli
):
    """Issue 31: a generation row deleted in the middle, the last checkpoint deleted (the run's
    latest state: a resume goes back to the one before and deletes what follows), NaN in an ES
    state (a resume continues from it), a config that no longer matches its config_hash, and
    the summary columns edited alone (no checksum covers them: `runs` showed a best mean of
    106.06 where the fitness said 8.58) all passed db check."""
    cases = [
        (
            "DELETE FROM generations WHERE run_id = 1 AND generation = 2",
            (),
            "generations of run 'heb-s3' (id 1): generation 2 is missing between generation 0 "
            "and generation 3",
        ),
        (
            "DELETE FROM checkpoints WHERE run_id = 1 AND generation = 3",
            (),
            "checkpoints of run 'heb-s3' (id 1): the last generation, 3, has no checkpoint: the "
            "run's latest state is gone (a resume would go back to generation 1's and delete the "
            "generations after it)",
        ),
        (
            "UPDATE checkpoints SET state = ?, state_crc32 = ? WHERE run_id = 1 AND generation = 3",
            (nan_state(sound_db, 1, 3), "?crc"),
            "checkpoints.state of run 'heb-s3' (id 1), generation 3, holds NaN or ±inf in its "
            "mean: a resume would continue from it",
        ),
        (
            "UPDATE runs SET config = json_set(config, '$.description', 'edited') WHERE id = 2",
            (),
            "runs.config of run 'static-s1' (id 2) does not match its config_hash",
        ),
        (
            "UPDATE generations SET fitness_mean = 106.06 WHERE run_id = 1 AND generation = 3",
            (),
            "generations.fitness_mean of run 'heb-s3' (id 1), generation 3, is 106.06 where its "
            "fitness vector gives 8.58117476309365",
        ),
        (
            "UPDATE generations SET fitness_max = fitness_max + 1e-9 WHERE run_id = 3 AND "
            "generation = 2",
            (),
            "generations.fitness_max of run 'heb-s3-8rules' (id 3), generation 2, is ",
        ),
        (
            "UPDATE generations SET env_steps = 3 WHERE run_id = 2 AND generation = 0",
            (),
            "generations.env_steps of run 'static-s1' (id 2), generation 0, is 3, fewer than one "
            "step for each of 4 episodes",
        ),
    ]
    for statement, parameters, expected in cases:
        path = damage(sound_db, tmp_path, statement, *parameters)
        before = digest(path)
        checked = cli("db", "check", "--db", path)
        assert checked.exit_code == 1 and checked.stdout.count("\n") == 1, checked.stdout
        assert expected in checked.stdout, checked.stdout
        assert "1 problem in " in checked.stderr and digest(path) == before


@pytest.mark.parametrize(
    "stored, kind", [("[]", "an array"), ("null", "null"), ('"x"', "a string")]
)
def test_a_config_that_is_json_but_no_object_is_named_and_the_other_runs_listed(
    sound_db, tmp_path, cli, stored, kind
):
    """Issue 31: a config of `[]`, `null` or `"x"` made `antmorph runs` fail with
    AttributeError, listing no run at all, and show, report, verify and resume fail with
    tracebacks naming no run."""
    path = damage(
        sound_db,
        tmp_path,
        "UPDATE runs SET config = ?, status = 'INTERRUPTED' WHERE name = 'static-s1'",
        stored,
    )
    before = digest(path)
    named = f"run 2 (static-s1): stored config is not a JSON object (it holds {kind})"
    listed = processes.antmorph("runs", db=path, columns=200)  # as the user meets it
    assert "heb-s3" in listed.stdout and "heb-s3-8rules" in listed.stdout, listed.stderr
    assert_one_error_line(listed, named)
    for command in (
        ("show", "static-s1"),
        ("export", "2"),
        ("report",),
        ("verify", "static-s1", "--executor", "serial"),
        ("resume", "static-s1", "--executor", "serial"),
    ):
        assert_one_error_line(cli(*command, "--db", path), named)
    checked = cli("db", "check", "--db", path)
    assert checked.exit_code == 1 and named in checked.stdout, checked.stdout
    assert digest(path) == before
    assert cli("rm", "static-s1", "--db", path).exit_code == 0  # a damaged run can be deleted


def test_db_check_of_real_runs_finds_nothing_on_both_backends(database_url, cli):  # noqa: F811
    """The shape checks read blobs through each backend's own length() and substr(): a sound
    database of real runs (a merge, a branch) is sound on PostgreSQL too."""
    from antmorph.evolution import loop
    from antmorph.evolution.config import RunConfig
    from antmorph.exec import SerialExecutor

    config = RunConfig.of(
        "hebbian",
        hidden=(4, 4),
        n_rules=16,
        generations=3,
        popsize=4,
        episode_steps=15,
        merge_at=(1,),
        checkpoint_every=2,
    )
    with RunStore(database_url) as store, SerialExecutor() as executor:
        parent = loop.start(store, config, 3, executor, name="heb")
        [event] = store.merge_events(parent)
        loop.branch(store, event.id, executor, generations=4, name="twig")
    checked = cli("db", "check", "--db", database_url)
    assert checked.exit_code == 0 and "no problem found" in checked.stdout, checked.stdout
    with RunStore(database_url, create=False) as store, store._engine.begin() as connection:
        connection.exec_driver_sql(  # a fitness vector one value short
            "UPDATE generations SET fitness = substr(fitness, 1, 24) WHERE generation = 2 "
            "AND run_id = (SELECT id FROM runs WHERE name = 'twig')"
        )
    checked = cli("db", "check", "--db", database_url)
    assert checked.exit_code == 1
    assert (
        "generations.fitness of run 'twig' (id 2), generation 2, holds 3 fitness values, "
        "not the config's popsize 4" in checked.stdout
    )
