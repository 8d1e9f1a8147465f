"""Typed study task specs (antmorph.study.specs) read the stored study_tasks.spec JSON and give
it back exactly: the same keys in the same order, so the same stored text."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from conftest import TINY_STUDY as TINY
from conftest import invoke

from antmorph.study.specs import (
    BranchTaskSpec,
    EvaluateTaskSpec,
    ReportTaskSpec,
    RunTaskSpec,
    parse_spec,
)

DATA = Path(__file__).parent / "data"
KINDS = {
    "run": RunTaskSpec,
    "branch": BranchTaskSpec,
    "evaluate": EvaluateTaskSpec,
    "report": ReportTaskSpec,
}


def stored_specs(db: Path) -> list[tuple[str, str]]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as connection:
        return connection.execute("SELECT kind, spec FROM study_tasks ORDER BY id").fetchall()


def assert_round_trip(rows: list[tuple[str, str]]) -> None:
    assert rows
    for kind, text in rows:
        spec = parse_spec(kind, json.loads(text))
        assert type(spec) is KINDS[kind]
        assert json.dumps(spec.to_json()) == text, (kind, text)


def test_specs_of_a_study_stored_by_an_older_antmorph_round_trip_exactly():
    assert_round_trip(stored_specs(DATA / "schema4.sqlite"))


def test_specs_of_a_new_study_round_trip_exactly(tmp_path):
    db = tmp_path / "s.db"
    invoke("study", "create", "s", "--db", db, *TINY, "--report-dir", tmp_path / "r", check=True)
    rows = stored_specs(db)
    assert {kind for kind, _ in rows} == set(KINDS)
    assert_round_trip(rows)
    branch = next(parse_spec(k, json.loads(t)) for k, t in rows if k == "branch")
    assert branch.start_generation == branch.merge_generation == 2


def test_a_spec_with_a_key_missing_or_unknown_is_refused():
    with pytest.raises(ValueError, match="missing \\['run'\\]"):
        parse_spec("evaluate", {"target": "run/a/s0", "protocol": "tiny"})
    with pytest.raises(ValueError, match="unknown \\['extra'\\]"):
        parse_spec("evaluate", {"target": "t", "run": "r", "protocol": "p", "extra": 1})
    with pytest.raises(ValueError, match="unknown task kind 'nonsense'"):
        parse_spec("nonsense", {})
    old = parse_spec("report", {"protocol": "quick"})  # before out and figures were stored
    assert (old.out, old.figures) == (None, True)
