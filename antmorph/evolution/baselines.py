"""The floors a score is read against: policies that learn nothing.

A trained model's score means little without them: under ``quick`` a uniform-random policy
scores 520 on the standard body, above the trained demo's 324 (it stays alive, and spends less
on electricity than a policy that pushes its joints hard). Each baseline is an external policy
(:mod:`antmorph.evolution.external`) with an identity of its own (``baseline:NAME``), scored on
the same bodies with the same episode seeds as every run, and shown in Table 1 as
``NAME (baseline)``:

- ``zero``: every torque 0 at every step; the ant falls on its belly and lies there;
- ``random``: every torque drawn uniformly from [−1, 1] at every step, from the episode's own
  network stream (``reset(seed)``: ``episode_streams(seed)[1]``), so an episode plays the same
  draws wherever it runs.

``antmorph evaluate --baseline zero,random --protocol P`` (or ``--policy baseline:zero``, or
``antmorph.evaluate_policy("baseline:random", …)``) scores them.
"""

from __future__ import annotations

import numpy as np

from antmorph.env import episode_streams
from antmorph.errors import ConfigError
from antmorph.policies.spec import ACT_DIM

PREFIX = "baseline:"


class Zero:
    """Every torque 0."""

    def act(self, observation: np.ndarray) -> np.ndarray:
        return np.zeros(ACT_DIM)


class UniformRandom:
    """Every torque uniform in [−1, 1], drawn from the episode's network stream."""

    def __init__(self) -> None:
        self._rng: np.random.Generator | None = None

    def reset(self, seed: int) -> None:
        self._rng = episode_streams(seed)[1]  # the stream antmorph 0.7 handed it as reset(rng)

    def act(self, observation: np.ndarray) -> np.ndarray:
        if self._rng is None:  # played outside an episode: a fixed stream, never the global one
            self._rng = np.random.default_rng(0)
        return self._rng.uniform(-1.0, 1.0, ACT_DIM)


BASELINES: dict[str, type[Zero | UniformRandom]] = {"zero": Zero, "random": UniformRandom}
"""The built-in baselines by name."""


def baseline(source: str) -> Zero | UniformRandom | None:
    """The baseline ``baseline:NAME`` names (a new object: each scoring has its own stream), or
    None when ``source`` names no baseline; a ValueError for an unknown NAME."""
    if not source.startswith(PREFIX):
        return None
    name = source[len(PREFIX) :]
    if name not in BASELINES:
        raise ConfigError(f"unknown baseline {name!r}; choose from {', '.join(BASELINES)}")
    return BASELINES[name]()
