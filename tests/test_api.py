"""The library face: antmorph.open's DataFrames against `export`, a loaded policy replaying the
stored evaluation bit for bit through the Gymnasium environment, the policy file, and policies
from elsewhere scored as their own model."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_error_line
from stores import postgres_url  # noqa: F401  (the fixture)

import antmorph

LONGER = ["--episodes", "2", "--episode-steps", "150", "--executor", "serial", "--quiet"]
"""An evaluation long enough that a replay which drifts by one bit shows it."""


def _evaluate(cli, db, *what: str) -> None:
    result = cli(
        "evaluate",
        *what,
        "--protocol",
        "walk150",
        "--morphologies",
        "standard,FL-0.35",
        *LONGER,
        "--db",
        db,
    )
    assert result.exit_code == 0, result.stderr


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory, trained_db) -> Path:
    """trained_db with run 'mine' also scored under 'walk150' (2 bodies × 2 episodes × 150)."""
    import shutil

    from conftest import invoke

    db = tmp_path_factory.mktemp("api") / "runs.db"
    shutil.copyfile(trained_db, db)
    _evaluate(invoke, db, "mine")
    return db


# -- import ---------------------------------------------------------------------------------------


def test_import_antmorph_loads_nothing_heavy_and_the_public_names_are_documented():
    code = (
        "import sys, antmorph; heavy = ('numpy', 'pandas', 'matplotlib', 'sklearn', 'ray', "
        "'gymnasium', 'mujoco', 'sqlalchemy'); print([m for m in heavy if m in sys.modules]); "
        "antmorph.open; print([m for m in ('matplotlib', 'sklearn', 'ray') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    at_import, after_open = out.stdout.splitlines()
    assert at_import == "[]"
    assert after_open == "[]"  # opening a database needs neither plots, K-Means nor Ray
    for name in antmorph.__all__:
        value = getattr(antmorph, name)
        assert name in ("__version__", "ENV_ID") or (value.__doc__ or "").strip(), name
    assert set(antmorph.__all__) <= set(dir(antmorph))


# -- DataFrames -----------------------------------------------------------------------------------


def test_presets_frame_is_presets_json_with_each_setting_a_column_that_trains_as_the_preset(cli):
    """``antmorph.presets()`` for scripts: the rows of ``presets --json`` in its order, and each
    preset's settings as ``config.<name>`` columns that, read back as a stored config, are the
    preset itself, so ``lab.train(preset, popsize=frame.loc[preset, "config.popsize"] // 2)``
    changes exactly one setting."""
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.presets import PAPER_MERGES, PRESETS

    frame = antmorph.presets()
    listed = json.loads(cli("presets", "--json").stdout)
    assert list(frame.index) == [row["preset"] for row in listed] == list(PRESETS)
    for row in listed:
        shown = frame.loc[row["preset"]]
        assert {k: shown[k] for k in row if k != "config"} == {
            k: v for k, v in row.items() if k != "config"
        }
        settings = {
            k.removeprefix("config."): v for k, v in shown.items() if k.startswith("config.")
        }
        assert settings == {
            k: tuple(v) if isinstance(v, list) else v for k, v in row["config"].items()
        }
        assert RunConfig.from_dict(row["config"]) == PRESETS[row["preset"]]
    assert frame.loc["evolve-merge", "config.merge_at"] == PAPER_MERGES
    assert frame.loc["evolve-merge", "parameters_after_merges"] == 384 * 5


def test_the_frames_are_the_export(evaluated, cli):
    db = antmorph.open(evaluated)
    assert db.show("mine") == json.loads(cli("show", "mine", "--json", "--db", evaluated).stdout)
    data = json.loads(cli("export", "mine", "--db", evaluated).stdout)
    generations = db.generations("mine")
    import io

    import pandas as pd

    csv = cli("export", "mine", "--format", "csv", "--db", evaluated).stdout
    pd.testing.assert_frame_equal(
        generations.drop(columns="fitness"), pd.read_csv(io.StringIO(csv))
    )
    for row, exported in zip(generations.itertuples(), data["generations"]):
        for key, value in exported.items():
            got = getattr(row, key)
            if key == "fitness":
                assert got.tolist() == value
            else:
                assert got == value and type(value)(got) == value, key
    assert generations.dtypes["generation"] == np.int64
    assert generations.dtypes["fitness_mean"] == np.float64
    assert generations.dtypes["env_steps"] == np.int64

    merges = db.merges("mine")
    assert len(merges) == len(data["merge_events"]) == 1
    assert merges.loc[0, "rules_after"] == data["merge_events"][0]["rules_after"]
    assert (
        merges.loc[0, "rule_table_after"].ravel().tolist()
        == (data["merge_events"][0]["rule_table_after"])
    )

    episodes = db.evaluations("mine", protocol="walk150")
    exported = {
        (g["generation"], g["max_steps"], e["morphology"], e["episode"]): e
        for g in data["evaluations"]
        for e in g["episodes"]
    }
    assert len(episodes) == 4
    for row in episodes.itertuples():
        e = exported[(row.generation, row.max_steps, row.morphology, row.episode)]
        assert (row.score, row.progress, row.steps, row.task) == (
            e["score"],
            e["progress"],
            e["steps"],
            e["task"],
        )
    assert len(db.evaluations("mine")) == 4 + 2  # and the 5-step 'tiny' episodes

    runs = db.runs()
    listed = json.loads(cli("runs", "--json", "--db", evaluated).stdout)
    assert runs["name"].tolist() == [r["name"] for r in listed]
    times = ("created_at", "started_at", "ended_at", "heartbeat_at")  # as UTC datetimes
    for column in listed[0]:
        expected = [r[column] for r in listed]
        if column in times:
            expected = [pd.Timestamp(t, unit="s", tz="UTC") for t in expected]
        got = [list(v) if isinstance(v, tuple) else v for v in runs[column]]
        if column in ("seconds_per_generation", "eta_s"):  # floats: NaN where JSON has null
            assert runs[column].dtype == np.float64
            got = [None if np.isnan(v) else v for v in got]
        assert got == expected, column
    assert runs.loc[1, "config.n_rules"] == 16 and runs.loc[1, "config.hidden"] == (4, 4)
    assert db.runs(preset="demo-hml")["name"].tolist() == ["other"]
    assert db.runs(name="mi*")["name"].tolist() == ["mine"]
    assert db.runs(state="RUNNING").empty

    table = db.table1("walk150")
    report = json.loads(cli("report", "--protocol", "walk150", "--json", "--db", evaluated).stdout)
    assert table["label"].tolist() == [r["label"] for r in report["rows"]]
    mine = table.set_index("label").loc["demo*"]
    assert mine["novel_mean"] == report["rows"][0]["novel"]["mean"]
    assert mine["original_n"] == 1 and mine["runs"] == ("mine",)


def test_run_details_and_read_only(evaluated):
    from antmorph.store import MissingDatabaseError

    before = evaluated.read_bytes()
    with antmorph.open(evaluated) as db:
        details = db.run("mine")
        assert details.config.n_rules == 16 and details.seed == 0
        assert details.model_id == db.runs().loc[1, "model_id"]
        assert [p.kind for p in details.provenance] == ["start"]
        assert details.lineage.run.name == "mine" and details.parent is None
        db.generations("mine"), db.table1("walk150"), db.policy("mine")
        with pytest.raises(ValueError, match="write=True"):
            antmorph.evaluate_policy(lambda o: np.zeros(8), "walk150", db=db, name="x")
    assert evaluated.read_bytes() == before
    # as the store says it (a MissingDatabaseError is also a FileNotFoundError)
    with pytest.raises(MissingDatabaseError, match="no antmorph database at"):
        antmorph.open(evaluated.parent / "missing.db")
    assert not (evaluated.parent / "missing.db").exists()


def test_a_run_is_taken_by_its_id_as_an_int_numpy_int_or_digits_as_by_its_name(evaluated):
    """Before: db.generations(1) raised AttributeError ('int' object has no attribute
    'isdigit'), and so did every method given an id from db.runs()['id']."""
    import pandas as pd

    db = antmorph.open(evaluated)
    mine = db.runs(name="mine")["id"].iloc[0]  # numpy.int64, as a DataFrame holds it
    for ref in (mine, int(mine), str(mine)):
        pd.testing.assert_frame_equal(db.generations(ref), db.generations("mine"))
        pd.testing.assert_frame_equal(db.merges(ref), db.merges("mine"))
        pd.testing.assert_frame_equal(
            db.evaluations(ref, protocol="walk150"), db.evaluations("mine", protocol="walk150")
        )
        assert db.run(ref).name == "mine"
        assert db.policy(ref).content_hash == db.policy("mine").content_hash
        assert db.export(ref) == db.export("mine")
        by_id, by_name = db.diff(ref, "other"), db.diff("mine", "other")
        assert by_id.a.run == by_name.a.run and by_id.groups() == by_name.groups()
    for wrong in (True, 1.0, None):
        with pytest.raises(TypeError, match="a run is an id or a name"):
            db.run(wrong)


# -- a loaded policy ------------------------------------------------------------------------------


def test_a_loaded_policy_replays_the_stored_evaluation_bit_for_bit_through_gymnasium(evaluated):
    """Every stored 150-step episode, played again by db.policy through gymnasium.make with
    the episode's seed: the same score to the last bit and the same length."""
    import gymnasium

    from antmorph.env.morphology import by_name
    from antmorph.evolution.evaluation import episode_seed

    db = antmorph.open(evaluated)
    details, policy = db.run("mine"), db.policy("mine")
    assert policy.kind == "hebbian" and policy.rule_assignment.max() < policy.rule_table.shape[0]
    episodes = db.evaluations("mine", protocol="walk150")
    for row in episodes.itertuples():
        body = by_name(row.morphology)
        env = gymnasium.make(
            antmorph.ENV_ID,
            morphology=row.morphology,
            port_version=details.config.port_version,
            task=row.task,
            max_episode_steps=row.max_steps,
        )
        seed = episode_seed(details.seed, body, row.episode)
        observation, _ = env.reset(seed=seed)
        policy.reset(seed)
        totals = np.zeros(5)
        steps = 0
        while True:
            observation, _, terminated, truncated, info = env.step(policy.act(observation))
            totals += info["terms"]
            steps += 1
            if terminated or truncated:
                break
        score = totals.sum() if row.task == "walk" else totals[1]
        assert (score, steps) == (row.score, row.steps), row
    assert policy.weights.shape == (policy.spec.n_connections,)


def test_the_policy_file_round_trips_exactly(evaluated, cli, tmp_path):
    path = tmp_path / "mine.npz"
    result = cli("export", "mine", "--policy", path, "--db", evaluated)
    assert result.exit_code == 0, result.stderr
    stored = antmorph.open(evaluated).policy("mine")
    loaded = antmorph.load_policy(path)
    assert np.array_equal(loaded.params, stored.params) and loaded.spec == stored.spec
    assert loaded.params.tobytes() == stored.params.tobytes()
    assert loaded.content_hash == stored.content_hash
    assert (loaded.port_version, loaded.max_steps) == (stored.port_version, stored.max_steps)
    assert loaded.origin["run"] == "mine" and loaded.origin["model_id"] == stored.origin["model_id"]
    observation = np.linspace(-1, 1, 28)
    loaded.reset(7), stored.reset(7)
    for _ in range(5):
        assert loaded.act(observation).tobytes() == stored.act(observation).tobytes()
    other = antmorph.open(evaluated).policy("other")
    other.save(tmp_path / "other.npz")
    assert antmorph.load_policy(tmp_path / "other.npz").content_hash == other.content_hash

    (tmp_path / "not.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not an antmorph policy file"):
        antmorph.load_policy(tmp_path / "not.npz")
    np.savez(tmp_path / "plain.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not an antmorph policy file"):
        antmorph.load_policy(tmp_path / "plain.npz")


def test_export_policy_refusals_are_one_line(trained_copy, cli, tmp_path):
    before = trained_copy.read_bytes()
    assert_one_error_line(
        cli("export", "mine", "--policy", tmp_path / "p.txt", "--db", trained_copy), ".npz"
    )
    assert_one_error_line(
        cli(
            "export",
            "mine",
            "--policy",
            tmp_path / "p.npz",
            "--generation",
            "9",
            "--db",
            trained_copy,
        ),
        "kept no checkpoint of generation 9",
    )
    assert not (tmp_path / "p.npz").exists()
    assert trained_copy.read_bytes() == before


# -- policies from elsewhere ----------------------------------------------------------------------

LINEAR = np.random.default_rng(5).normal(0.0, 0.3, (8, 28))


def linear(observation: np.ndarray) -> np.ndarray:
    """A fixed linear map: the external policy of these tests."""
    return np.tanh(LINEAR @ observation)


def test_an_external_policy_is_its_own_row_and_re_scoring_stores_nothing_twice(
    trained_copy, cli, tmp_path
):
    _evaluate(cli, trained_copy, "mine")
    scores = [
        antmorph.evaluate_policy(linear, "walk150", db=trained_copy, name="linear", seed=s)
        for s in (0, 1)
    ]
    assert [s.run_name for s in scores] == ["linear-s0", "linear-s1"]
    assert all(s.complete and s.added == 4 for s in scores)
    again = antmorph.evaluate_policy(linear, "walk150", db=trained_copy, name="linear", seed=1)
    assert again.added == 0 and again.novel == scores[1].novel

    # the stored model's own policy, scored as an external one, scores as its run does
    path = tmp_path / "mine.npz"
    cli("export", "mine", "--policy", path, "--db", trained_copy)
    copy = antmorph.evaluate_policy(path, "walk150", db=trained_copy)
    db = antmorph.open(trained_copy)
    table = db.table1("walk150").set_index("label")
    assert table.loc["demo*", "novel_mean"] == copy.novel
    assert table.loc["demo*", "original_mean"] == copy.original
    # one row per model, never pooled: the external ones are labelled and apart
    assert table.loc["linear (external)", "original_n"] == 2
    assert table.loc["linear (external)", "runs"] == ("linear-s0", "linear-s1")
    assert table.loc["mine (external)", "external"] and not table.loc["demo*", "external"]
    assert table.loc["demo*", "runs"] == ("mine",)

    # the same file under another name is the same model: its seed 0 is stored once
    renamed = antmorph.evaluate_policy(path, "walk150", db=trained_copy, name="renamed")
    assert renamed.run_name == copy.run_name and renamed.added == 0
    # a name taken by another policy (another content) is refused; a Python callable's
    # identity is its name: the user's word that it is the same policy
    with pytest.raises(ValueError, match="give this policy a new name"):
        antmorph.evaluate_policy(db.policy("other"), "walk150", db=trained_copy, name="linear")

    report = json.loads(
        cli("report", "--protocol", "walk150", "--json", "--db", trained_copy).stdout
    )
    labels = [row["label"] for row in report["rows"]]
    assert labels[:1] == ["demo*"] and "linear (external)" in labels
    compared = cli(
        "compare", "linear (external)", "demo*", "--protocol", "walk150", "--db", trained_copy
    )
    assert compared.exit_code == 0, compared.stderr


def test_the_command_line_scores_a_file_and_a_function_and_refuses_what_has_no_training(
    trained_copy, cli, tmp_path, monkeypatch
):
    (tmp_path / "mypolicies.py").write_text(
        "import numpy as np\n"
        "W = np.random.default_rng(5).normal(0.0, 0.3, (8, 28))\n"
        "def walker(observation):\n"
        "    return np.tanh(W @ observation)\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    result = cli(
        "evaluate",
        "--policy",
        "mypolicies:walker",
        "--protocol",
        "walk150",
        "--morphologies",
        "standard,FL-0.35",
        *LONGER,
        "--json",
        "--db",
        trained_copy,
    )
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)[0]
    assert summary["name"] == "walker-s0" and summary["external"] and summary["complete"]
    # the same map as a Python callable: the same episodes, the same scores
    direct = antmorph.evaluate_policy(linear, "walk150", db=trained_copy, name="direct")
    assert direct.novel == summary["novel"] and direct.original == summary["original"]

    before = trained_copy.read_bytes()
    for args, fragment in (
        (("evaluate", "walker-s0"), "no training to evaluate"),
        (("render", "walker-s0", "-o", tmp_path / "w.mp4"), "no training to render"),
        (("evaluate", "--policy", "nosuchmodule:f", "--protocol", "walk150"), "No module"),
        (("evaluate", "--policy", "plain", "--protocol", "walk150"), "module:function"),
        (("evaluate", "mine", "--policy", "mypolicies:walker"), "give no RUN"),
        (("resume", "walker-s0"), "no training to resume"),
    ):
        result = cli(*args, "--db", trained_copy)
        assert result.exit_code != 0 and fragment in result.stderr, (args, result.stderr)
        assert "Traceback" not in result.stderr
    assert trained_copy.read_bytes() == before
    assert cli("db", "check", "--db", trained_copy).exit_code == 0


@pytest.mark.postgres
def test_the_library_reads_and_scores_on_postgresql(postgres_url, cli):  # noqa: F811
    from conftest import TRAINED_RUN

    from antmorph.env.morphology import by_name, standard
    from antmorph.evolution.evaluation import EvaluationProtocol

    tiny = EvaluationProtocol("pg-tiny", (standard(), by_name("FL-0.35")), 2, 50)
    result = cli("run", "--preset", "demo", *TRAINED_RUN, "--name", "pg", "--db", postgres_url)
    assert result.exit_code == 0, result.stderr
    score = antmorph.evaluate_policy(linear, tiny, db=postgres_url, name="linear")
    assert score.complete and score.episodes == 4
    with antmorph.open(postgres_url) as db:
        assert db.runs()["name"].tolist() == ["pg", "linear-s0"]
        assert db.generations("pg")["generation"].tolist() == [0, 1]
        assert db.policy("pg").kind == "hebbian"
        table = db.table1("pg-tiny").set_index("label")
        assert table.loc["linear (external)", "novel_mean"] == score.novel
        with pytest.raises(ValueError, match="write=True"):
            antmorph.evaluate_policy(linear, tiny, db=db, name="again")
