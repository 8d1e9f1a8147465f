"""A stored run and generation in, a ready policy out: the one place a checkpoint is decoded.

A checkpoint holds the optimizer's state (:class:`~antmorph.evolution.es.ESState` for OpenES,
:class:`~antmorph.evolution.cma_es.CMAState` for CMA-ES, ..., told apart by their first bytes,
as the registry has them: :mod:`antmorph.evolution.optimizers`; its mean is the policy's genome)
and, after a merge, the rule assignment. The network it belongs to is the
run's initial one (drawn from the config and the seed) with that assignment: :func:`network_at`.
``evaluate``, ``render``, the report and the training loop all read checkpoints through here,
so they all mean the same policy by "run R after generation G".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from antmorph.env import MAX_STEPS
from antmorph.env.morphology import PORT_VERSION
from antmorph.errors import ConfigError, option
from antmorph.evolution import external, optimizers
from antmorph.evolution.config import RunConfig
from antmorph.evolution.optimizer import State
from antmorph.policies import PolicySpec
from antmorph.store import Checkpoint, RunStore


@dataclass(frozen=True, eq=False)
class StoredPolicy:
    """A run's ES mean at one checkpoint, with what ``evaluate`` runs it with."""

    run_name: str
    run_seed: int
    generation: int
    spec: PolicySpec
    params: np.ndarray
    max_steps: int
    port_version: int = PORT_VERSION


OptimizerState = State
"""What a checkpoint's state decodes to: the state of the optimizer that wrote it."""


def decode_state(data: bytes) -> OptimizerState:
    """A checkpoint's state, whichever registered optimizer wrote it; ValueError for bytes of
    none (``antmorph db check`` names such rows)."""
    return optimizers.decode_state(data)


def genome(data: bytes) -> np.ndarray:
    """A checkpoint state's mean, the policy's parameters, without decoding the rest (a CMA-ES
    state's covariance matrix: 59 MB at 1,920 parameters)."""
    return optimizers.genome(data)


def state_optimizer(state: OptimizerState) -> str:
    """The optimizer (a name in ``optimizers.OPTIMIZERS``) a state belongs to."""
    return optimizers.name_of(state)


def initial_network(config: dict[str, Any], seed: int) -> PolicySpec:
    """The network a stored config and seed begin with (what ``antmorph db check`` measures a
    run's blobs against); ValueError or TypeError for a config that is not a valid RunConfig."""
    return RunConfig.from_dict(config).policy_spec(seed)


def network_at(config: RunConfig, seed: int, checkpoint: Checkpoint | None) -> PolicySpec:
    """The network in force at a checkpoint: the initial one with the stored rule assignment."""
    spec = config.policy_spec(seed)
    width = spec.rule_width  # None: a static network, whose weights are the genome
    if checkpoint is None or checkpoint.assignment is None or width is None:
        return spec
    rules = genome(checkpoint.state).size // width
    return spec.with_rules(rules, checkpoint.assignment)


def decode(config: RunConfig, seed: int, checkpoint: Checkpoint) -> tuple[PolicySpec, np.ndarray]:
    """(the network, its genome: the optimizer's mean) of a checkpoint."""
    return network_at(config, seed, checkpoint), genome(checkpoint.state)


def stored_policy(
    store: RunStore, run_ref: int | str, generation: int | None = None, steps: int | None = None
) -> StoredPolicy:
    """The ES mean ``evaluate`` would score: last checkpoint, or a kept one of ``generation``.

    Episodes last ``steps`` control steps, by default AntBullet's time limit of 1,000, the
    length ``evaluate`` plays under the paper protocol (not the run's training length: a score
    is comparable with a stored one only for the same length)."""
    run = store.get_run(run_ref)
    external.refuse(run, "render or load")
    if generation is None:
        checkpoint = store.latest_checkpoint(run.id)
        if checkpoint is None:
            raise ConfigError(f"run {run.name!r} has no finished generation to render")
    else:
        checkpoint = checkpoint_at(store, run.id, generation)
    config = RunConfig.from_dict(run.config)
    if steps is not None and steps < 1:
        raise ConfigError(f"{option('steps')} must be at least 1, got {steps}")
    spec, params = decode(config, run.seed, checkpoint)
    return StoredPolicy(
        run_name=run.name,
        run_seed=run.seed,
        generation=checkpoint.generation,
        spec=spec,
        params=params,
        max_steps=steps or MAX_STEPS,
        port_version=config.port_version,
    )


def checkpoint_at(store: RunStore, run_id: int, generation: int) -> Checkpoint:
    """The checkpoint kept after ``generation`` (numbered from 0, as stored and as every
    command prints it): one of the run's own, or for a branch, the post-merge checkpoint it
    started from."""
    kept = store.kept_checkpoints(run_id)
    if generation in kept:
        return kept[generation]
    start = store.latest_checkpoint(run_id)
    if start is not None and start.generation == generation and start.run_id != run_id:
        return start
    listed = ", ".join(map(str, kept_generations(store, run_id))) or "none"
    raise ConfigError(
        f"run {run_id} kept no checkpoint of generation {generation}; kept generations: {listed}"
        f"{_numbering_hint(store, run_id, generation)}"
    )


def kept_generations(store: RunStore, run_id: int) -> list[int]:
    """The generations whose checkpoint ``--generation`` can take: the run's kept ones and, for
    a branch, the parent's post-merge checkpoint it started from."""
    kept = set(store.kept_checkpoints(run_id))
    start = store.latest_checkpoint(run_id)
    if start is not None and start.run_id != run_id:
        kept.add(start.generation)
    return sorted(kept)


def _numbering_hint(store: RunStore, run_id: int, generation: int) -> str:
    """Where the number asked for is past the run's last generation, say how they count."""
    curves = store.generations(run_id)
    if not curves.generation.size or generation <= int(curves.generation[-1]):
        return ""
    return f" (generations are numbered from 0: this run's last is {int(curves.generation[-1])})"
