"""What every test module shares: an in-process CLI, the one-line error check, and the
PostgreSQL server the second store runs on.

- ``cli(*args)`` runs ``antmorph ARGS`` in this process through click's ``CliRunner`` (no
  interpreter start-up, no import of the package again: milliseconds instead of seconds). Use
  a real subprocess only where a test needs a signal, a kill, a second process or a terminal.
- ``trained_db``: one small trained and evaluated database per session, for tests that read;
  ``trained_copy``: a copy of it for a test that writes (a file copy, not a second training).
- ``antmorph_here(...)``: the same command in this process, as a ``CompletedProcess``; a real
  process: ``antmorph(...)`` and ``start(...)`` of tests/processes.py, only where a test needs
  one.
- ``assert_one_error_line(result, *fragments)`` takes a ``CliRunner`` result or a
  ``subprocess.CompletedProcess`` alike.
- PostgreSQL: with ``$ANTMORPH_TEST_PG_URL`` unset and PostgreSQL's binaries installed
  (``apt-get install postgresql``), the session starts a throwaway server with ``.ci/postgres``
  (unix socket in a temporary directory, no TCP port) and stops it at the end, so the README's
  test command covers both backends wherever it can. Without the binaries the PostgreSQL cases
  are skipped, saying why (tests/stores.py).
"""

from __future__ import annotations

import glob
import hashlib
import os
import shutil
import sqlite3
import subprocess
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner

PG_ENV = "ANTMORPH_TEST_PG_URL"  # read by tests/stores.py when a test module imports it
ROOT = Path(__file__).resolve().parent.parent

# The test toys (tests/toy.py) must unpickle in every process a test starts: pool workers take
# this process's sys.path, but Ray's workers and CLI subprocesses read PYTHONPATH.
os.environ["PYTHONPATH"] = os.pathsep.join(
    p for p in (str(ROOT / "tests"), os.environ.get("PYTHONPATH")) if p
)
_SERVER: dict[str, str] = {}


def pytest_configure(config) -> None:
    """Start a throwaway PostgreSQL server before a test module reads ``$ANTMORPH_TEST_PG_URL``."""
    if os.environ.get(PG_ENV) or not glob.glob("/usr/lib/postgresql/*/bin/initdb"):
        return
    if os.environ.get("PYTEST_XDIST_WORKER"):  # the controller started it and exported the URL
        return
    directory = tempfile.mkdtemp(prefix="antmorph-pg.")
    started = subprocess.run(
        ["bash", str(ROOT / ".ci" / "postgres"), "start", directory],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if started.returncode != 0:
        subprocess.run(["bash", str(ROOT / ".ci" / "postgres"), "stop", directory])
        return  # the PostgreSQL cases skip, naming the variable
    os.environ[PG_ENV] = started.stdout.strip()
    _SERVER["dir"] = directory


def pytest_unconfigure(config) -> None:
    if "dir" in _SERVER:
        subprocess.run(
            ["bash", str(ROOT / ".ci" / "postgres"), "stop", _SERVER.pop("dir")],
            capture_output=True,
            timeout=120,
        )


def invoke(
    *args: object, input: str | None = None, env: dict[str, str] | None = None, check: bool = False
):
    """``antmorph ARGS`` in this process → click's ``Result`` (``exit_code``, ``stdout``,
    ``stderr``); ``check``: fail unless it exits 0. For module and session fixtures, which
    cannot take the function-scoped ``cli``."""
    from antmorph.cli import main

    result = CliRunner().invoke(
        main, [str(a) for a in args], input=input, env=env, catch_exceptions=False
    )
    if check and result.exit_code != 0:
        raise AssertionError(f"antmorph {' '.join(map(str, args))} failed:\n{result.stderr}")
    return result


def antmorph_here(
    *args: object,
    db: object = None,
    check: bool = False,
    input: str | None = None,
    columns: int | None = None,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess:
    """``antmorph ARGS [--db DB]`` in this process, as a ``CompletedProcess`` (``returncode``,
    ``stdout``, ``stderr``): a drop-in for tests/processes.py's ``antmorph`` wherever a test
    needs no real process. ``columns`` is the width tables are drawn to (``$COLUMNS``);
    ``env`` adds variables for the command's duration."""
    command = [*args] if db is None else [*args, "--db", db]
    variables = dict(env or {})
    if columns is not None:
        variables["COLUMNS"] = str(columns)
    result = invoke(*command, input=input, env=variables or None)
    if check and result.exit_code != 0:
        raise AssertionError(f"antmorph {' '.join(map(str, command))} failed:\n{result.stderr}")
    return subprocess.CompletedProcess(
        [str(a) for a in command], result.exit_code, result.stdout, result.stderr
    )


@pytest.fixture
def cli():
    """``cli(*args, input=None, env=None, check=False)`` → click's ``Result`` (``exit_code``,
    ``stdout``, ``stderr``) of ``antmorph ARGS`` run in this process."""
    return invoke


TRAINED_RUN = [
    "--generations",
    "2",
    "--popsize",
    "4",
    "--episode-steps",
    "50",
    "--set",
    "n_rules=16",
    "--set",
    "hidden=4,4",
    "--merge-at",
    "1",
    "--executor",
    "serial",
    "--quiet",
]
"""The run settings of ``trained_db`` (and of the tests that read it)."""
TRAINED_EVALUATION = ["--episodes", "1", "--episode-steps", "5", "--executor", "serial", "--quiet"]

TINY_STUDY = [
    "--scale",
    "quick",
    "--seeds",
    "0,1",
    "--models",
    "abcd,evolve-merge",
    "--protocol",
    "tiny",
    "--morphologies",
    "standard,FL-0.35",
    "--episodes",
    "2",
    "--episode-steps",
    "30",
    "--set",
    "popsize=8",
    "--set",
    "episode_steps=30",
    "--set",
    "generations=5",
    "--set",
    "hidden=8,8",
    "--merge-at",
    "2,3",
]
"""The tiny study of tests/test_study.py and tests/test_study_specs.py: 2 models × 2 seeds, 5
generations of 8, two merges, 2 bodies × 2 episodes of 30 steps."""


@pytest.fixture(scope="session")
def trained_db(tmp_path_factory) -> Path:
    """The test run's one trained database, made once per session (per xdist worker), for the
    tests that only read it: run 1 'mine' (demo, 2 generations, a merge after generation 0)
    evaluated under protocol 'tiny' (bodies standard and FL-0.35, one 5-step episode each), and
    run 2 'other' (demo-hml) never evaluated; folded into one file, so that its bytes are the
    database. A test that writes takes ``trained_copy`` instead."""
    db = tmp_path_factory.mktemp("trained") / "runs.db"
    for preset, name in (("demo", "mine"), ("demo-hml", "other")):
        invoke("run", "--preset", preset, *TRAINED_RUN, "--name", name, "--db", db, check=True)
    invoke(
        "evaluate",
        "mine",
        "--protocol",
        "tiny",
        "--morphologies",
        "standard,FL-0.35",
        *TRAINED_EVALUATION,
        "--db",
        db,
        check=True,
    )
    sqlite3.connect(db).close()
    return db


@pytest.fixture
def trained_copy(trained_db, tmp_path) -> Path:
    """A copy of ``trained_db``, alone in a directory of this test's, that the test may change."""
    target = tmp_path / "runs.db"
    shutil.copyfile(trained_db, target)
    return target


def exit_status(result) -> int:
    return result.returncode if hasattr(result, "returncode") else result.exit_code


def digest(path: Path) -> str:
    """The file's bytes as a hash: a refused command leaves a database byte-identical."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def assert_one_error_line(result, *fragments: str) -> str:
    """One ``error:`` line on stderr, exit status 1, no traceback; each fragment in the line."""
    assert exit_status(result) == 1, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]
