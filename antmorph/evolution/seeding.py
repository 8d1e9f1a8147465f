"""Every random stream of a run, derived from its root seed by position.

A stream is named by a purpose and integer coordinates (generation, individual, episode, ...),
never by worker or completion order, so results do not depend on how work was scheduled.
Built on ``numpy.random.SeedSequence(root, spawn_key=...)``, which hashes the key: neighbouring
keys give independent streams.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from antmorph.errors import ConfigError

MAX_SEED = 2**63 - 1
"""The largest root seed: seeds are stored as 64-bit signed integers (SQLite INTEGER,
PostgreSQL BIGINT)."""


class Purpose(IntEnum):
    """One independent family of streams per use; adding draws to one never shifts another."""

    ES_NOISE = 1  # (generation, pair): the perturbation of one mirrored pair
    EPISODE = 2  # (generation, individual): initial joints, initial weights, input noise
    MERGE = 3  # (merge index,): K-Means at a merge
    EVALUATION = 4  # (morphology index, episode): evaluation episodes
    INIT = 5  # (): the ES mean at generation 0, the random rule assignment
    CMA_SAMPLES = 6  # (generation,): pycma's normal draws of one CMA-ES generation, in call order


def seed_sequence(root: int, purpose: Purpose, *key: int) -> np.random.SeedSequence:
    """The SeedSequence of one stream."""
    if root < 0:
        raise ConfigError(f"seeds must be non-negative, got {root}")
    return np.random.SeedSequence(int(root), spawn_key=(int(purpose), *map(int, key)))


def rng(root: int, purpose: Purpose, *key: int) -> np.random.Generator:
    """A fresh Generator for one stream."""
    return np.random.Generator(np.random.PCG64(seed_sequence(root, purpose, *key)))


def derive_seed(root: int, purpose: Purpose, *key: int) -> int:
    """A 32-bit integer seed for one stream, for APIs that take an int (scikit-learn's
    ``random_state`` accepts at most 2**32 - 1)."""
    return int(seed_sequence(root, purpose, *key).generate_state(1, dtype=np.uint32)[0])
