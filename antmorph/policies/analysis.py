"""Which rules the network relies on, and what they do during an episode (the paper's strip
plots of the ten most-followed rules)."""

from __future__ import annotations

import numpy as np

from antmorph.errors import ConfigError
from antmorph.policies.spec import PolicySpec


def rule_usage(assignment: np.ndarray, n_rules: int) -> np.ndarray:
    """How many connections follow each rule, ``(n_rules,)``."""
    return np.bincount(np.asarray(assignment), minlength=n_rules)


def top_rules(assignment: np.ndarray, k: int = 10) -> np.ndarray:
    """The ``k`` most-followed rules, most connections first (ties: lower index first)."""
    counts = np.bincount(np.asarray(assignment))
    return np.argsort(-counts, kind="stable")[:k]


class DeltaRecorder:
    """Collects the Δw that a few rules produce, step by step, with bounded memory.

    Attach it as ``policy.recorder``; ``HebbianPolicy.learn`` then hands it the activations and
    coefficients of each step (a reward-modulated network its modulation too; a recurrent one's
    activations include ``h_{t−1}``, ``layout.Layout``), and it recomputes Δw for a fixed sample
    of at most ``per_rule``
    connections of each tracked rule (with the kernel's operation order, so the values equal
    the applied updates), on every ``every``-th step, up to ``max_steps`` rows. Memory is
    ``max_steps × len(rules) × per_rule`` floats (5 MB with the defaults).
    """

    def __init__(
        self,
        spec: PolicySpec,
        rules: np.ndarray | None = None,
        per_rule: int = 64,
        max_steps: int = 1000,
        every: int = 1,
        seed: int | np.random.Generator = 0,
    ) -> None:
        if spec.assignment is None:
            raise ConfigError("only plastic networks (every kind but static) have rules to record")
        if per_rule < 1 or max_steps < 1 or every < 1:
            raise ConfigError("per_rule, max_steps and every must be >= 1")
        self.rules = top_rules(spec.assignment) if rules is None else np.asarray(rules)
        rng = np.random.default_rng(seed)
        samples = []
        for rule in self.rules:
            followers = np.flatnonzero(spec.assignment == rule)
            if followers.size > per_rule:
                followers = np.sort(rng.choice(followers, per_rule, replace=False))
            samples.append(followers)
        self.connections = np.concatenate(samples)
        """The sampled connections, grouped by tracked rule."""
        self._bounds = np.cumsum([0, *(s.size for s in samples)])
        self._pre, self._post = spec.layout.endpoints(self.connections)
        self._every = every
        self._deltas = np.empty((max_steps, self.connections.size))
        self.steps_seen = 0
        self.rows = 0

    def reset(self) -> None:
        """Forget what was recorded (e.g. before the next episode)."""
        self.steps_seen = 0
        self.rows = 0

    def record(self, acts: np.ndarray, coeffs: np.ndarray, modulation: float | None = None) -> None:
        """Store this step's Δw of the sampled connections (called by ``learn``); ``modulation``:
        a reward-modulated network's ``m`` of the step (``(m·η)·(…)``, the kernel's order)."""
        take = self.steps_seen % self._every == 0 and self.rows < self._deltas.shape[0]
        self.steps_seen += 1
        if not take:
            return
        A, B, C, D, eta = coeffs[:, self.connections]
        x = acts[self._pre]
        y = acts[self._post]
        scale = eta if modulation is None else modulation * eta
        self._deltas[self.rows] = scale * (A * x * y + B * x + C * y + D)
        self.rows += 1

    def deltas(self, rule: int) -> np.ndarray:
        """``(rows, sampled connections)`` Δw of one tracked rule, in step order."""
        positions = np.flatnonzero(self.rules == rule)
        if positions.size == 0:
            raise KeyError(f"rule {rule} is not tracked; tracked: {self.rules.tolist()}")
        start, stop = self._bounds[positions[0]], self._bounds[positions[0] + 1]
        return self._deltas[: self.rows, start:stop].copy()

    def as_dict(self) -> dict[int, np.ndarray]:
        """Every tracked rule's Δw values, flattened (one strip of the strip plot each)."""
        return {int(rule): self.deltas(rule).ravel() for rule in self.rules}
