"""CMA-ES beside OpenES: pycma's own numbers over explicit state, its seeded draws, its bytes, a
merge's restart, and tiny real runs (resume after a Ctrl-C, a branch of a merged rule set,
evaluate, its own Table 1 row). What every optimizer must do (resume after a SIGKILL, verify, 1
and 2 workers, a non-finite fitness ranked last) is tests/test_optimizers.py's."""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import cma
import numpy as np
import pytest
from conftest import antmorph_here, assert_one_error_line
from threadpoolctl import threadpool_limits

from antmorph.evolution import seeding
from antmorph.evolution.checkpoints import decode_state, genome
from antmorph.evolution.cma_es import CMAES, FULL_COVARIANCE_LIMIT, CMASettings, CMAState
from antmorph.evolution.config import RunConfig
from antmorph.evolution.es import ESState, OpenES
from antmorph.evolution.loop import optimizer_of
from antmorph.evolution.presets import get_preset
from antmorph.evolution.seeding import Purpose
from antmorph.store import config_hash

TARGET_SCALE = np.arange(1, 400) ** 0.5  # an ellipsoid's axes: C has something to learn


def quadratic(x: np.ndarray) -> float:
    """What pycma minimises; antmorph maximises its negative."""
    n = x.size
    return float(np.sum(((x - np.linspace(-1, 1, n)) * TARGET_SCALE[:n]) ** 2))


class StreamDraws:
    """pycma's ``randn`` drawing generation g's stream, as the brief of cma_es.py says."""

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


@pytest.mark.parametrize(
    "n, popsize, limit, generations",
    [
        (10, 8, FULL_COVARIANCE_LIMIT, 40),  # full C, CSA
        (10, 4, FULL_COVARIANCE_LIMIT, 40),  # pycma's selective mirrors (popsize < 6)
        (12, 8, 5, 40),  # diagonal
        (320, 16, FULL_COVARIANCE_LIMIT, 12),  # full C, TPA (from 300 parameters)
        (320, 16, 100, 12),  # diagonal, TPA
    ],
)
def test_the_means_are_pycmas_own_with_the_same_draws(n, popsize, limit, generations):
    """An uninterrupted pycma object against the state copied out and back every generation,
    half of them through its bytes and a fresh CMAES (no object kept from ask): the same
    candidates, means and σ, ==."""
    seed = 3
    settings = CMASettings(popsize, 0.3, limit)
    ours = CMAES(seed, settings)
    state = ours.init(n, init_std=0.5)
    draws = StreamDraws()
    options = {"popsize": popsize, "CMA_diagonal": n > limit, "randn": draws, "seed": np.nan}
    options |= {"verbose": -9, "verb_disp": 0, "verb_log": 0}
    with threadpool_limits(limits=1, user_api="blas"):  # as cma_es.py runs it
        direct = cma.CMAEvolutionStrategy(state.mean.copy(), 0.3, options)
    for generation in range(generations):
        draws.rng = seeding.rng(seed, Purpose.CMA_SAMPLES, generation)
        with threadpool_limits(limits=1, user_api="blas"):
            solutions = direct.ask()
            direct.tell(solutions, [quadratic(x) for x in solutions])
        if generation % 2:
            state, ours = CMAState.from_bytes(state.to_bytes()), CMAES(seed, settings)
        candidates = ours.ask(state)
        assert np.array_equal(candidates, np.array(solutions)), generation
        state = ours.tell(state, -np.array([quadratic(x) for x in candidates])).state
        assert np.array_equal(state.mean, direct.mean), generation
        assert state.sigma == direct.sigma and state.generation == generation + 1
    assert state.diagonal == (n > limit)
    assert not np.array_equal(state.mean, ours.init(n, init_std=0.5).mean)  # it moved


def test_tell_without_ask_rebuilds_the_same_candidates():
    es = CMAES(4, CMASettings(6, 0.2))
    state = es.init(7, init_std=0.1)
    fitness = -np.sum(es.ask(state) ** 2, axis=1)
    asked = es.tell(state, fitness).state
    rebuilt = CMAES(4, CMASettings(6, 0.2)).tell(state, fitness).state
    assert asked.to_bytes() == rebuilt.to_bytes()


def test_draws_come_from_the_runs_seed_never_from_numpys_global_rng():
    def candidates(global_seed: int, seed: int) -> np.ndarray:
        np.random.seed(global_seed)
        es = CMAES(seed, CMASettings(8, 0.3))
        state = es.init(5)
        state = es.tell(state, -np.sum(es.ask(state) ** 2, axis=1)).state
        before = np.random.get_state()[1].copy()
        asked = es.ask(state)
        assert np.array_equal(np.random.get_state()[1], before)  # pycma left it alone
        return asked

    assert np.array_equal(candidates(1, seed=7), candidates(2, seed=7))
    assert not np.array_equal(candidates(1, seed=7), candidates(1, seed=8))


def test_the_state_bytes_round_trip_and_name_their_optimizer():
    es = CMAES(1, CMASettings(6, 0.2))
    state = es.init(9, init_std=0.1)
    state = es.tell(state, -np.sum(es.ask(state) ** 2, axis=1)).state
    data = state.to_bytes()
    again = decode_state(data)
    assert isinstance(again, CMAState) and again.to_bytes() == data
    assert np.array_equal(genome(data), state.mean) and again.generation == 1
    assert again.variables["sm.B"].flags.f_contiguous  # LAPACK's layout, kept
    es_state = OpenES(1).init(9)
    assert isinstance(decode_state(es_state.to_bytes()), ESState)
    for damaged in (data[:-8], b"AMCX" + data[4:]):
        with pytest.raises(ValueError):
            decode_state(damaged)


def test_full_covariance_up_to_the_limit_and_diagonal_above():
    assert FULL_COVARIANCE_LIMIT == 2_000
    es = CMAES(0, CMASettings(4, 0.1, full_covariance_limit=10))
    full, diagonal = es.init(10), es.init(11)
    assert not full.diagonal and full.variables["sm.C"].shape == (10, 10)
    assert diagonal.diagonal and "sm.C" not in diagonal.variables
    config = get_preset("demo").replace(optimizer="cma", popsize=6, sigma_init=0.05)
    optimizer = optimizer_of(config, 3)
    assert optimizer.settings == CMASettings(6, 0.05, FULL_COVARIANCE_LIMIT)
    assert isinstance(optimizer_of(get_preset("demo"), 3), OpenES)


def test_a_merge_restarts_cma_on_the_merged_table():
    es = CMAES(5, CMASettings(6, 0.2))
    state = es.init(10, init_std=0.1)
    for _ in range(3):
        state = es.tell(state, -np.sum(es.ask(state) ** 2, axis=1)).state
    merged = np.arange(5.0)
    restarted = es.resize(state, merged)
    assert np.array_equal(restarted.mean, merged) and restarted.generation == 3
    assert restarted.sigma == state.sigma != 0.2  # σ carries on
    assert restarted.variables["countiter"] == 0
    fresh = es.init(mean=merged)  # what a new pycma at the merged table holds, but σ
    assert restarted.variables.keys() == fresh.variables.keys()
    steps = ("sigma0", "_sigma_old")
    assert all(restarted.variables[k] == state.sigma for k in steps)
    others = [k for k in fresh.variables if k not in steps]
    assert all(np.array_equal(restarted.variables[k], fresh.variables[k]) for k in others)
    assert es.resize(state, merged, fresh=True).sigma == 0.2


# -- the config ----------------------------------------------------------------------------------


def test_optimizer_is_stored_only_when_it_is_not_openes():
    demo = get_preset("demo")
    assert "optimizer" not in demo.to_dict()
    explicit = RunConfig.from_dict({**demo.to_dict(), "optimizer": "openes"})
    assert explicit == demo and config_hash(explicit.to_dict()) == config_hash(demo.to_dict())
    stored = demo.replace(optimizer="cma").to_dict()
    assert stored["optimizer"] == "cma" and list(stored)[-2:] == ["optimizer", "description"]
    assert RunConfig.from_dict(stored).optimizer == "cma"
    with pytest.raises(ValueError, match="weight_decay"):
        demo.replace(optimizer="cma", weight_decay=0.01)


def test_a_bad_optimizer_is_one_error_line(tmp_path):
    db = tmp_path / "runs.db"
    result = antmorph_here("run", "--preset", "demo", "--set", "optimizer=adam", db=db)
    assert_one_error_line(result, "unknown optimizer 'adam'", "openes, cma")
    assert not db.exists()


# -- tiny real runs ------------------------------------------------------------------------------

TINY = [
    *("--preset", "demo", "--generations", "4", "--popsize", "4", "--episode-steps", "20"),
    *("--set", "n_rules=16", "--set", "hidden=4,4", "--merge-at", "2", "--seed", "5"),
    *("--set", "checkpoint_every=1", "--quiet"),
]
"""The demo shrunk, with a merge after generation 1 (16 → 8 rules, 80 → 40 parameters); every
state kept, so that verify compares the state after each generation it replays."""

CMA = [*TINY, "--set", "optimizer=cma"]

SIGNAL_AFTER = """
import os, signal, sys
from antmorph.cli import main
from antmorph.store import RunStore

record, count = RunStore.record_generation, 0

def recorded(self, *args, **kwargs):  # a real signal right after a committed generation
    global count
    result = record(self, *args, **kwargs)
    count += 1
    if count == int(sys.argv[2]):
        os.kill(os.getpid(), getattr(signal, sys.argv[1]))
    return result

RunStore.record_generation = recorded
main(sys.argv[3:], prog_name="antmorph")
"""


def antmorph(*args: object, db: Path, check: bool = True):
    return antmorph_here(*args, db=db, check=check)


def content(db: Path, run: str) -> dict:
    return json.loads(antmorph("export", run, "--content-only", db=db).stdout)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, dict]:
    """An uninterrupted tiny CMA-ES run on one serial process."""
    db = tmp_path_factory.mktemp("cma") / "runs.db"
    antmorph("run", *CMA, "--executor", "serial", "--name", "straight", db=db)
    return db, content(db, "straight")


@pytest.mark.xdist_group("cma_reference")
def test_a_cma_run_stores_its_generations_its_merge_and_cma_states(reference):
    db, stored = reference
    assert [g["generation"] for g in stored["generations"]] == [0, 1, 2, 3]
    assert [(m["rules_before"], m["rules_after"]) for m in stored["merge_events"]] == [(16, 8)]
    assert len(stored["run"]["final_mean"]) == 8 * 5
    with sqlite3.connect(db) as connection:
        states = [bytes(s) for (s,) in connection.execute("SELECT state FROM checkpoints")]
    assert states and all(isinstance(decode_state(s), CMAState) for s in states)
    assert "optimizer" in stored["run"]["config"] and stored["run"]["config"]["optimizer"] == "cma"
    shown = antmorph("show", "straight", db=db).stdout
    assert "optimizer cma: CMA-ES through pycma" in shown
    assert "every blob" in antmorph("db", "check", db=db).stdout


@pytest.mark.e2e
@pytest.mark.xdist_group("cma_reference")
@pytest.mark.parametrize("how, after", [("SIGINT", 1)])
def test_a_stopped_cma_run_resumes_to_exactly_the_uninterrupted_result(
    reference, tmp_path, how, after
):
    """A real Ctrl-C before the merge's generation is committed; `antmorph resume` then ends
    where the run that never stopped ended (a SIGKILL, for every optimizer:
    tests/test_optimizers.py, as are verify, the workers and a non-finite fitness)."""
    db = tmp_path / "runs.db"
    command = [sys.executable, "-c", SIGNAL_AFTER, how, str(after), "run", *CMA]
    command += ["--executor", "serial", "--name", "stopped", "--db", str(db)]
    from processes import default_sigint  # Ctrl-C as a terminal's program has it, whatever
    # this process inherited (a job started in the background ignores SIGINT)

    process = subprocess.run(
        command,
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
        preexec_fn=default_sigint,
    )
    expected = -signal.SIGKILL if how == "SIGKILL" else 130
    assert process.returncode == expected, process.stderr
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT count(*) FROM generations").fetchone()[0] == after
    antmorph("resume", "stopped", "--executor", "serial", db=db)
    assert content(db, "stopped") == reference[1]


def test_a_merged_rule_set_branches_onto_cma_and_is_its_own_model(tmp_path):
    db = tmp_path / "runs.db"
    antmorph("run", *TINY, "--executor", "serial", "--name", "parent", db=db)
    event = content(db, "parent")["merge_events"][0]
    serial = ("--executor", "serial", "--quiet")
    longer = ("--generations", 5)  # both: OpenES to the parent's 4 would repeat the parent
    antmorph("branch", "--from-merge", 1, *longer, "--name", "es", *serial, db=db)
    antmorph(
        "branch", "--from-merge", 1, *longer, "--set", "optimizer=cma", "--name", "cma", *serial,
        db=db,
    )  # fmt: skip
    es, cma_branch = content(db, "es"), content(db, "cma")
    assert cma_branch["run"]["config"]["optimizer"] == "cma"
    assert "optimizer" not in es["run"]["config"]
    first = event["generation"] + 1
    assert [g["generation"] for g in cma_branch["generations"]] == list(range(first, 5))
    # the same merged rule table to start from, then another optimizer: other candidates
    assert cma_branch["generations"][0]["fitness"] != es["generations"][0]["fitness"]
    with sqlite3.connect(db) as connection:
        (state,) = connection.execute(
            "SELECT state FROM checkpoints WHERE run_id = 3 ORDER BY generation DESC"
        ).fetchone()
    assert isinstance(decode_state(bytes(state)), CMAState)
    verified = antmorph("verify", "cma", "--executor", "serial", db=db).stdout
    assert "verdict: ok" in verified and "from merge event 1 it branched from" in verified
    refused = antmorph(
        "branch", "--from-merge", 1, "--set", "n_rules=4", *serial, db=db, check=False
    )
    assert_one_error_line(refused, "a branch cannot set n_rules (--set)")
    protocol = ("--protocol", "cma-check", "--morphologies", "standard,FL-0.35")
    for run in ("es", "cma"):
        antmorph(
            "evaluate", run, *protocol, "--episodes", "1", "--episode-steps", "20", *serial, db=db
        )
    report = json.loads(antmorph("report", "--protocol", "cma-check", "--json", db=db).stdout)
    rows = {row["label"]: row for row in report["rows"]}
    labels = [label for label in rows if "8 rules of demo" in label]
    assert len(labels) == 2, sorted(rows)  # two rows: CMA-ES never pools with OpenES
    es_label, cma_label = sorted(labels, key=len)
    assert cma_label == f"{es_label} · optimizer=cma"  # OpenES, the usual one, goes unnamed
    difference = antmorph("diff", "es", "cma", db=db).stdout
    assert "optimizer" in difference and "openes" in difference and "cma" in difference


def test_presets_show_their_optimizer(tmp_path):
    listed = antmorph_here("presets", columns=250).stdout
    assert "optimizer" in listed and "openes" in listed


def test_separable_cma_is_pycmas_diagonal_at_every_size_under_its_own_magic():
    """optimizer=sepcma (evolution/sepcma.py): where CMA-ES keeps a full C, it is pycma with
    CMA_diagonal=True, its state CMA-ES's layout under the magic AMSC."""
    from antmorph.evolution.sepcma import SepCMAES, SepCMASettings, SepCMAState

    seed, n = 3, 10
    ours = SepCMAES(seed, SepCMASettings(8, 0.3))
    state = ours.init(n, init_std=0.5)
    assert state.diagonal and "sm.C" not in state.variables
    assert not CMAES(seed, CMASettings(8, 0.3)).init(n).diagonal
    draws = StreamDraws()
    options = {"popsize": 8, "CMA_diagonal": True, "randn": draws, "seed": np.nan}
    options |= {"verbose": -9, "verb_disp": 0, "verb_log": 0}
    with threadpool_limits(limits=1, user_api="blas"):
        direct = cma.CMAEvolutionStrategy(state.mean.copy(), 0.3, options)
    for generation in range(10):
        draws.rng = seeding.rng(seed, Purpose.CMA_SAMPLES, generation)
        with threadpool_limits(limits=1, user_api="blas"):
            solutions = direct.ask()
            direct.tell(solutions, [quadratic(x) for x in solutions])
        state = SepCMAState.from_bytes(state.to_bytes())
        candidates = ours.ask(state)
        assert np.array_equal(candidates, np.array(solutions)), generation
        state = ours.tell(state, -np.array([quadratic(x) for x in candidates])).state
        assert np.array_equal(state.mean, direct.mean) and state.sigma == direct.sigma
    data = state.to_bytes()
    assert data[:4] == b"AMSC" and isinstance(decode_state(data), SepCMAState)
    assert data[4:] == CMAState(state.mean, state.sigma, 10, True, state.variables).to_bytes()[4:]
