"""Training-episode protocols: each rule of ``hml`` on constructed episodes, ``antbullet`` as before."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from antmorph import experiment
from antmorph.es import ESState
from antmorph.exec import SerialExecutor
from antmorph.presets import RunConfig, get_preset
from antmorph.store import RunStore

REFERENCE = Path(__file__).parent / "data" / "antbullet_reference.json"
"""Fingerprints of two tiny runs recorded with the code before training protocols existed."""

REFERENCE_RUNS = {
    # a Hebbian run with a merge; some of its 40-step episodes end with a fall
    "demo-merge": (
        get_preset("demo").replace(generations=3, popsize=8, episode_steps=40, merge_at=(2,)),
        0,
    ),
    # a static run with input noise, long enough that about half its episodes end with a fall
    "small-static-noisy": (
        RunConfig(
            "static", hidden=(32, 16), input_noise=0.05, generations=2, popsize=8,
            episode_steps=250,
        ),
        3,
    ),
}  # fmt: skip


def _sha(values: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(values, dtype="<f8").tobytes()).hexdigest()


def reference_fingerprint(config: RunConfig, seed: int, db: Path) -> dict:
    """Every fitness, the steps per generation, the merged rule tables and the final ES mean."""
    with RunStore(db) as store:
        run_id = experiment.start(store, config, seed, SerialExecutor(), name="reference")
        curves = store.generations(run_id)
        return {
            "fitness": curves.fitness.tolist(),
            "env_steps": curves.env_steps.tolist(),
            "merged_rules": [_sha(event.rule_table_after) for event in store.merge_events(run_id)],
            "final_mean": _sha(ESState.from_bytes(store.latest_checkpoint(run_id).state).mean),
        }


def test_antbullet_runs_are_those_of_before_training_protocols(tmp_path):
    expected = json.loads(REFERENCE.read_text())
    for name, (config, seed) in REFERENCE_RUNS.items():
        assert reference_fingerprint(config, seed, tmp_path / f"{name}.db") == expected[name], name
