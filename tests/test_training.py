"""Training protocols: each rule of ``hml`` on constructed episodes; ``antbullet`` as before.

The rules are tested on a scripted loop (progress and falls chosen step by step, so every
outcome is known) and on the real ant; runs under ``hml`` are tested for the reproducibility
guarantees of the default: any executor, resume, branch.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from antmorph.env import REWARD_TERMS
from antmorph.evolution import loop as training_loop
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import Episode, EpisodeProblem
from antmorph.evolution.es import ESState
from antmorph.evolution.loop import RunInterruptedError
from antmorph.evolution.presets import PRESETS, get_preset
from antmorph.evolution.protocols import ANTBULLET, HML, PROTOCOLS, TrainingProtocol, get_protocol
from antmorph.exec import PoolExecutor, SerialExecutor
from antmorph.policies import PolicySpec
from antmorph.store import RunStore

pytestmark = pytest.mark.xdist_group("test_training")  # `hml_reference`, built once

REFERENCE = Path(__file__).parent / "data" / "antbullet_reference.json"
"""Fingerprints of tiny runs: those on port version 1 recorded with the code before training
protocols (and port versions) existed, those on port version 2 with antmorph 0.3.0, which
introduced it. Old runs must replay on their own port exactly as they were trained."""

_DEMO_MERGE = get_preset("demo").replace(generations=3, popsize=8, episode_steps=40, merge_at=(2,))
_SMALL_STATIC_NOISY = RunConfig.of(
    "static", hidden=(32, 16), input_noise=0.05, generations=2, popsize=8, episode_steps=250
)
REFERENCE_RUNS = {
    # a Hebbian run with a merge; some of its 40-step episodes end with a fall
    "demo-merge": (_DEMO_MERGE.replace(port_version=1), 0),
    # a static run with input noise, long enough that about half its episodes end with a fall
    "small-static-noisy": (_SMALL_STATIC_NOISY.replace(port_version=1), 3),
    # the same on port version 2 (Bullet's link inertias)
    "demo-merge-port-2": (_DEMO_MERGE.replace(port_version=2), 0),
    "small-static-noisy-port-2": (_SMALL_STATIC_NOISY.replace(port_version=2), 3),
}


def _sha(values: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(values, dtype="<f8").tobytes()).hexdigest()


def reference_fingerprint(config: RunConfig, seed: int, db: Path) -> dict:
    """Every fitness, the steps per generation, the merged rule tables and the final ES mean."""
    with RunStore(db) as store:
        run_id = training_loop.start(store, config, seed, SerialExecutor(), name="reference")
        curves = store.generations(run_id)
        return {
            "fitness": curves.fitness.tolist(),
            "env_steps": curves.env_steps.tolist(),
            "merged_rules": [_sha(event.rule_table_after) for event in store.merge_events(run_id)],
            "final_mean": _sha(ESState.from_bytes(store.latest_checkpoint(run_id).state).mean),
        }


@pytest.mark.slow
def test_antbullet_runs_are_those_recorded_on_their_port_version(tmp_path):
    expected = json.loads(REFERENCE.read_text())
    for name, (config, seed) in REFERENCE_RUNS.items():
        assert reference_fingerprint(config, seed, tmp_path / f"{name}.db") == expected[name], name


# -- the rules, on a scripted loop -------------------------------------------------------------


class ScriptedLoop:
    """Stands in for ``FastLoop``: step k (1-based) has progress ``progress[k-1]`` and a fallen
    ant iff ``fallen[k-1]``; every observation is filled with its step number."""

    def __init__(self, progress, fallen=None, max_steps: int = 1000) -> None:
        self.progress = np.asarray(progress, float)
        self.fallen = np.zeros(self.progress.size, bool) if fallen is None else np.asarray(fallen)
        self.max_steps = max_steps
        self.steps = 0
        self.actions: list[np.ndarray] = []

    def reset(self, random=None) -> np.ndarray:
        self.steps, self.actions = 0, []
        return np.zeros(28)

    def step(self, action):
        self.actions.append(np.array(action))
        fallen = bool(self.fallen[self.steps])
        terms = np.array([-1.0 if fallen else 1.0, self.progress[self.steps], -0.5, -0.25, 0.0])
        self.steps += 1
        return np.full(28, float(self.steps)), terms, fallen or self.steps >= self.max_steps


class RecordingPolicy:
    """Acts with all ones and records the step number of each observation it acts on."""

    def set_params(self, params) -> None:
        pass

    def reset(self, rng, training: bool) -> None:
        self.seen: list[int] = []
        self.learned = 0

    def act(self, observation: np.ndarray) -> np.ndarray:
        self.seen.append(int(observation[0]))
        return np.ones(8)

    def learn(self, reward: float) -> None:
        self.learned += 1


def scripted(protocol: TrainingProtocol, loop: ScriptedLoop, task: str | None = None) -> Episode:
    episode = Episode(
        PolicySpec.static(hidden=(4,)),
        task=task or protocol.task,
        max_steps=loop.max_steps,
        protocol=protocol,
    )
    episode.loop, episode.policy = loop, RecordingPolicy()
    return episode


def rules(**rules) -> TrainingProtocol:
    return TrainingProtocol("test", **{"task": "distance", **rules})


def test_burn_in_steps_are_still_unscored_and_unlearned_and_count_towards_the_limit():
    loop = ScriptedLoop(progress=np.arange(1.0, 11.0), max_steps=10)
    episode = scripted(rules(burn_in_steps=3), loop)
    outcome = episode.run(np.zeros(0), seed=0)
    assert outcome.steps == 10
    assert outcome.fitness == sum(range(4, 11))  # steps 4 … 10: the burn-in earns nothing
    assert outcome.terms[0] == 7.0  # alive, summed over the 7 policy steps only
    assert [a.tolist() for a in loop.actions] == [[0.0] * 8] * 3 + [[1.0] * 8] * 7
    assert episode.policy.seen == [0, 4, 5, 6, 7, 8, 9]  # HML: first action on the reset state
    assert episode.policy.learned == 6  # the step that ends the episode learns nothing


def test_learning_during_burn_in_sees_every_burn_in_observation():
    loop = ScriptedLoop(progress=np.arange(1.0, 11.0), max_steps=10)
    episode = scripted(rules(burn_in_steps=3, learn_during_burn_in=True), loop)
    outcome = episode.run(np.zeros(0), seed=0)
    assert outcome.fitness == sum(range(4, 11))
    assert loop.actions[0].tolist() == [0.0] * 8  # it acts, but the ant is held still
    assert episode.policy.seen == list(range(10))
    assert episode.policy.learned == 9


def test_a_fall_in_the_grace_period_does_not_end_the_episode():
    fallen = np.arange(1, 21) >= 5  # falls on step 5 and stays down
    default = scripted(ANTBULLET, ScriptedLoop(np.ones(20), fallen, max_steps=20))
    assert default.run(np.zeros(0), seed=0).steps == 5
    graced = scripted(rules(fall_grace_steps=8), ScriptedLoop(np.ones(20), fallen, max_steps=20))
    assert graced.run(np.zeros(0), seed=0).steps == 9  # step 9 is the first one checked
    counted = scripted(
        rules(burn_in_steps=2, fall_grace_steps=8), ScriptedLoop(np.ones(20), fallen, max_steps=20)
    )
    assert counted.run(np.zeros(0), seed=0).steps == 2 + 9  # grace counts policy steps


def test_the_time_limit_ends_the_episode_even_in_the_grace_period():
    episode = scripted(rules(fall_grace_steps=8), ScriptedLoop(np.ones(6), max_steps=6))
    assert episode.run(np.zeros(0), seed=0).steps == 6


def test_early_stop_after_more_than_n_steps_of_negative_progress_once_checked():
    progress = -np.ones(20)  # backwards from the first step
    stop = rules(fall_grace_steps=4, negative_progress_limit=3)
    assert scripted(stop, ScriptedLoop(progress)).run(np.zeros(0), 0).steps == 4 + 4
    progress[6] = 0.5  # step 7 goes forwards: the count starts again
    outcome = scripted(stop, ScriptedLoop(progress)).run(np.zeros(0), 0)
    assert outcome.steps == 11  # negative at 5, 6 | 8, 9, 10, 11: the 4th in a row stops it
    assert outcome.fitness == -10 + 0.5
    progress[:] = 0.0  # zero progress is not negative
    assert scripted(stop, ScriptedLoop(progress, max_steps=20)).run(np.zeros(0), 0).steps == 20


def test_the_fitness_sums_the_protocols_terms():
    loop = ScriptedLoop(np.full(5, 2.0), max_steps=5)
    assert scripted(rules(task="distance"), loop).run(np.zeros(0), 0).fitness == 10.0
    assert scripted(rules(task="walk"), loop).run(np.zeros(0), 0).fitness == 5 * (1 + 2 - 0.75)


def test_hml_is_the_episode_of_hebbian_meta_learning():
    """fitness_functions.py @ ec65143: lines 131-135, 174-175, 186-190, 199 (docs/training.md)."""
    assert HML.task == "distance" and REWARD_TERMS[1] == "progress"
    assert (HML.burn_in_steps, HML.learn_during_burn_in) == (40, False)
    assert (HML.fall_grace_steps, HML.negative_progress_limit) == (201, 30)
    assert TrainingProtocol("antbullet", "walk", description=ANTBULLET.description) == ANTBULLET
    assert get_protocol("hml") is HML and set(PROTOCOLS) == {"antbullet", "hml"}
    with pytest.raises(ValueError, match="unknown training protocol"):
        get_protocol("nope")


# -- on the real ant ---------------------------------------------------------------------------


def test_a_still_network_after_burn_in_is_the_still_episode_minus_its_first_steps():
    """A static network with zero weights acts 0: with burn-in, the same physics, later scored.

    Still, the ant falls flat within 20 steps (as in pybullet): the grace period keeps it going.
    """
    spec = PolicySpec.static(hidden=(32, 16))
    progress: list[float] = []
    plain = Episode(spec, task="distance", max_steps=120, protocol=rules(fall_grace_steps=120))
    plain.run(np.zeros(spec.num_params), 7, on_step=lambda loop, t: progress.append(t[1]))
    assert len(progress) == 120
    burnt = Episode(
        spec, task="distance", max_steps=120, protocol=rules(burn_in_steps=40, fall_grace_steps=120)
    )
    outcome = burnt.run(np.zeros(spec.num_params), 7)
    assert outcome.steps == 120
    assert outcome.fitness == pytest.approx(progress[-1] - progress[39], rel=1e-9, abs=1e-9)


def test_hebbian_weights_stay_put_during_burn_in():
    spec = PolicySpec.hebbian_random_rules(20, seed=2)
    params = np.random.default_rng(2).normal(0.0, 0.1, spec.num_params)
    episode = Episode(spec, task="distance", max_steps=60, protocol=HML)
    weights: list[np.ndarray] = []
    episode.run(params, 3, on_step=lambda loop, t: weights.append(episode.policy.weights.copy()))
    assert all(np.array_equal(w, weights[0]) for w in weights[:40])
    assert not np.array_equal(weights[41], weights[0])


def test_episode_length_must_leave_room_after_burn_in():
    with pytest.raises(ValueError, match="burn-in"):
        Episode(PolicySpec.static(), max_steps=40, protocol=HML)
    with pytest.raises(ValueError, match="burn-in"):
        RunConfig("static", episode_steps=40, training_protocol="hml")
    with pytest.raises(ValueError, match="unknown training protocol"):
        RunConfig("static", training_protocol="walkabout")


# -- the configuration ---------------------------------------------------------------------------


def test_the_protocol_is_a_stored_setting_that_old_configs_lack():
    config = get_preset("demo-hml")
    assert config.training_protocol == "hml"
    assert config == get_preset("demo").replace(training_protocol="hml")
    assert RunConfig.from_dict(config.to_dict()) == config
    old = get_preset("demo").to_dict()
    del old["training_protocol"]  # stored before protocols existed
    assert RunConfig.from_dict(old).training_protocol == "antbullet"
    assert {f"{name}-hml" for name in PRESETS if not name.endswith("-hml")} <= set(PRESETS)


def test_the_problem_of_a_protocol_and_its_cache_key():
    spec = PolicySpec.static()
    problem = EpisodeProblem.of_protocol(HML, spec, Episode(spec).morphology, 500)
    assert (problem.task, problem.protocol) == ("distance", HML)
    assert problem.key != EpisodeProblem(spec, max_steps=500, task="distance").key


# -- runs under hml: the reproducibility guarantees of the default --------------------------------

HML_RUN = get_preset("demo-hml").replace(
    generations=5, popsize=8, episode_steps=340, merge_at=(2, 4)
)
"""340 steps: burn-in, the grace period and 99 checked steps (enough for some early stops);
two merges to branch from."""


def fingerprint(store: RunStore, run_id: int) -> dict:
    curves = store.generations(run_id)
    return {
        "fitness": curves.fitness.tolist(),
        "env_steps": curves.env_steps.tolist(),
        "final_mean": _sha(ESState.from_bytes(store.latest_checkpoint(run_id).state).mean),
    }


@pytest.fixture(scope="module")
def hml_reference(tmp_path_factory):
    db = tmp_path_factory.mktemp("hml") / "runs.db"
    with RunStore(db) as store:
        run_id = training_loop.start(store, HML_RUN, 5, SerialExecutor(), name="straight")
        yield store, run_id, fingerprint(store, run_id)


def test_hml_runs_score_progress_and_stop_early(hml_reference):
    store, run_id, reference = hml_reference
    assert store.get_run(run_id).config["training_protocol"] == "hml"
    steps = np.array(reference["env_steps"])
    assert np.all(steps <= 8 * 340) and np.any(steps < 8 * 340)  # some stopped early
    assert np.all(np.array(reference["fitness"]) < 150)  # progress only: alive alone gives ~300


@pytest.mark.slow
def test_hml_runs_do_not_depend_on_the_executor(hml_reference, tmp_path):
    with RunStore(tmp_path / "runs.db") as store, PoolExecutor(workers=2) as pool:
        run_id = training_loop.start(store, HML_RUN, 5, pool, name="pool")
        assert fingerprint(store, run_id) == hml_reference[2]


def test_an_interrupted_hml_run_resumes_bit_identically(hml_reference, tmp_path):
    def interrupt_after_generation_2(report):
        if report.generation == 2:
            raise KeyboardInterrupt

    with RunStore(tmp_path / "runs.db") as store:
        with pytest.raises(RunInterruptedError):
            training_loop.start(
                store,
                HML_RUN,
                5,
                SerialExecutor(),
                name="stopped",
                listener=interrupt_after_generation_2,
            )
        training_loop.resume(store, "stopped", SerialExecutor())
        assert fingerprint(store, 1) == hml_reference[2]


def test_an_hml_branch_keeps_the_protocol_and_replays_the_parent(hml_reference):
    """Until the parent's next merge; with that merge too it would be the parent itself,
    refused (:func:`~antmorph.evolution.loop.repeats_parent`)."""
    store, run_id, reference = hml_reference
    first_merge = store.merge_events(run_id)[0]
    with pytest.raises(ValueError, match="repeats its parent"):
        training_loop.branch(store, first_merge.id, SerialExecutor(), merge_at=(4,))
    child = training_loop.branch(store, first_merge.id, SerialExecutor())
    assert store.get_run(child).config["training_protocol"] == "hml"
    assert fingerprint(store, child)["fitness"][:2] == reference["fitness"][2:4]
