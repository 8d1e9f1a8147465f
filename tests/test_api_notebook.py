"""The notebook experience (issue 35): ``db.runs()`` with datetimes, labels and model ids, a
study's progress as numbers, ``db.generations`` in long form over many runs, ``db.replay`` of a
stored episode (equal to the stored score to the last bit, and in Gymnasium by its seed), the
SB3-style quick check ``evaluate_policy(policy, n_episodes=N) -> (mean, std)``, and one
``reset(seed)`` for every policy antmorph plays. Real MuJoCo episodes, real SQLite files."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import TRAINED_RUN, digest, invoke

import antmorph
from antmorph.env import CONTROL_TIMESTEP, episode_streams
from antmorph.env.morphology import by_name, standard
from antmorph.evolution.evaluation import EvaluationProtocol, episode_seed

WALK = ["--protocol", "walk120", "--morphologies", "standard,FL-0.35", "--episodes", "2"]
WALK += ["--episode-steps", "120", "--executor", "serial", "--quiet"]
"""Long enough that a replay drifting by one bit shows it; 'mine' also keeps 'tiny' (5 steps)."""

PLAIN = EvaluationProtocol("plain", (standard(), by_name("FL-0.35")), 2, 60)
"""What the policies from elsewhere here are scored on."""


@pytest.fixture(scope="module")
def notebook(tmp_path_factory, trained_db) -> Path:
    """trained_db ('mine' demo seed 0, scored under 'tiny'; 'other' demo-hml) plus 'mine-1', the
    same model with seed 1, tagged 'seeds' with 'mine', and 'mine' scored under 'walk120'."""
    db = tmp_path_factory.mktemp("notebook") / "runs.db"
    shutil.copyfile(trained_db, db)
    invoke("run", "--preset", "demo", *TRAINED_RUN, "--seed", "1", "--name", "mine-1", "--db", db,
           check=True)  # fmt: skip
    for name in ("mine", "mine-1"):
        invoke("tag", name, "seeds", "--db", db, check=True)
    invoke("evaluate", "mine", *WALK, "--db", db, check=True)
    return db


def linear(observation):
    return np.tanh(np.full((8, 28), 0.05) @ observation)


# -- db.runs() ------------------------------------------------------------------------------------


def test_runs_have_utc_datetimes_a_label_and_a_model_id(notebook, cli):
    """Before: created_at … heartbeat_at were float epoch seconds and there was no label (one
    called db.run(i).label per run); model= and study= did not filter."""
    db = antmorph.open(notebook)
    runs = db.runs()
    listed = {r["name"]: r for r in json.loads(cli("runs", "--json", "--db", notebook).stdout)}
    for column in ("created_at", "started_at", "ended_at", "heartbeat_at"):
        assert str(runs[column].dtype) == "datetime64[ns, UTC]", column
        for row in runs.itertuples():
            seconds = listed[row.name][column]
            assert getattr(row, column) == pd.Timestamp(seconds, unit="s", tz="UTC")
    assert (runs["ended_at"] >= runs["started_at"]).all()
    for row in runs.itertuples():
        details = db.run(row.name)
        assert (row.label, row.model_id) == (details.label, details.model_id)
    assert runs.set_index("name").loc["mine", "label"] == "demo*"
    same = runs.groupby("model_id")["name"].apply(sorted).tolist()
    assert ["mine", "mine-1"] in same
    model = runs.set_index("name").loc["mine", "model_id"]
    for ref in ("demo*", model, model[:8]):
        assert db.runs(model=ref)["name"].tolist() == ["mine", "mine-1"], ref
    assert db.runs(model="demo").empty  # the preset's own settings: no run of it here
    with pytest.raises(Exception, match="nope"):
        db.runs(study="nope")


def test_two_models_of_one_preset_are_told_apart_by_label_as_table_1_tells_them(trained_copy, cli):
    """The label is Table 1's (``demo* · 2 gen`` beside ``demo* · 3 gen``), so a groupby on it
    never pools two models; model= takes either that label or the starred preset for both."""
    longer = [*TRAINED_RUN]
    longer[longer.index("--generations") + 1] = "3"
    cli("run", "--preset", "demo", *longer, "--name", "longer", "--db", trained_copy, check=True)
    db = antmorph.open(trained_copy)
    runs = db.runs().set_index("name")
    assert runs.loc["mine", "label"] != runs.loc["longer", "label"]
    assert runs["label"].nunique() == runs["model_id"].nunique() == 3
    report = json.loads(cli("report", "--protocol", "tiny", "--json", "--db", trained_copy).stdout)
    assert runs.loc["mine", "label"] == report["rows"][0]["label"]  # the row 'mine' counts in
    assert set(db.table1("tiny")["label"]) == set(runs["label"])
    assert db.run("longer").label == runs.loc["longer", "label"]
    assert db.runs(model="demo*")["name"].tolist() == ["mine", "longer"]
    assert db.runs(model=runs.loc["longer", "label"])["name"].tolist() == ["longer"]
    curves = db.generations(model="demo*")
    assert curves.groupby("label")["run"].nunique().tolist() == [1, 1]


def test_a_studys_progress_is_numbers_and_its_runs_are_a_filter(tmp_path):
    """Before: db.study() gave progress only as the text '2/2 generations'; db.runs() and
    db.generations() had no study= filter."""
    settings = {"popsize": 4, "episode_steps": 20, "generations": 2, "hidden": (4, 4)}
    with antmorph.open(tmp_path / "study.db", write=True, create=True) as db:
        db.train("demo", name="outside", generations=2, popsize=4, episode_steps=20,
                 merge_at=(), executor="serial")  # fmt: skip
        planned = db.create_study(
            "s", "quick", seeds=[0, 1], models=["abcd"], protocol="one",
            morphologies=["standard"], episodes=1, episode_steps=20, settings=settings,
            figures=False, report_dir=tmp_path / "report",
        )  # fmt: skip
        trains = planned["kind"] == "run"
        assert planned.loc[trains, "generations_done"].tolist() == [0, 0]
        assert planned.loc[trains, "generations_total"].tolist() == [2, 2]
        assert planned.loc[~trains, "generations_done"].isna().all()
        assert str(planned["generations_done"].dtype) == "Int64"
        assert db.runs(study="s").empty
        assert db.studies().loc["s", ["generations_done", "generations_total"]].tolist() == [0, 4]
        tasks = db.run_study("s", executor="serial")
        assert db.studies().loc["s", ["generations_done", "generations_total"]].tolist() == [4, 4]
        for row in tasks[tasks["kind"] == "run"].itertuples():
            assert row.progress == f"{row.generations_done}/{row.generations_total} generations"
        assert tasks["generations_done"].sum() / tasks["generations_total"].sum() == 1.0
        names = db.runs(study="s")["name"].tolist()
        assert names == ["s-abcd-s0", "s-abcd-s1"] and "outside" in db.runs()["name"].tolist()
        curves = db.generations(study="s")
        assert curves["name"].unique().tolist() == names and len(curves) == 4


# -- db.generations(): the long form --------------------------------------------------------------


def test_generations_of_many_runs_in_long_form_give_the_mean_curve_in_one_groupby(notebook):
    """Before: db.generations took one run; a mean curve over seeds was a loop and a concat."""
    db = antmorph.open(notebook)
    long = db.generations(runs=["mine", "mine-1", "other"])
    assert list(long.columns[:5]) == ["run", "name", "label", "model_id", "seed"]
    assert list(long.columns[5:]) == [*db.generations("mine").columns]
    assert long["name"].unique().tolist() == ["mine", "mine-1", "other"]
    assert long["run"].dtype == np.int64 and long["seed"].dtype == np.int64
    for name, curve in long.groupby("name", sort=False):
        alone = db.generations(name)
        pd.testing.assert_frame_equal(
            curve.drop(columns=["run", "name", "label", "model_id", "seed", "fitness"]).reset_index(
                drop=True
            ),
            alone.drop(columns="fitness"),
        )
        assert set(curve["seed"]) == {db.run(name).seed}
    mean = long.groupby(["label", "generation"])["fitness_mean"].mean()
    both = [db.generations(n)["fitness_mean"].to_numpy() for n in ("mine", "mine-1")]
    assert mean.loc["demo*"].tolist() == ((both[0] + both[1]) / 2).tolist()
    pd.testing.assert_frame_equal(db.generations(model="demo*"), db.generations(tag="seeds"))
    assert db.generations(model="demo*")["name"].unique().tolist() == ["mine", "mine-1"]
    assert len(db.generations()) == len(long)  # no selection: every run
    assert db.generations(runs=["mine-1", "mine"])["name"].unique().tolist() == ["mine-1", "mine"]
    assert db.generations(tag="none-such").empty
    with pytest.raises(ValueError, match="either a run"):
        db.generations("mine", tag="seeds")


# -- db.replay() ----------------------------------------------------------------------------------


def test_replay_scores_every_stored_episode_to_the_last_bit(notebook):
    """Before: replaying a stored episode needed episode_seed, by_name and the task by hand."""
    db = antmorph.open(notebook)
    stored = db.evaluations("mine")
    assert set(stored["max_steps"]) == {5, 120}
    for row in stored.itertuples():
        replay = db.replay("mine", body=row.morphology, episode=row.episode, steps=row.max_steps)
        assert replay.score == row.score and replay.stored == row.score and replay.matches
        assert (replay.steps, replay.task, replay.generation) == (row.steps, row.task, 1)
        assert replay.terms["progress"] == row.progress and replay.terms["alive"] == row.alive
        assert replay.distance == row.progress * CONTROL_TIMESTEP
        assert replay.trajectory.shape == (row.steps, 3)
        assert replay.seed == episode_seed(0, by_name(row.morphology), row.episode)
    by_protocol = db.replay("mine", body="FL-0.35", episode=1, protocol="walk120")
    assert by_protocol.max_steps == 120 and by_protocol.matches
    assert db.replay("mine", body="standard", steps=5).max_steps == 5
    with pytest.raises(ValueError, match="steps=5, generation=1; steps=120, generation=1"):
        db.replay("mine", body="standard", episode=0)
    unseen = db.replay("mine", body="BR-0.38", episode=4, steps=30)
    assert unseen.stored is None and not unseen.matches and unseen.max_steps == 30
    assert db.replay("mine", body="BR-0.38", episode=4, steps=30).score == unseen.score


def test_the_replays_seed_and_env_kwargs_replay_it_in_gymnasium(notebook):
    """The documented mapping: gymnasium.make(ENV_ID, **r.env_kwargs), reset(seed=r.seed) and
    policy.reset(r.seed) play the stored episode."""
    import gymnasium

    db = antmorph.open(notebook)
    policy = db.policy("mine")
    for body in ("standard", "FL-0.35"):
        replay = db.replay("mine", body=body, episode=1, protocol="walk120")
        env = gymnasium.make(antmorph.ENV_ID, **replay.env_kwargs)
        observation, info = env.reset(seed=replay.seed)
        assert info["episode_seed"] == replay.seed
        policy.reset(replay.seed)
        totals, steps = np.zeros(5), 0
        while True:
            observation, _, terminated, truncated, info = env.step(policy.act(observation))
            totals += info["terms"]
            steps += 1
            if terminated or truncated:
                break
        score = totals.sum() if replay.task == "walk" else totals[1]
        assert (score, steps) == (replay.stored, replay.steps)


def test_a_replay_refuses_in_one_line_what_it_cannot_play(notebook):
    db = antmorph.open(notebook)
    before = digest(notebook)
    for kwargs, fragment in (
        ({"body": "FL-9"}, "FL-9"),
        ({"episode": -1}, "episode must be"),
        ({"steps": 0}, "steps must be"),
        ({"protocol": "walk120", "steps": 5}, "plays 120 steps"),
        ({"policy": linear, "steps": 5}, "policy= is for"),
        ({"generation": 7, "steps": 5}, "kept no checkpoint of generation 7"),
    ):
        with pytest.raises(ValueError, match=fragment):
            db.replay("mine", **kwargs)
    assert digest(notebook) == before


@pytest.mark.render
def test_a_replay_films_its_episode(notebook):
    replay = antmorph.open(notebook).replay("mine", body="FL-0.35", episode=0, steps=5)
    frames = replay.frames(every=2, size=(64, 48))
    assert frames.shape == (3, 48, 64, 3) and frames.dtype == np.uint8  # steps 0, 2, 4
    assert frames.std() > 0  # a picture, not a blank


def test_a_policy_from_elsewhere_replays_its_stored_episodes(tmp_path):
    db_path = tmp_path / "ext.db"
    antmorph.evaluate_policy(linear, PLAIN, db=db_path, name="linear", seed=3)
    antmorph.evaluate_policy("baseline:random", PLAIN, db=db_path)
    db = antmorph.open(db_path)
    for name, policy in (("linear-s3", linear), ("random-s0", None)):
        for row in db.evaluations(name).itertuples():
            replay = db.replay(name, body=row.morphology, episode=row.episode, policy=policy)
            assert replay.matches and replay.score == row.score and replay.generation == 0
    assert db.replay("linear-s3", policy=linear).seed == episode_seed(3, standard(), 0)
    with pytest.raises(ValueError, match="pass it as policy="):
        db.replay("linear-s3")


def test_a_policy_file_replays_only_as_the_policy_it_is(notebook, tmp_path):
    path = tmp_path / "mine.npz"
    antmorph.open(notebook).policy("mine", steps=60).save(path)
    db_path = tmp_path / "ext.db"
    antmorph.evaluate_policy(path, PLAIN, db=db_path, name="file")
    db = antmorph.open(db_path)
    assert db.replay("file-s0", body="FL-0.35", episode=1, policy=path).matches
    other = tmp_path / "other.npz"
    antmorph.open(notebook).policy("other").save(other)
    with pytest.raises(ValueError, match="holds the scores of policy sha256:"):
        db.replay("file-s0", policy=other)


# -- the SB3-style quick check ------------------------------------------------------------------


def test_the_quick_check_is_sb3s_mean_and_std_of_a_protocols_episodes(tmp_path, monkeypatch):
    """Before: evaluate_policy took no n_episodes= (TypeError) and returned an ExternalScore."""
    monkeypatch.chdir(tmp_path)
    mean, std = antmorph.evaluate_policy(linear, n_episodes=3, steps=60)
    one = EvaluationProtocol("one", (standard(),), 3, 60)
    episodes = antmorph.evaluate_policy(linear, one, name="linear").result.episodes
    scores = [e.score for e in episodes]
    assert (mean, std) == (float(np.mean(scores)), float(np.std(scores)))
    assert mean == antmorph.evaluate_policy(linear, one, name="linear").original
    got, lengths = antmorph.evaluate_policy(
        linear, n_episodes=3, steps=60, return_episode_scores=True
    )
    assert got == scores and lengths == [e.steps for e in episodes]
    novel, _ = antmorph.evaluate_policy(linear, n_episodes=2, body="FL-0.35", steps=60, seed=4)
    far = EvaluationProtocol("far", (by_name("FL-0.35"),), 2, 60)
    assert novel == antmorph.evaluate_policy(linear, far, name="l", seed=4).novel
    assert list(tmp_path.iterdir()) == []  # nothing stored, no file made
    for kwargs, fragment in (
        ({"n_episodes": 2, "db": tmp_path / "x.db"}, "stores nothing"),
        ({"n_episodes": 2, "protocol": "quick"}, "stores nothing"),
        ({"n_episodes": 0}, "n_episodes must be"),
        ({"steps": 60}, "go with n_episodes"),
    ):
        with pytest.raises(ValueError, match=fragment):
            antmorph.evaluate_policy(linear, **kwargs)
    assert list(tmp_path.iterdir()) == []


# -- one reset(seed) ------------------------------------------------------------------------------


class Seeds:
    """A policy of the current form: ``reset(seed)``, noting every seed it is handed."""

    def __init__(self) -> None:
        self.seeds: list = []

    def reset(self, seed) -> None:
        self.seeds.append(seed)

    def act(self, observation):
        return np.zeros(8)


class LegacyRandom:
    """antmorph 0.7's random baseline, word for word: ``reset(rng)`` kept the network stream."""

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def act(self, observation):
        return self._rng.uniform(-1.0, 1.0, 8)


def test_every_policy_is_reset_with_the_episode_seed_the_environment_takes():
    """Before: a policy from elsewhere got reset(rng), a Generator, where TrainedPolicy took
    reset(seed) with the seed of env.reset(seed=...)."""
    policy = Seeds()
    antmorph.evaluate_policy(policy, PLAIN, name="seeds", seed=2)
    wanted = [episode_seed(2, body, e) for body in PLAIN.bodies for e in range(PLAIN.episodes)]
    assert policy.seeds == wanted and all(type(s) is int for s in policy.seeds)


def test_a_reset_of_the_old_form_is_still_handed_the_stream_and_scores_as_before(tmp_path):
    """Stored scores stay what they were: the 0.7 baseline's reset(rng) form gets the stream
    (with a DeprecationWarning) and scores bit for bit what the built-in random baseline, now
    reset(seed), scores."""
    with pytest.warns(DeprecationWarning, match=r"reset\(rng\) is deprecated"):
        old = antmorph.evaluate_policy(LegacyRandom(), PLAIN, name="legacy")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the built-in one is of the current form
        new = antmorph.evaluate_policy("baseline:random", PLAIN)
    assert [e.score for e in old.result.episodes] == [e.score for e in new.result.episodes]
    assert old.original == new.original and old.novel == new.novel


def test_a_trained_policy_takes_the_seed_and_the_old_generator_with_a_warning(notebook):
    policy = antmorph.open(notebook).policy("mine")
    observation = np.linspace(-1, 1, 28)
    policy.reset(11)
    by_seed = [policy.act(observation) for _ in range(3)]
    with pytest.warns(DeprecationWarning, match="pass the episode seed"):
        policy.reset(episode_streams(11)[1])
    assert all(np.array_equal(a, policy.act(observation)) for a in by_seed)
    for wrong in (1.5, "3", True):
        with pytest.raises(TypeError, match="episode seed"):
            policy.reset(wrong)
