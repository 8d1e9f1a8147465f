"""A user's mistake and a bug, told apart: antmorph's refusals are AntmorphErrors, one ``error:``
line on the command line, naming each parameter as the caller spells it (``--merge-at`` there,
``merge_at`` from Python); any other exception is a bug and keeps its traceback."""

from __future__ import annotations

import warnings

import pytest
from conftest import assert_one_error_line, digest

import antmorph
from antmorph.cli.main import one_line_error
from antmorph.errors import AntmorphError, ConfigError, command_line_spelling, option, spelled
from antmorph.store import StoreError


def test_a_refusal_names_the_parameter_as_each_caller_spells_it(trained_copy, cli):
    before = digest(trained_copy)
    with antmorph.open(trained_copy, write=True) as db:
        merge = int(db.merges("mine")["merge_id"].iloc[0])
        with pytest.raises(ConfigError) as refused:
            db.branch(merge, merge_at=(5,), executor="serial")
    from_python = str(refused.value)
    assert "merge_at 5" in from_python and "--" not in from_python, from_python
    assert isinstance(refused.value, ValueError)  # `except ValueError` written before still works

    result = cli("branch", "--from-merge", merge, "--merge-at", "5", "--db", trained_copy)
    line = assert_one_error_line(result, "--merge-at 5")
    assert line.removeprefix("error: ").replace("--merge-at", "merge_at") == from_python
    assert digest(trained_copy) == before


def test_a_warning_names_the_parameter_as_each_caller_spells_it(tmp_path, cli):
    # demo merges after 10 and 20 generations: a run of 2 drops them, with a warning
    with (
        antmorph.open(tmp_path / "py.db", write=True, create=True) as db,
        warnings.catch_warnings(record=True) as caught,
    ):
        warnings.simplefilter("always")
        db.train("demo", generations=2, popsize=2, episode_steps=5, executor="serial")
    [said] = [str(w.message) for w in caught if "dropped" in str(w.message)]
    assert "merge_at sets merges" in said and "--" not in said, said
    result = cli(
        "run", "--preset", "demo", "--generations", "2", "--popsize", "2", "--episode-steps", "5",
        "--executor", "serial", "--quiet", "--db", tmp_path / "cli.db",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert "--merge-at sets merges" in result.stderr and "\x1f" not in result.stderr


def test_only_what_antmorph_refuses_is_a_one_line_error():
    even = "popsize must be even, got 3"
    assert one_line_error(ConfigError(even)) == even
    assert one_line_error(StoreError("no such run 'x'")) == "no such run 'x'"
    assert isinstance(StoreError("x"), AntmorphError)
    # numpy and scikit-learn raise ValueError for bugs too: those keep their traceback
    assert one_line_error(ValueError("operands could not be broadcast together")) is None
    assert one_line_error(KeyError("popsize")) is None


def test_the_spelling_of_a_parameter_is_the_callers():
    message = f"{option('merge_at')} 600: outside; {option('settings')} optimizer=cma"
    assert spelled(message) == "merge_at 600: outside; settings optimizer=cma"
    cli = command_line_spelling({"settings": "--set"})
    assert spelled(message, cli) == "--merge-at 600: outside; --set optimizer=cma"
    assert str(ConfigError(message)) == spelled(message)
    assert ConfigError(message).message(cli) == spelled(message, cli)


def test_a_run_held_on_another_host_names_force_as_each_caller_spells_it(trained_copy, cli):
    """A resume refused because the holder cannot be checked from here points at the way out,
    ``--force`` on the command line and ``force`` from Python."""
    import sqlite3
    import time

    connection = sqlite3.connect(trained_copy)
    with connection:
        connection.execute(
            "UPDATE runs SET status = 'RUNNING', ended_at = NULL, holder_host = 'elsewhere', "
            "holder_pid = 1, heartbeat_at = ? WHERE name = 'mine'",
            (time.time(),),
        )
    connection.close()
    before = digest(trained_copy)
    with antmorph.open(trained_copy, write=True) as db, pytest.raises(AntmorphError) as refused:
        db.resume("mine", executor="serial")
    assert "or with force if you know it is dead" in str(refused.value)
    result = cli("resume", "mine", "--executor", "serial", "--db", trained_copy)
    assert_one_error_line(
        result, "process 1 on elsewhere", "or with --force if you know it is dead"
    )
    assert digest(trained_copy) == before
