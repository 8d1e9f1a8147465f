"""The floors (issue 32): `evaluate --baseline zero,random` scores a policy of zero torques and
one of uniform random torques as rows of their own, shown in Table 1 unless `--no-baselines`;
the random one plays the same draws wherever an episode runs. Real episodes, a real file."""

from __future__ import annotations

import json

import numpy as np
from conftest import assert_one_error_line, digest

from antmorph.evolution.baselines import BASELINES, UniformRandom

TINY = ["--protocol", "floor", "--morphologies", "standard,FL-0.35", "--episodes", "2"]
TINY += ["--episode-steps", "60", "--quiet"]


def scored(cli, db, *options: str) -> list[dict]:
    result = cli("report", "--protocol", "floor", "--json", *options, "--db", db)
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)["rows"]


def test_the_baselines_are_rows_of_their_own_and_random_repeats_itself(cli, tmp_path):
    first, second = tmp_path / "a.db", tmp_path / "b.db"
    for db in (first, second):
        result = cli("evaluate", "--baseline", "zero,random", *TINY, "--db", db)
        assert result.exit_code == 0, result.stderr
    rows = {row["label"]: row for row in scored(cli, first)}
    assert set(rows) == {"zero (baseline)", "random (baseline)"}
    assert rows["zero (baseline)"]["model_id"] != rows["random (baseline)"]["model_id"]
    assert scored(cli, first) == scored(cli, second)  # the same draws, episode by episode
    per_body = rows["random (baseline)"]["runs"][0]["per_body"]
    assert per_body != rows["zero (baseline)"]["runs"][0]["per_body"]
    again = cli("evaluate", "--baseline", "random", *TINY, "--db", first)
    assert again.exit_code == 0 and scored(cli, first) == scored(cli, second)  # stored once


def test_report_shows_the_floors_unless_asked_not_to_and_says_how_to_score_them(cli, tmp_path):
    db = tmp_path / "runs.db"
    run = ["--preset", "demo", "--generations", "1", "--popsize", "4", "--episode-steps", "30"]
    run += ["--set", "n_rules=16", "--merge-at", "none", "--executor", "serial", "--quiet"]
    assert cli("run", *run, "--name", "mine", "--db", db).exit_code == 0
    assert cli("evaluate", "mine", *TINY, "--executor", "serial", "--db", db).exit_code == 0
    text = cli("report", "--protocol", "floor", "--db", db).stdout
    assert "no floor under protocol floor yet: `antmorph evaluate --baseline zero,random" in text
    assert cli("evaluate", "--baseline", "zero", *TINY, "--db", db).exit_code == 0
    assert "no floor" not in cli("report", "--protocol", "floor", "--db", db).stdout
    assert "zero (baseline)" in [row["label"] for row in scored(cli, db)]
    hidden = [row["label"] for row in scored(cli, db, "--no-baselines")]
    assert hidden and "zero (baseline)" not in hidden


def test_an_unknown_baseline_is_one_line_and_changes_nothing(cli, tmp_path):
    db = tmp_path / "runs.db"
    assert cli("evaluate", "--baseline", "zero", *TINY, "--db", db).exit_code == 0
    before = digest(db)
    for args in (["--baseline", "zero,walker"], ["--policy", "baseline:walker"]):
        assert_one_error_line(cli("evaluate", *args, *TINY, "--db", db), "walker")
    assert digest(db) == before


def test_random_torques_are_uniform_in_the_actuators_range_from_the_episodes_stream():
    policy = UniformRandom()
    policy.reset(3)
    actions = np.array([policy.act(np.zeros(28)) for _ in range(2000)])
    assert actions.shape == (2000, 8) and actions.min() >= -1 and actions.max() <= 1
    assert abs(actions.mean()) < 0.05 and abs(actions.std() - 1 / np.sqrt(3)) < 0.02
    policy.reset(3)
    assert np.array_equal(policy.act(np.zeros(28)), actions[0])
    assert not np.any(BASELINES["zero"]().act(np.zeros(28)))
