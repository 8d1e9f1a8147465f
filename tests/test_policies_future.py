"""The two model kinds from the paper's future directions (issue 21, docs/models.md):
reward-modulated ABCD rules and a recurrent first hidden layer. Each against steps computed by
hand on a tiny network, with what the episode hands it, merged with K-Means, and through the
CLI: run, branch, evaluate, verify and its own row in the report."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest

import antmorph
from antmorph.env.morphology import by_name
from antmorph.evolution.config import RunConfig
from antmorph.evolution.episode import Episode
from antmorph.evolution.external import PLACEHOLDER_SPEC, ExternalNetwork
from antmorph.evolution.presets import PRESETS, parameter_counts
from antmorph.evolution.protocols import TrainingProtocol
from antmorph.evolution.trained import TrainedPolicy, load_policy
from antmorph.policies import DeltaRecorder, Layout, PolicySpec, build_policy
from antmorph.policies.kinds import kind_names, rule_kind
from antmorph.store import RunStore

RTOL = 1e-12
"""As tests/test_policies.py: the kernels' operation order, up to 1 ulp of tanh."""


def tiny(kind: str, hidden: tuple[int, ...] = (2,)) -> PolicySpec:
    """A 3-2-2 network (3 observations, 2 hidden units, 2 actions), one rule per connection."""
    n = rule_kind(kind).layout(3, hidden, 2).n_connections
    return PolicySpec(kind, hidden, n, np.arange(n), obs_dim=3, act_dim=2)


def started(spec: PolicySpec, table: np.ndarray, seed: int = 1):
    policy = build_policy(spec)
    policy.set_params(table)
    policy.reset(np.random.default_rng(seed), training=False)
    return policy


def abcd(table: np.ndarray, pre: np.ndarray, post: np.ndarray) -> np.ndarray:
    """η·(A·pre·post + B·pre + C·post + D), one rule per connection."""
    A, B, C, D, eta = table.T
    return eta * (A * pre * post + B * pre + C * post + D)


OBSERVATIONS = np.array([[0.5, -1.0, 2.0], [1.5, 0.25, -0.75], [-0.3, 0.8, 0.1]])


# -- reward-modulated rules ----------------------------------------------------------------------


def test_a_modulated_step_is_the_rule_scaled_by_the_reward_minus_its_running_mean():
    spec = tiny("modulated")
    table = np.random.default_rng(0).normal(0, 0.5, (spec.n_rules, 5))
    policy = started(spec, table)
    weights = policy.weights.copy()
    # r̄ starts at 0 and follows r̄ += 0.1·m: m = 1.5; 0.25 − 0.15 = 0.1; 0.4 − 0.16 = 0.24
    for obs, reward, m in zip(OBSERVATIONS, [1.5, 0.25, 0.4], [1.5, 0.1, 0.24]):
        W1, W2 = weights[:6].reshape(3, 2), weights[6:].reshape(2, 2)
        hidden = np.tanh(obs @ W1)
        action = np.tanh(hidden @ W2)
        np.testing.assert_allclose(policy.act(obs), action, rtol=RTOL)
        pre = np.concatenate([np.repeat(obs, 2), np.repeat(hidden, 2)])  # pre-major
        post = np.concatenate([np.tile(hidden, 3), np.tile(action, 2)])
        policy.learn(reward)
        assert policy.modulation == pytest.approx(m, abs=1e-15)
        weights = weights + m * abcd(table, pre, post)
        np.testing.assert_allclose(policy.weights, weights, rtol=RTOL, atol=1e-15)
    assert policy.baseline == pytest.approx(0.16 + 0.1 * 0.24)


def test_zero_modulation_changes_no_weight_and_unit_modulation_is_abcd_exactly():
    spec = tiny("modulated")
    table = np.random.default_rng(2).normal(0, 0.5, (spec.n_rules, 5))
    policy = started(spec, table)
    before = policy.weights.copy()
    policy.act(OBSERVATIONS[0])
    policy.learn(0.0)  # r = r̄ = 0
    np.testing.assert_array_equal(policy.weights, before)
    policy.act(OBSERVATIONS[1])
    policy.learn(2.0)  # m = 2, r̄ = 0.2
    changed = policy.weights.copy()
    assert not np.array_equal(changed, before)
    policy.act(OBSERVATIONS[2])
    policy.learn(0.2)  # r = r̄ again
    assert policy.modulation == 0.0
    np.testing.assert_array_equal(policy.weights, changed)

    hebbian = PolicySpec("hebbian", (2,), spec.n_rules, spec.assignment, obs_dim=3, act_dim=2)
    plain, modulated = started(hebbian, table), started(spec, table)
    for policy in (plain, modulated):
        policy.act(OBSERVATIONS[0])
    plain.learn()
    modulated.learn(1.0)  # m = 1 − 0: the ABCD update bit for bit
    np.testing.assert_array_equal(modulated.weights, plain.weights)


def test_the_baseline_starts_again_at_zero_each_episode():
    spec = tiny("modulated")
    table = np.random.default_rng(3).normal(0, 0.5, (spec.n_rules, 5))
    policy = started(spec, table)
    policy.act(OBSERVATIONS[0])
    policy.learn(3.0)
    policy.reset(np.random.default_rng(1), training=False)
    assert policy.baseline == 0.0 and policy.modulation == 0.0
    policy.act(OBSERVATIONS[0])
    policy.learn(0.5)
    assert policy.modulation == 0.5


# -- a recurrent first hidden layer --------------------------------------------------------------


def test_the_recurrent_layout_puts_w_rec_and_the_previous_activation_last():
    layout = Layout.of(3, (2, 4), 2, recurrent=True)
    assert layout.shapes == ((3, 2), (2, 4), (4, 2), (2, 2))
    assert layout.n_connections == 6 + 8 + 8 + 4 and layout.recurrent_layer == 3
    assert layout.unit_offsets == (0, 3, 5, 9, 11, 13)  # obs, h1, h2, action, h1 at t − 1
    assert layout.connection(3, 1, 0) == 22 + 2
    pre, post = layout.endpoints(np.array([0, 7, 22, 24, 25]))  # 22 …: h_{t−1} → h_t
    assert pre.tolist() == [0, 3, 11, 12, 12] and post.tolist() == [3, 6, 3, 3, 4]
    plain = Layout.of(3, (2, 4), 2)
    assert layout.weight_offsets[:-1] == plain.weight_offsets  # feed-forward indices as plain
    with pytest.raises(ValueError, match="needs a hidden layer"):
        Layout.of(3, (), 2, recurrent=True)


def test_the_recurrent_state_is_zero_after_reset_and_carried_from_step_to_step():
    spec = tiny("recurrent")
    table = np.zeros((spec.n_rules, 5))  # rules that change nothing: the weights stay put
    policy = started(spec, table)
    assert not policy.previous_hidden.any() and not np.concatenate(policy.activations).any()
    weights = policy.weights.copy()
    W_in, W_out, W_rec = weights[:6].reshape(3, 2), weights[6:10].reshape(2, 2), weights[10:]
    W_rec = W_rec.reshape(2, 2)
    h1 = np.tanh(OBSERVATIONS[0] @ W_in)  # h_0 = 0
    np.testing.assert_allclose(policy.act(OBSERVATIONS[0]), np.tanh(h1 @ W_out), rtol=RTOL)
    np.testing.assert_allclose(policy.activations[1], h1, rtol=RTOL)
    policy.learn()
    h2 = np.tanh(OBSERVATIONS[1] @ W_in + h1 @ W_rec)
    policy.act(OBSERVATIONS[1])
    np.testing.assert_allclose(policy.previous_hidden, h1, rtol=RTOL)
    np.testing.assert_allclose(policy.activations[1], h2, rtol=RTOL)
    np.testing.assert_allclose(policy.activations[2], np.tanh(h2 @ W_out), rtol=RTOL)
    assert np.abs(h2 - np.tanh(OBSERVATIONS[1] @ W_in)).min() > 1e-4  # it depends on h1
    np.testing.assert_array_equal(policy.weights, weights)

    policy.reset(np.random.default_rng(1), training=False)  # a new episode forgets h
    assert not policy.previous_hidden.any()
    first = policy.act(OBSERVATIONS[1]).copy()
    np.testing.assert_allclose(first, np.tanh(np.tanh(OBSERVATIONS[1] @ W_in) @ W_out), rtol=RTOL)


def test_every_recurrent_weight_follows_its_rule_with_its_own_pre_and_post_activity():
    spec = tiny("recurrent")
    table = np.random.default_rng(4).normal(0, 0.5, (spec.n_rules, 5))
    policy = started(spec, table)
    weights, previous = policy.weights.copy(), np.zeros(2)
    for obs in OBSERVATIONS:
        W_in, W_out = weights[:6].reshape(3, 2), weights[6:10].reshape(2, 2)
        hidden = np.tanh(obs @ W_in + previous @ weights[10:].reshape(2, 2))
        action = np.tanh(hidden @ W_out)
        np.testing.assert_allclose(policy.act(obs), action, rtol=RTOL)
        pre = np.concatenate([np.repeat(obs, 2), np.repeat(hidden, 2), np.repeat(previous, 2)])
        post = np.concatenate([np.tile(hidden, 3), np.tile(action, 2), np.tile(hidden, 2)])
        policy.learn()
        weights = weights + abcd(table, pre, post)
        np.testing.assert_allclose(policy.weights, weights, rtol=RTOL, atol=1e-15)
        previous = hidden


@pytest.mark.parametrize("kind", ["modulated", "recurrent"])
def test_the_recorder_sees_each_kinds_applied_updates(kind):
    spec = tiny(kind, hidden=(3, 2))
    table = np.random.default_rng(5).normal(0, 0.5, (spec.n_rules, 5))
    policy = started(spec, table)
    recorder = DeltaRecorder(spec, rules=np.arange(spec.n_rules), max_steps=3)
    policy.recorder = recorder
    applied = []
    for obs, reward in zip(OBSERVATIONS, [1.0, -0.5, 0.7]):
        before = policy.weights.copy()
        policy.act(obs)
        policy.learn(reward)
        applied.append(policy.weights - before)
    recorded = np.array(
        [[recorder.deltas(rule)[step, 0] for rule in recorder.rules] for step in range(3)]
    )
    np.testing.assert_allclose(recorded, np.array(applied), rtol=1e-9, atol=1e-15)


def test_each_policy_says_whether_it_learns_from_reward_as_its_spec_does():
    for kind in kind_names():
        spec = tiny(kind) if rule_kind(kind).has_rules else PolicySpec.static((2,))
        assert build_policy(spec).takes_reward is spec.takes_reward is (kind == "modulated")


# -- what the episode hands the network ----------------------------------------------------------

SMALL = (8, 4)


def spied(episode: Episode) -> list[tuple]:
    """The arguments of every ``learn`` call of the episode's network."""
    calls, learn = [], episode.policy.learn

    def recording(*args):
        calls.append(args)
        learn(*args)

    episode.policy.learn = recording
    return calls


@pytest.mark.parametrize("task", ["walk", "distance"])
def test_the_modulated_network_learns_from_each_steps_walk_reward_and_only_it(task):
    spec = PolicySpec.modulated(SMALL)
    params = np.random.default_rng(6).normal(0, 0.1, spec.num_params)
    episode = Episode(spec, task=task, max_steps=40)
    calls, rewards = spied(episode), []
    outcome = episode.run(
        params,
        seed=3,
        training=False,
        on_step=lambda loop, _: rewards.append(loop.task.terms.sum()),
    )
    assert len(rewards) == outcome.steps > 10 and len(calls) == outcome.steps - 1  # not the last
    assert calls == [(float(r),) for r in rewards[:-1]]  # every term, whatever the task scores
    hebbian = Episode(PolicySpec.hebbian_per_connection(SMALL), task=task, max_steps=40)
    plain, rewards = spied(hebbian), []
    outcome = hebbian.run(
        params, 3, False, on_step=lambda loop, _: rewards.append(loop.task.terms.sum())
    )
    # every network is handed the reward; ABCD ignores it: its weights are learn()'s
    assert plain == [(float(r),) for r in rewards[: outcome.steps - 1]]
    again = build_policy(hebbian.policy_spec)
    again.set_params(params)
    again.reset(np.random.default_rng(0), training=False)
    hebbian.policy.reset(np.random.default_rng(0), training=False)
    for obs, reward in zip(np.random.default_rng(1).normal(0, 1, (5, 28)), rewards):
        again.act(obs)
        hebbian.policy.act(obs)
        again.learn()
        hebbian.policy.learn(float(reward))
    assert np.array_equal(again.weights, hebbian.policy.weights)


def test_a_protocol_that_learns_during_burn_in_hands_over_the_burn_in_rewards_too():
    protocol = TrainingProtocol("test", task="walk", burn_in_steps=5, learn_during_burn_in=True)
    spec = PolicySpec.modulated(SMALL)
    episode = Episode(spec, task="walk", max_steps=15, protocol=protocol)
    calls, rewards = spied(episode), []
    params = np.random.default_rng(8).normal(0, 0.1, spec.num_params)
    episode.run(params, 4, False, on_step=lambda loop, _: rewards.append(loop.task.terms.sum()))
    assert len(rewards) == 15 and calls == [(float(r),) for r in rewards[:-1]]


def test_a_trained_modulated_policy_plays_its_episode_through_gymnasium_and_as_external():
    spec = PolicySpec.modulated(SMALL)
    params = np.random.default_rng(7).normal(0, 0.3, spec.num_params)
    outcome = Episode(spec, by_name("standard"), "walk", max_steps=60).run(params, 5, False)

    trained = TrainedPolicy(spec, params)
    env = gymnasium.make(antmorph.ENV_ID, max_episode_steps=60)
    trained.reset(5)
    observation, _ = env.reset(seed=5)
    totals, reward = np.zeros(5), None
    while True:
        observation, reward, terminated, truncated, info = env.step(
            trained.act(observation, reward)
        )
        totals += info["terms"]
        if terminated or truncated:
            break
    assert tuple(float(t) for t in totals) == outcome.terms

    external = Episode(PLACEHOLDER_SPEC, max_steps=60)
    external.policy = ExternalNetwork(trained)
    external.policy.begin(5)  # the episode's seed, which its reset(seed) is handed
    assert external.run(np.zeros(0), 5, training=False) == outcome

    trained.reset(5)
    trained.act(observation)
    with pytest.raises(ValueError, match="learns from each step's reward"):
        trained.act(observation)


@pytest.mark.parametrize("kind", ["modulated", "recurrent"])
def test_a_policy_file_of_either_kind_loads_as_the_same_network(tmp_path, kind):
    spec = getattr(PolicySpec, kind)(SMALL, 20, 9)
    policy = TrainedPolicy(spec, np.random.default_rng(9).normal(0, 0.1, spec.num_params))
    policy.save(tmp_path / "policy.npz")
    loaded = load_policy(tmp_path / "policy.npz")
    assert loaded.spec == spec and loaded.content_hash == policy.content_hash
    assert loaded.takes_reward is (kind == "modulated")


# -- configs, presets and runs -------------------------------------------------------------------


def test_the_configs_count_the_recurrent_connections_and_draw_assignments_from_the_seed():
    config = RunConfig("recurrent", hidden=(4, 4))
    assert config.policy_spec(0).n_connections == 28 * 4 + 16 + 32 + 16
    RunConfig("recurrent", hidden=(4, 4), n_rules=176)
    with pytest.raises(ValueError, match=r"n_rules must be 1 … 176"):
        RunConfig("recurrent", hidden=(4, 4), n_rules=177)
    with pytest.raises(ValueError, match="a recurrent network needs a hidden layer"):
        RunConfig("recurrent", hidden=())
    a, b = (RunConfig("modulated", hidden=(4, 4), n_rules=9).policy_spec(s) for s in (1, 2))
    assert (
        a.kind == "modulated" and a.n_rules == 9 and not np.array_equal(a.assignment, b.assignment)
    )
    again = RunConfig("modulated", hidden=(4, 4), n_rules=9).policy_spec(1)
    np.testing.assert_array_equal(a.assignment, again.assignment)


def test_the_new_presets_their_parameters_and_hml_twins(cli):
    assert parameter_counts(PRESETS["modulated"]) == (61_440, 1_920)
    assert parameter_counts(PRESETS["recurrent"]) == (143_360, 4_480)  # 28,672 rules × 5
    assert parameter_counts(PRESETS["evolve-merge"]) == (61_440, 1_920)
    assert parameter_counts(PRESETS["static"]) == (12_288, 12_288)
    for name in ("modulated", "recurrent", "modulated-demo", "recurrent-demo"):
        assert PRESETS[f"{name}-hml"].training_protocol == "hml"
        assert PRESETS[name].model == name.removesuffix("-demo")
    shown = cli("presets", env={"COLUMNS": "250"}).stdout
    assert "parameters" in shown
    assert "143,360 → 4,480" in shown and "61,440 → 1,920" in shown and "36,864 " in shown


RUN = [
    *("--generations", "2", "--popsize", "4", "--episode-steps", "20"),
    *("--set", "hidden=4,4", "--merge-at", "1", "--executor", "serial", "--quiet"),
]
EVALUATION = [
    *("--protocol", "tiny", "--morphologies", "standard,FL-0.35"),
    *("--episodes", "1", "--episode-steps", "10", "--executor", "serial", "--quiet"),
]


@pytest.mark.parametrize(("preset", "rules"), [("modulated", 160), ("recurrent", 160 + 16)])
def test_a_tiny_run_merges_branches_evaluates_verifies_and_is_its_own_report_row(
    cli, tmp_path, preset, rules
):
    db = tmp_path / "runs.db"
    cli("run", "--preset", preset, *RUN, "--name", "new", "--db", db, check=True)
    cli("run", "--preset", "evolve-merge", *RUN, "--name", "abcd", "--db", db, check=True)
    with RunStore(db) as store:
        run = store.get_run("new")
        [event] = store.merge_events(run.id)
    assert run.config["model"] == preset
    assert (event.rules_before, event.rules_after) == (rules, rules // 2)
    assert event.rule_table_before.shape == (rules, 5) and event.rule_table_after.shape[1] == 5
    assert int(event.cluster_sizes.sum()) == rules  # every old rule went to one new rule
    branch = ["--generations", "3", "--name", "twig", "--executor", "serial", "--quiet"]
    cli("branch", "--from-merge", event.id, *branch, "--db", db, check=True)
    cli("evaluate", "new", "twig", "abcd", *EVALUATION, "--db", db, check=True)
    verified = cli("verify", "new", "--db", db)
    assert verified.exit_code == 0 and "bit for bit" in verified.stdout, verified.stdout
    report = json.loads(cli("report", "--protocol", "tiny", "--json", "--db", db).stdout)
    rows = {row["label"]: row for row in report["rows"]}
    assert set(rows) == {f"{preset}*", "evolve-merge*", f"{rules // 2} rules of {preset}*"}
    plots = tmp_path / "plots"  # before: rule strips were drawn for the ABCD network alone
    cli("report", "--protocol", "tiny", "--plots", plots, "--db", db, check=True)
    ids = {run["name"]: run["id"] for row in report["rows"] for run in row["runs"]}
    for name in ("new", "twig", "abcd"):
        assert (plots / f"rule_strips_run{ids[name]}.png").exists(), name
    assert rows[f"{preset}*"]["parameters"] == rules // 2 * 5
    assert [r["name"] for r in rows[f"{preset}*"]["runs"]] == ["new"]
    assert rows[f"{preset}*"]["model_id"] != rows["evolve-merge*"]["model_id"]


@pytest.mark.e2e
@pytest.mark.parametrize("preset", ["modulated-demo", "recurrent-demo"])
def test_a_killed_run_of_a_new_kind_resumes_to_exactly_the_uninterrupted_result(preset, tmp_path):
    """SIGKILL right after the first commit (a real signal, in a real process), then `antmorph
    resume`: the run's content equals that of the run that never stopped."""
    import signal
    import subprocess
    import sys

    from conftest import antmorph_here
    from processes import default_sigint
    from test_cma_es import SIGNAL_AFTER

    small = ["--preset", preset, "--generations", "3", "--popsize", "4", "--episode-steps", "30"]
    small += ["--set", "hidden=4,4", "--set", "n_rules=16", "--merge-at", "2"]
    small += ["--executor", "serial", "--quiet"]

    def content(db):
        result = antmorph_here("export", "r", "--content-only", db=db)
        return json.loads(result.stdout)

    straight = tmp_path / "straight.db"
    antmorph_here("run", *small, "--name", "r", db=straight)
    stopped = tmp_path / "stopped.db"
    command = [sys.executable, "-c", SIGNAL_AFTER, "SIGKILL", "1", "run", *small]
    command += ["--name", "r", "--db", str(stopped)]
    killed = subprocess.run(
        command, capture_output=True, text=True, timeout=600, preexec_fn=default_sigint
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    antmorph_here("resume", "r", "--executor", "serial", "--quiet", db=stopped)
    assert content(stopped) == content(straight)


@pytest.mark.e2e
def test_a_study_runs_the_new_kinds_to_their_own_rows(tmp_path, cli):
    db = tmp_path / "study.db"
    created = cli(
        "study",
        "create",
        "fut",
        "--scale",
        "quick",
        "--models",
        "modulated-demo,recurrent-demo",
        "--seeds",
        "1",
        "--set",
        "generations=3",
        "--set",
        "popsize=4",
        "--set",
        "episode_steps=30",
        "--set",
        "hidden=4,4",
        "--set",
        "n_rules=16",
        "--merge-at",
        "2",
        "--protocol",
        "t",
        "--morphologies",
        "standard,FL-0.35",
        "--episodes",
        "1",
        "--episode-steps",
        "30",
        "--no-figures",
        "--report-dir",
        tmp_path / "report",
        "--db",
        db,
    )
    assert created.exit_code == 0, created.stderr
    ran = cli("study", "run", "fut", "--executor", "serial", "--quiet", "--db", db)
    assert ran.exit_code == 0, ran.stderr
    report = json.loads(cli("report", "--protocol", "t", "--json", "--db", db).stdout)
    assert sorted(row["label"].rstrip("*") for row in report["rows"]) == [
        "modulated-demo",
        "recurrent-demo",
    ]
    assert all(row["novel"]["n"] == 1 for row in report["rows"])
