"""What a user types is checked before anything starts (issue 18, "inputs"): numbers in ASCII
digits and within ranges a user can read, names without control characters, no empty value
taken for the default; hints that keep the database; lookups that say what exists.

Every refusal is one `error:` line, exit status 1, and a database left byte-identical. Runs are
tiny (popsize 4, hidden 4,4, 50 steps) and in-process (the `cli` fixture of tests/conftest.py).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import sqlite3
from pathlib import Path

import pytest
from conftest import TRAINED_EVALUATION as TINY_EVALUATION
from conftest import TRAINED_RUN as TINY
from conftest import assert_one_error_line, digest


@pytest.fixture
def stored(trained_db) -> Path:
    """Run 1 'mine' (demo, a merge after generation 1) evaluated under protocol 'tiny' (two
    bodies, one 5-step episode each), and run 2 'other' (demo-hml) never evaluated: the
    session's ``trained_db`` (tests/conftest.py), trained with these TINY settings."""
    return trained_db


@pytest.fixture
def copy(stored, tmp_path) -> Path:
    """A copy of the stored database that a test may change."""
    target = tmp_path / "copy.db"
    shutil.copy(stored, target)
    return target


def refused(cli, db: Path, *args: str, fragments=()) -> str:
    """``antmorph ARGS --db DB`` is one error line (with each fragment), the database intact."""
    before = digest(db)
    line = assert_one_error_line(cli(*args, "--db", db), *fragments)
    assert digest(db) == before, args
    return line


# -- item 1: numbers in ASCII digits, counts with upper bounds ----------------------------------


RUN = ("run", "--preset", "demo", *TINY)
EVALUATE = ("evaluate", "mine", "--morphologies", "standard", *TINY_EVALUATION)


@pytest.mark.parametrize(
    "args",
    [
        (*RUN, "--popsize", "８"),
        (*RUN, "--generations", "２"),
        (*RUN, "--seed", "７"),
        (*RUN, "--set", "checkpoint_every=８"),
        (*RUN, "--set", "hidden=６４,32"),
        (*RUN, "--set", "sigma_init=０.1"),
        (*RUN, "--merge-at", "１"),
        (*RUN, "--episode-steps", "1_000"),
        (*RUN, "--executor", "pool", "--workers", "２"),
        ("branch", "--from-merge", "１", "--executor", "serial", "--quiet"),
        ("runs", "--limit", "３"),
        (*EVALUATE, "--episodes", "２"),
        ("show", "１"),
        ("study", "create", "s", "--seeds", "３"),
        ("study", "create", "s", "--seeds", "0,１"),
        ("render", "mine", "--steps", "５"),
        ("render", "mine", "--size", "６４x48"),
        (*EVALUATE, "--morphologies", "０.4/0.4/0.38/0.4"),
        ("verify", "１", "--executor", "serial"),
        ("verify", "mine", "--generations", "３", "--executor", "serial"),
    ],
)
def test_numbers_are_read_in_ascii_digits_only(cli, copy, tmp_path, monkeypatch, args):
    """int('８') == 8 and float('０.4') == 0.4 in Python: such a value was stored as a number
    nobody typed. Before: `--popsize ８` trained a population of 8, `show １` showed run 1."""
    monkeypatch.chdir(tmp_path)  # whatever the command would write, it is not here
    refused(cli, copy, *args)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.db"]


@pytest.mark.parametrize(
    "args, fragments",
    [
        (("--generations", "99999999999999999999999"), ("too large", "1,000,000")),
        (("--popsize", "99999999999999999999999"), ("too large", "1,000,000")),
        (("--set", "generations=10000000"), ("generations must be 1 … 1,000,000", "too large")),
        (("--set", "popsize=99999999999999999999999"), ("too large",)),
        (("--set", "hidden=100000"), ("4,096 units",)),
        (("--set", "n_rules=0"), ("n_rules must be 1 …",)),
    ],
)
def test_counts_have_upper_bounds_that_say_so(cli, tmp_path, args, fragments):
    """Before: `--generations 99999999999999999999999` started training, and a huge popsize was
    refused as 'must be even and >= 2'."""
    db = tmp_path / "runs.db"
    small = ("--set", "hidden=4,4", "--episode-steps", "50", "--executor", "serial", "--quiet")
    line = assert_one_error_line(
        cli("run", "--preset", "demo", *small, *args, "--db", db), *fragments
    )
    assert "even" not in line
    assert not db.exists()


# -- item 1: empty and odd values are refused, never taken for the default --------------------


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("--merge-at", ""), "--merge-at"),
        (("--set", "merge_at="), "merge_at= is empty"),
        (("--name", ""), "cannot be empty"),
        (("--name", " "), "cannot be empty"),
        (("--name", " mine2"), "start or end with a space"),
        (("--name", "mine2 "), "start or end with a space"),
        (("--name", "a\nb"), "control characters"),
        (("--name", "a\tb"), "control characters"),
        (("--name", "a\x1b[31mb"), "control characters"),
        (("--preset", ""), "unknown preset ''"),
    ],
)
def test_empty_names_and_control_characters_are_refused(cli, copy, args, fragment):
    """Before: `--merge-at ""` meant no merges and `--name ""` the default name, while `" "`
    was refused; a newline in a name broke every listing."""
    refused(cli, copy, "run", "--preset", "demo", *TINY, *args, fragments=(fragment,))


def test_a_config_file_name_is_checked_as_name_is(cli, copy, tmp_path):
    settings = tmp_path / "run.toml"
    for name in ('""', '" mine2"', '"a\\nb"'):  # TOML strings: the last holds a newline
        settings.write_text(f'preset = "demo"\nname = {name}\n')
        refused(cli, copy, "run", *TINY, "--config", settings, fragments=("run.toml: name",))


def test_names_are_checked_on_rename_and_tag_too(cli, copy):
    refused(cli, copy, "rename", "mine", "a\nb", fragments=("control characters",))
    refused(cli, copy, "rename", "mine", " mine", fragments=("space",))
    refused(cli, copy, "tag", "mine", "x\ty", fragments=("control characters",))


@pytest.mark.parametrize(
    "setting, fragment",
    [
        ("sigma_init=-1", "sigma_init must be > 0"),
        ("sigma_init=0", "sigma_init must be > 0"),
        ("sigma_decay=2", "sigma_decay must be in (0, 1]"),
        ("sigma_decay=0", "sigma_decay must be in (0, 1]"),
        ("sigma_limit=0.5", "sigma_limit must be in [0, sigma_init = 0.1]"),
        ("sigma_limit=-0.01", "sigma_limit must be in [0"),
        ("learning_rate=0", "learning_rate must be > 0"),
        ("learning_rate_decay=1.5", "learning_rate_decay must be in (0, 1]"),
        ("learning_rate_limit=1", "learning_rate_limit must be in [0, learning_rate = 0.1]"),
        ("weight_decay=-1", "weight_decay must be >= 0"),
        ("init_std=-0.1", "init_std must be >= 0"),
        ("input_noise=-1", "input_noise must be >= 0"),
    ],
)
def test_every_es_setting_has_its_range(cli, copy, setting, fragment):
    """Before: σ < 0, a decay of 2 or a negative noise trained happily. The ranges live in
    RunConfig, so the Python API refuses the same values."""
    from antmorph.evolution.presets import get_preset
    from antmorph.evolution.settings import parse_setting

    refused(cli, copy, "run", "--preset", "demo", *TINY, "--set", setting, fragments=(fragment,))
    name, _, text = setting.partition("=")
    with pytest.raises(ValueError, match=re.escape(fragment)):
        get_preset("demo").replace(**{name: parse_setting(name, text)})


def test_a_branch_refuses_merges_it_would_never_reach(cli, copy):
    """The merge of run 1 is after generation 1: a branch from it starts there. Before, a
    merge at or before the branch point was silently dropped."""
    for merges, generations in (("1", "4"), ("4", "4"), ("2,5", "4")):
        line = refused(
            cli,
            copy,
            "branch",
            "--from-merge",
            "1",
            "--generations",
            generations,
            "--merge-at",
            merges,
            "--executor",
            "serial",
            "--quiet",
        )
        assert "lie in 2 … 3" in line, line


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("--seeds", "0"), "1 … 1,000 seeds"),
        (("--seeds", "5000"), "1 … 1,000 seeds"),
        (("--seeds", ""), "--seeds"),
        (("--branches", "10"), "at most 4 branches"),
        (("--merge-at", "30,40", "--branches", "2"), "at most 1 branch "),
        (("--models", "static", "--branches", "1"), "no model of the study merges"),
        (("--report-dir", "/dev/null/x"), "/dev/null is not a directory"),
        (("--report-dir", "/proc/x"), "--report-dir /proc/x cannot be created: /proc: "),
        (("--seeds", "1,"), "got '1,'"),
        (("--seeds", ",3"), "got ',3'"),
        (("--seeds", "0,,1"), "got '0,,1'"),
        (("--report-dir", ""), "--report-dir is empty"),
        (("--protocol", ""), "a protocol name cannot be empty"),
        (("--episodes", "99999999999999999999999"), "too large"),
    ],
)
def test_study_create_refuses_what_would_fail_later(cli, tmp_path, args, fragment):
    """Before: zero seeds made a study whose report task fails forever, --branches 10 was
    capped at 4 in silence, and an unwritable report directory failed at the very end."""
    db = tmp_path / "study.db"
    assert_one_error_line(
        cli("study", "create", "s", "--scale", "quick", *args, "--db", db), fragment
    )
    assert not db.exists()


@pytest.mark.parametrize(
    "name, fragment",
    [
        ("", "cannot be empty"),
        ("a\nb", "control characters"),
        (" s", "space"),
        ("x" * 300, "at most 256 characters"),
    ],
)
def test_study_names_are_checked_as_run_names(cli, tmp_path, name, fragment):
    db = tmp_path / "study.db"
    assert_one_error_line(cli("study", "create", name, "--scale", "quick", "--db", db), fragment)
    assert not db.exists()


def test_the_branches_a_schedule_allows_are_accepted(cli, tmp_path):
    """The default (the paper's four) gives way to a shorter schedule; as many as there are
    is accepted."""
    db = tmp_path / "study.db"
    for name, extra in (("short", ()), ("exact", ("--branches", "1"))):
        result = cli(
            "study",
            "create",
            name,
            "--scale",
            "quick",
            "--merge-at",
            "30,40",
            *extra,
            "--seeds",
            "1",
            "--report-dir",
            tmp_path / name,
            "--db",
            db,
        )
        assert result.exit_code == 0, result.stderr
        assert "1 branch," in result.stderr, result.stderr


def test_long_values_are_cut_in_error_lines(cli, copy):
    """Before: a 100,000-character tag came back in a 100 kB error line."""
    long = "x" * 100_000
    for args in (
        ("tag", "mine", long),
        ("show", long),
        ("run", "--preset", long),
        ("run", "--set", f"{long}=1"),
        ("run", "--set", f"popsize={long}"),
        ("evaluate", "mine", "--morphologies", long),
        ("evaluate", "mine", "--protocol", long),
        ("study", "show", long),
        ("runs", "--state", long),
        ("run", "--executor", long),
    ):
        line = refused(cli, copy, *args, fragments=("characters)",))
        assert re.search(r"\(100,00[0-9] characters\)", line) and len(line) < 1000, line


# -- item 2: messages that say what is wrong ---------------------------------------------------


def test_an_empty_protocol_is_refused_not_read_as_the_paper(cli, copy):
    """Before: `evaluate --protocol ""` described (and ran) the paper's protocol."""
    for command in (("report",), ("compare", "demo", "demo-hml"), ("evaluate", "mine")):
        refused(cli, copy, *command, "--protocol", "", fragments=("protocol name",))


# -- item 3: hints keep the database -----------------------------------------------------------


def hint(text: str, after: str) -> list[str]:
    """The command a line suggests after ``after`` (up to ',' or ';' or the end), as argv."""
    suggested = text.split(after, 1)[1]
    return shlex.split(re.split(r"[,;]| then ", suggested)[0])


def test_the_next_hint_of_run_names_the_database(cli, tmp_path, monkeypatch):
    """Before: `run --db other.db` suggested `antmorph evaluate 1`, which acts on ./antmorph.db."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("ANTMORPH_DB", raising=False)
    (tmp_path / "my dir").mkdir()
    result = cli("run", "--preset", "demo", *TINY, "--db", "my dir/other.db")
    assert result.exit_code == 0, result.stderr
    suggested = hint(result.stderr, "next: ")
    quick = ["--protocol", "quick"]  # a short run's: issue 35
    assert suggested == ["antmorph", "evaluate", "1", *quick, "--db", "my dir/other.db"], suggested
    default = cli("run", "--preset", "demo", *TINY)
    assert default.exit_code == 0, default.stderr
    assert hint(default.stderr, "next: ") == ["antmorph", "evaluate", "1", *quick], default.stderr
    named = cli("run", "--preset", "demo", *TINY, env={"ANTMORPH_DB": str(tmp_path / "env.db")})
    assert hint(named.stderr, "next: ")[-2:] == ["--db", str(tmp_path / "env.db")], named.stderr


def test_the_hints_of_study_create_work_as_printed(cli, tmp_path, monkeypatch):
    """Before: `study create … --db other.db` said `next: antmorph study plan NAME`, which then
    failed on ./antmorph.db. The hint, typed as printed, plans the study it was printed for."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("ANTMORPH_DB", raising=False)
    db = tmp_path / "my studies.db"
    created = cli(
        "study", "create", "q", "--scale", "quick", "--models", "static", "--seeds", "1", "--db", db
    )
    assert created.exit_code == 0, created.stderr
    plan = hint(created.stderr, "next: ")
    assert plan == ["antmorph", "study", "plan", "q", "--db", str(db)], created.stderr
    assert hint(created.stderr, ", then ")[:4] == ["antmorph", "study", "run", "q"]
    planned = cli(*plan[1:], "--measure-seconds", "0.1", "--json")
    assert planned.exit_code == 0, planned.stderr
    line = assert_one_error_line(cli("study", "show", "qq", "--db", db), "did you mean 'q'?")
    assert f"antmorph study create qq --db '{db}'" in line
    assert not (tmp_path / "antmorph.db").exists()


def test_study_plan_and_report_refuse_zero_cores_and_an_empty_directory(cli, tmp_path):
    """Before: `study plan --cores 0` was a ZeroDivisionError traceback, and `study report
    --out ""` took the working directory for the study's report directory."""
    db = tmp_path / "study.db"
    created = cli(
        "study",
        "create",
        "q",
        "--scale",
        "quick",
        "--models",
        "static",
        "--seeds",
        "1",
        "--report-dir",
        tmp_path / "report",
        "--db",
        db,
    )
    assert created.exit_code == 0, created.stderr
    sqlite3.connect(db).close()
    for args, fragment in (
        (("plan", "q", "--cores", "0"), "at least 1"),
        (("plan", "q", "--cores", "2,３"), "digits 0-9"),
        (("report", "q", "--out", ""), "--out is empty"),
    ):
        refused(cli, db, "study", *args, fragments=(fragment,))


def test_the_hints_of_error_lines_name_the_database_too(cli, copy):
    """Before: a damaged record said `antmorph db check` lists it, which checks ./antmorph.db."""
    with sqlite3.connect(copy) as connection:
        connection.execute("UPDATE runs SET config = '{not json' WHERE name = 'other'")
    sqlite3.connect(copy).close()
    line = refused(cli, copy, "show", "other", fragments=("not valid JSON",))
    checked = cli(*shlex.split(line.split("`")[1])[1:])  # the hint, typed as printed
    assert checked.exit_code == 1 and "run 2 (other): stored config" in checked.stdout, checked
    assert "1 problem in" in checked.stderr and str(copy) in checked.stderr, checked.stderr


def test_a_hint_hides_the_password_of_a_url():
    from antmorph.text import command, use_database

    try:
        use_database("postgresql://me:s3cret@db.example/runs")
        line = command("evaluate", 3)
    finally:
        use_database(None)
    assert line == "antmorph evaluate 3 --db 'postgresql://me:***@db.example/runs'"
    assert "s3cret" not in line


# -- item 4: the morphology example works; counts agree with their nouns -----------------------


def test_the_morphology_example_of_the_error_is_accepted(cli, copy):
    """Before: the error suggested '0.4,0.4,0.38,0.4', which --morphologies splits into four
    bodies and refuses."""
    line = refused(cli, copy, "evaluate", "mine", "--morphologies", "bogus")
    example = re.findall(r"'([^']*)'", line)[-1]
    result = cli("evaluate", "mine", "--morphologies", example, *TINY_EVALUATION, "--db", copy)
    assert result.exit_code == 0, result.stderr
    assert "1 body × 1 episode × 5 steps" in result.stdout, result.stdout  # not "1 bodies"


def test_counts_agree_with_their_nouns():
    from antmorph.text import plural

    assert [plural(n, "body") for n in (0, 1, 2)] == ["0 bodies", "1 body", "2 bodies"]
    assert plural(1, "branch") == "1 branch" and plural(1600, "generation") == "1,600 generations"


def test_json_for_a_terminal_escapes_what_a_terminal_would_act_on_and_keeps_the_value():
    """The database commands' --json: UTF-8 as stored, but no C1 control, DEL, format character
    or line separator reaches the terminal raw; a parser reads exactly what was stored."""
    import json
    import unicodedata

    from antmorph.text import printable_json

    hostile = [chr(c) for c in (*range(0x7F, 0xA0), 0x200B, 0x202E, 0x2028, 0x2029, 0xFEFF)]
    value = {"note": "«é» " + "".join(hostile) + "\U000e0001 \x1b[2J\n", "names": ["ø"]}
    printed = printable_json(json.dumps(value, indent=1, ensure_ascii=False))
    assert json.loads(printed) == value
    assert "«é»" in printed and '"ø"' in printed  # not ASCII-escaped
    raw = {unicodedata.category(c) for c in printed if c != "\n"}  # the indentation's own
    assert not raw & {"Cc", "Cf", "Zl", "Zp"}, raw


# -- item 5: lookups say what exists ------------------------------------------------------------


def test_an_unknown_run_suggests_the_close_names(cli, stored):
    """Before: 'no run with name 'mien'' and nothing more."""
    refused(cli, stored, "show", "mien", fragments=("did you mean 'mine'?",))
    refused(cli, stored, "export", "othr", fragments=("did you mean 'other'?",))


def test_an_empty_database_says_how_to_start(cli, copy):
    """Before: `runs` printed an empty table and `compare static abcd` said there is no run
    named 'static'."""
    assert cli("rm", "mine", "other", "--yes", "--db", copy).exit_code == 0
    listing = cli("runs", "--db", copy)
    assert listing.exit_code == 0, listing.stderr
    assert "no runs yet" in listing.stdout
    assert f"antmorph run --preset demo --db {copy}" in listing.stdout, listing.stdout
    line = refused(cli, copy, "compare", "static", "abcd", fragments=("has no runs yet",))
    assert "no run with name" not in line
    refused(cli, copy, "show", "1", fragments=("no runs yet", "antmorph run --preset demo"))


@pytest.mark.parametrize("args", [("runs",), ("show", "1"), ("compare", "static", "abcd")])
def test_a_database_that_is_not_there_says_how_to_make_one_and_makes_nothing(cli, tmp_path, args):
    """Before: 'no antmorph database at PATH' and nothing more, on a user's first command."""
    missing = tmp_path / "typo.db"
    line = assert_one_error_line(
        cli(*args, "--db", missing),
        f"no antmorph database at {missing}",
        f"`antmorph run --preset demo --db {missing}` makes one",
    )
    assert "Traceback" not in line and not missing.exists()


def test_runs_that_match_no_filter_say_so(cli, stored):
    result = cli("runs", "--tag", "nothing", "--db", stored)
    assert result.exit_code == 0 and "no run matches these filters (2 runs" in result.stdout


def test_compare_names_the_model_without_runs_and_the_candidates(cli, stored):
    """Before: `compare demo demo-hml` printed tables of nothing and exited 0."""
    shown = cli("show", "mine", "--db", stored)
    mine = re.search(r"model (\w+) \(", shown.stdout)[1]
    line = refused(
        cli,
        stored,
        "compare",
        "demo",
        "demo-hml",
        "--protocol",
        "tiny",
        fragments=(
            "'demo-hml' is model",
            "0 runs that count under protocol tiny",
            "not evaluated under 'tiny'",
            f"{mine} (demo*, 1 run)",
        ),
    )
    assert line.count("(demo*") == 1
    refused(
        cli,
        stored,
        "compare",
        "demo",
        "rules-500",
        "--protocol",
        "tiny",
        fragments=("preset rules-500 has no runs", mine),
    )
    refused(
        cli,
        stored,
        "compare",
        "demo",
        "zzz",
        "--protocol",
        "tiny",
        fragments=("no run with name 'zzz'", mine),
    )


def test_names_are_never_cut_short_in_a_narrow_terminal(cli, copy):
    """Before: at 80 columns `runs` showed 'medium…' for every run of a study and `presets`
    'small-s…', 'noisy-0…': not names anyone can type."""
    from antmorph.evolution.presets import PRESETS

    long = "a-rather-long-run-name-of-a-study-s4"
    assert cli("rename", "other", long, "--db", copy).exit_code == 0
    listing = cli("runs", "--db", copy, env={"COLUMNS": "80"})
    assert listing.exit_code == 0, listing.stderr
    assert any(line.endswith(f"  {long}") for line in listing.stdout.splitlines()), listing.stdout
    assert "tags" not in listing.stdout and "parent" not in listing.stdout  # no run has one
    assert cli("tag", "mine", "best", "--db", copy).exit_code == 0
    assert "tags" in cli("runs", "--db", copy, env={"COLUMNS": "200"}).stdout
    wide = cli("runs", "--db", copy, env={"COLUMNS": "200"}).stdout
    assert long in column(wide, "name"), wide  # the boxed table from 120 columns
    shown = cli("presets", env={"COLUMNS": "80"}).stdout  # its compact form: a line a preset
    first_words = {line.split()[0] for line in shown.splitlines() if line.split()}
    assert set(PRESETS) <= first_words, shown


def column(table: str, header: str) -> str:
    """The cells of a rich table's column, read top to bottom and joined: a folded name reads
    whole again, a cut one ends in '…'."""
    lines = table.splitlines()
    heads = next(line for line in lines if "┃" in line and header in line).split("┃")
    at = next(i for i, cell in enumerate(heads) if cell.strip() == header)
    return "".join(line.split("│")[at].strip() for line in lines if line.count("│") > at)


# -- issue 31: format characters, URLs that do not parse, pipes, what is printed ---------------


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("rename", "mine", "\u202eevil"), "format characters ('\\u202e')"),
        (("rename", "mine", "a\u200bb"), "format characters"),
        (("tag", "mine", "\u2066x"), "a tag is 1 to 64 characters"),
        (("run", "--preset", "demo", *TINY, "--name", "r\u202el"), "format characters"),
        (("study", "create", "s\u202e", "--scale", "quick"), "format characters"),
        (("evaluate", "mine", "--protocol", "p\u202e", "--episodes", "1"), "format characters"),
    ],
)
def test_format_characters_are_refused_wherever_names_are_checked(cli, copy, args, fragment):
    """A right-to-left override shows `\\u202eevil` as `live`. Before: control characters were
    refused, format characters (Unicode category Cf) were not."""
    refused(cli, copy, *args, fragments=(fragment,))


@pytest.mark.parametrize(
    "url", ["postgresql://bob:s3cretPW@[::1/db", "postgresql://bob:s3cretPW@host:notaport/db"]
)
def test_a_url_that_does_not_parse_shows_no_password(cli, tmp_path, url):
    """Before: `error: --db 'postgresql://bob:s3cretPW@[::1/db' is not a file path…`."""
    from antmorph.text import command, use_database

    for args in (("runs",), ("run", "--preset", "demo", *TINY), ("evaluate", "mine")):
        result = cli(*args, "--db", url)
        assert_one_error_line(result, "bob:***@", "is not a file path or a database URL")
        assert "s3cretPW" not in result.stderr + result.stdout
    try:
        use_database(url)
        assert "s3cretPW" not in command("runs") and "bob:***@" in command("runs")
    finally:
        use_database(None)


@pytest.mark.e2e
def test_a_pipe_or_a_device_is_no_database(tmp_path):
    """Before: `--db FIFO` waited for a writer forever (SQLite opens the pipe for reading), in
    every command and in antmorph.open."""
    import subprocess
    import sys

    from processes import antmorph

    fifo = tmp_path / "fifo.db"
    os.mkfifo(fifo)
    for db, args in (
        (fifo, ("runs",)),
        (fifo, ("run", "--preset", "demo", *TINY)),
        (fifo, ("evaluate", "mine", "--protocol", "quick")),
        ("/dev/null", ("show", "1")),
    ):
        result = antmorph(*args, "--db", db, timeout=60)
        assert_one_error_line(result, f"{db} is not a regular file")
    opened = subprocess.run(
        [sys.executable, "-c", f"import antmorph; antmorph.open({str(fifo)!r})"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert opened.returncode == 1 and "is not a regular file" in opened.stderr, opened.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo.db"]


def test_user_text_reaches_the_terminal_with_its_escape_sequences_escaped(cli, copy, tmp_path):
    """A note, a name or a path holding terminal escape sequences (clear the screen, set the
    window title) or a direction override is printed as its escapes. Before: `show` sent a
    note's sequences to the terminal as they were."""
    note = "\x1b[2J\x1b]0;pwned\x07cleared\nsecond line \u202eevil"
    assert cli("note", "mine", note, "--db", copy).exit_code == 0
    connection = sqlite3.connect(copy)  # a name stored before names were checked
    with connection:
        connection.execute("UPDATE runs SET name = 'old\x1b[31mred\u202e' WHERE id = 2")
    connection.close()
    raw = ("\x1b", "\x07", "\u202e")
    for args in (
        ("show", "mine"),
        ("show", "2"),
        ("note", "mine"),
        ("runs",),
        ("report", "--protocol", "tiny"),
        ("diff", "1", "2"),
        ("rename", "2", "new-name"),
    ):
        result = cli(*args, "--db", copy, env={"COLUMNS": "250"})  # names whole on a line
        assert result.exit_code == 0, (args, result.stderr)
        out = result.stdout + result.stderr
        assert not any(c in out for c in raw), (args, out)
        shown = "\\x1b[2J" if args[0] in ("show", "note") and "mine" in args else "\\x1b[31m"
        assert shown in out, (args, out)
    assert "second line" in cli("note", "mine", "--db", copy).stdout.splitlines()[1]
    missing = tmp_path / "a\x1b[2Jb.db"
    line = assert_one_error_line(cli("runs", "--db", missing), "a\\x1b[2Jb.db")
    assert "\x1b" not in line
