"""The optimizer contract, parametrized over the registry (evolution/optimizers.py): whatever an
optimizer is, its state is the bytes the store measures, a non-finite fitness ranks last, the
workers change nothing, a run killed with SIGKILL resumes to exactly the run that never stopped,
``verify`` replays it bit for bit and ``study plan`` times its own update. A new optimizer is
registered in one line and is held to all of it here without a line of its own."""

from __future__ import annotations

import json
import signal
import sqlite3
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_cma_es import SIGNAL_AFTER, TINY, antmorph, content
from toy import NoisyQuadratic

from antmorph import state_formats
from antmorph.evolution import optimizers
from antmorph.evolution.checkpoints import decode_state, genome, state_optimizer
from antmorph.evolution.config import RunConfig
from antmorph.evolution.es import ESSettings
from antmorph.evolution.generation import evaluate_generation
from antmorph.evolution.loop import optimizer_of
from antmorph.evolution.presets import get_preset
from antmorph.exec import PoolExecutor, SerialExecutor
from antmorph.study.cost import tell_key

NAMES = list(optimizers.OPTIMIZERS)


def told_once(name: str, n: int = 9, popsize: int = 8):
    """An optimizer of the registry, and its state after one generation on a quadratic."""
    es = optimizers.build(name, 3, ESSettings(popsize=popsize, sigma_init=0.2))
    state = es.init(n, init_std=0.1)
    return es, es.tell(state, -np.sum(es.ask(state) ** 2, axis=1)).state


def test_the_registry_holds_openes_first_and_cma():
    assert NAMES[:2] == ["openes", "cma"]
    assert RunConfig("static").optimizer == NAMES[0]
    with pytest.raises(ValueError, match="unknown optimizer 'adam'; optimizers: openes, cma"):
        get_preset("demo").replace(optimizer="adam")


def test_the_stored_headers_are_the_ones_every_stored_state_was_written_with():
    """OpenES's and CMA-ES's headers are stored in every checkpoint: they never change."""
    assert state_formats.ES_FORMAT.header.format == "<4sHqqqdd"
    assert state_formats.CMA_FORMAT.header.format == "<4sHqqdqq"
    assert optimizers.OPTIMIZERS["openes"].state_type.FORMAT.magic == b"AMES"
    assert optimizers.OPTIMIZERS["cma"].state_type.FORMAT.magic == b"AMCM"


@pytest.mark.parametrize("name", NAMES)
def test_a_state_is_the_bytes_the_store_measures_and_names_its_optimizer(name):
    """The header the optimizer writes is the one the store's check reads (one definition,
    antmorph/state_formats.py): its size and parameter count; the state decodes to itself."""
    es, state = told_once(name)
    data = state.to_bytes()
    found = state_formats.format_of(data)
    assert found is type(state).FORMAT and found.magic in state_formats.FORMATS
    fields = found.header.unpack_from(data)
    assert fields[:3] == (found.magic, found.version, 9) and found.size(fields) == len(data)
    assert all(np.isfinite(v).all() for v in found.resumed(data, fields).values())
    again = decode_state(data)
    assert type(again) is type(state) and again.to_bytes() == data
    assert state_optimizer(again) == name and again.generation == 1
    assert np.array_equal(genome(data), state.mean)
    assert list(again.parts())[:1] == ["generation"] and again.label
    for damaged in (data[:-8], data[:3], found.magic[:3] + b"?" + data[4:]):
        with pytest.raises((ValueError, struct.error)):
            decode_state(damaged)


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_fitness_ranks_last(name):
    es, state = told_once(name)
    fitness = -np.sum(es.ask(state) ** 2, axis=1)
    broken, lowest = fitness.copy(), fitness.copy()
    broken[[1, 4, 6]] = [np.nan, np.inf, -np.inf]
    lowest[[1, 4, 6]] = fitness.min() - np.array([3.0, 2.0, 1.0])  # below every finite one
    told = es.tell(state, broken)
    assert told.nonfinite == 3 and es.tell(state, lowest).nonfinite == 0
    expected = es.tell(state, lowest).state
    assert np.array_equal(told.state.mean, expected.mean)
    assert told.state.sigma == expected.sigma and told.state.generation == 2


@pytest.mark.parametrize("name", NAMES)
def test_a_merge_goes_on_from_the_merged_table_and_counts_on(name):
    es, state = told_once(name, n=10)
    merged = es.resize(state, np.arange(5.0))
    assert np.array_equal(merged.mean, np.arange(5.0)) and merged.generation == 1
    assert es.resize(state, np.arange(5.0), fresh=True).sigma == 0.2


@pytest.mark.parametrize("name", NAMES)
def test_one_and_two_workers_evaluate_the_same_generation(name):
    es, state = told_once(name, n=12, popsize=10)
    problem = NoisyQuadratic(dim=12)
    serial = evaluate_generation(SerialExecutor(), es, state, problem)
    with PoolExecutor(workers=2) as pool:
        pooled = evaluate_generation(pool, es, state, problem)
    assert np.array_equal(serial.fitness, pooled.fitness)
    assert np.array_equal(serial.steps, pooled.steps)
    expected = [-np.sum((row - 0.5) ** 2) for row in es.ask(state)]  # the candidates travelled
    assert np.allclose(serial.fitness, expected, atol=0.1)


@pytest.mark.parametrize("name", NAMES)
def test_a_config_builds_its_optimizer_with_the_settings_it_reads(name):
    config = get_preset("demo").replace(optimizer=name, popsize=6, sigma_init=0.05)
    es = optimizer_of(config, 3)
    assert type(es) is optimizers.OPTIMIZERS[name] and es.seed == 3
    assert es.popsize == 6 and es.settings.sigma_init == 0.05
    stored = config.to_dict()
    assert RunConfig.from_dict(stored) == config
    assert ("optimizer" in stored) == (name != "openes")  # the default goes unstored


# -- tiny real runs of each optimizer --------------------------------------------------------------


def tiny(name: str) -> list[str]:
    return [*TINY, "--set", f"optimizer={name}"]


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """name → (database, content) of an uninterrupted tiny run on one serial process, made on
    first use."""
    made: dict[str, tuple[Path, dict]] = {}

    def reference(name: str) -> tuple[Path, dict]:
        if name not in made:
            db = tmp_path_factory.mktemp(name) / "runs.db"
            antmorph("run", *tiny(name), "--executor", "serial", "--name", "straight", db=db)
            made[name] = db, content(db, "straight")
        return made[name]

    return reference


@pytest.mark.xdist_group("optimizer_references")
@pytest.mark.parametrize("name", NAMES)
def test_a_run_stores_its_states_and_verify_replays_it_bit_for_bit(references, name):
    db, stored = references(name)
    assert [g["generation"] for g in stored["generations"]] == [0, 1, 2, 3]
    with sqlite3.connect(db) as connection:
        states = [bytes(s) for (s,) in connection.execute("SELECT state FROM checkpoints")]
    assert len(states) == 4 and all(state_optimizer(decode_state(s)) == name for s in states)
    assert "every blob" in antmorph("db", "check", db=db).stdout
    described = optimizers.OPTIMIZERS[name].description
    assert f"optimizer {name}: {described[:20]}" in antmorph("show", "straight", db=db).stdout
    result = antmorph("verify", "straight", "--generations", "4", "--executor", "serial", db=db)
    assert "verdict: ok" in result.stdout and "DIFFERS" not in result.stdout, result.stdout
    assert optimizers.OPTIMIZERS[name].state_type.label in result.stdout


@pytest.mark.e2e
@pytest.mark.xdist_group("optimizer_references")
@pytest.mark.parametrize("name", NAMES)
def test_a_killed_run_resumes_to_exactly_the_uninterrupted_result(references, tmp_path, name):
    """A real SIGKILL right after the merge's generation is committed; `antmorph resume` then
    ends where the run that never stopped ended."""
    db = tmp_path / "runs.db"
    command = [sys.executable, "-c", SIGNAL_AFTER, "SIGKILL", "2", "run", *tiny(name)]
    command += ["--executor", "serial", "--name", "stopped", "--db", str(db)]
    process = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert process.returncode == -signal.SIGKILL, process.stderr
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT count(*) FROM generations").fetchone()[0] == 2
    antmorph("resume", "stopped", "--executor", "serial", db=db)
    assert content(db, "stopped") == references(name)[1]


@pytest.mark.slow
@pytest.mark.xdist_group("optimizer_references")
@pytest.mark.parametrize("name", NAMES)
def test_a_run_on_two_workers_is_the_run_on_one(references, tmp_path, name):
    db = tmp_path / "runs.db"
    antmorph("run", *tiny(name), "--workers", "2", "--name", "straight", db=db)
    assert content(db, "straight") == references(name)[1]


@pytest.mark.parametrize("name", NAMES)
def test_study_plan_times_the_optimizers_own_update(cli, tmp_path, name):
    """`study plan` measures each optimizer's master per generation (its travel and tell), by
    its own key, and names it."""
    db = tmp_path / "study.db"
    create = [*("--scale", "quick", "--seeds", "1", "--models", "evolve-merge"), "--no-figures"]
    create += [*("--protocol", "one", "--morphologies", "standard", "--episodes", "1")]
    create += [*("--episode-steps", "15", "--set", "episode_steps=15", "--merge-at", "1")]
    for setting in ("popsize=4", "generations=2", "hidden=4,4", f"optimizer={name}"):
        create += ["--set", setting]
    create += ["--report-dir", tmp_path / "r"]
    assert cli("study", "create", "s", "--db", db, *create).exit_code == 0
    result = cli("study", "plan", "s", "--db", db, "--measure-seconds", "0.2", "--json")
    assert result.exit_code == 0, result.stderr
    estimate = json.loads(result.stdout)
    popsize = 4  # hidden 4, 4: 160 connections, one ABCD rule (5 parameters) each, then half
    keys = {tell_key(popsize, n, name) for n in (800, 400)}
    assert set(estimate["throughput"]["tell_s"]) == keys and estimate["update_hours"] > 0
    text = cli("study", "plan", "s", "--db", db).stdout
    if name != "openes":
        assert f"{optimizers.OPTIMIZERS[name].title} pop {popsize} x 800 parameters" in text, text
