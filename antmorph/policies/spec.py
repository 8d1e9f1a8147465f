"""``PolicySpec``: what a network is, small and picklable, so it can travel to every worker.

A spec fixes the architecture, the kind of plasticity and (for Hebbian networks) the rule
assignment; it stays constant between merges. The genome (``num_params`` floats) is what the ES
evolves:

- ``static``: the weights, flat in connection order (``layout.Layout``).
- ``hebbian``: the rule table ``(n_rules, 5)``, columns ``[A, B, C, D, η]``, flattened row by row.
- ``abc``: the rule table ``(n_rules, 3)``, columns ``[A, B, C]``, flattened row by row.
- ``modulated``: as ``hebbian``; every update is scaled by the network's reward modulation
  ``m(t)`` (``network.ModulatedPolicy``).
- ``recurrent``: as ``hebbian``, over a network whose first hidden layer also takes its own
  previous activation; its recurrent connections follow rules of the same table
  (``layout.Layout``, ``recurrent=True``).

Each kind is a record (:class:`~antmorph.policies.kinds.RuleKind`, registered beside its network
in ``network.py``); the spec reads from it whether the kind has rules, their width and whether its
layout is recurrent.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from antmorph.ant import ACT_DIM, OBS_DIM
from antmorph.errors import ConfigError
from antmorph.policies import rules
from antmorph.policies.kinds import RuleKind, rule_kind
from antmorph.policies.layout import Layout

__all__ = ["ACT_DIM", "OBS_DIM", "PAPER_HIDDEN", "SMALL_HIDDEN", "PolicySpec"]

PAPER_HIDDEN = (128, 64)
SMALL_HIDDEN = (32, 16)


@dataclass(frozen=True, eq=False)
class PolicySpec:
    """A network: architecture, plasticity kind, and for plastic kinds the rule assignment.

    ``input_noise`` is the σ of N(0, σ) noise added to the observation at every step of training
    episodes (the paper's noisy static baselines); it is allowed for every kind.
    """

    kind: str
    hidden: tuple[int, ...] = PAPER_HIDDEN
    n_rules: int | None = None
    assignment: np.ndarray | None = field(default=None, repr=False)
    input_noise: float = 0.0
    obs_dim: int = OBS_DIM
    act_dim: int = ACT_DIM

    def __post_init__(self) -> None:
        kind = rule_kind(self.kind)  # raises on a kind nobody registered
        object.__setattr__(self, "hidden", tuple(int(n) for n in self.hidden))
        if not (np.isfinite(self.input_noise) and self.input_noise >= 0):
            raise ConfigError(f"input_noise must be a finite σ >= 0, got {self.input_noise}")
        object.__setattr__(self, "input_noise", float(self.input_noise))
        n_connections = self.n_connections
        if not kind.has_rules:
            if self.n_rules is not None or self.assignment is not None:
                raise ConfigError(
                    f"a {self.kind} network has no rules: leave n_rules and assignment out"
                )
            return
        if self.n_rules is None or self.assignment is None:
            raise ConfigError(f"a {self.kind!r} network needs n_rules and an assignment")
        if not isinstance(self.n_rules, (int, np.integer)):
            raise ConfigError(f"n_rules must be an integer, got {self.n_rules!r}")
        if not 1 <= self.n_rules <= n_connections:
            raise ConfigError(f"n_rules must be in [1, {n_connections}], got {self.n_rules}")
        object.__setattr__(self, "n_rules", int(self.n_rules))
        object.__setattr__(
            self,
            "assignment",
            rules.checked_assignment(self.assignment, n_connections, self.n_rules),
        )

    # -- constructors for the paper's models ------------------------------------------------

    @classmethod
    def static(cls, hidden: tuple[int, ...] = PAPER_HIDDEN, input_noise: float = 0.0) -> PolicySpec:
        """Evolved weights, no plasticity (plain, small ``(32, 16)`` and noisy baselines)."""
        return cls.of_kind("static", hidden, input_noise=input_noise)

    @classmethod
    def hebbian_per_connection(cls, hidden: tuple[int, ...] = PAPER_HIDDEN) -> PolicySpec:
        """One ABCD rule per connection (αABCD; where Evolve & Merge starts)."""
        return cls.of_kind("hebbian", hidden)

    @classmethod
    def hebbian_random_rules(
        cls, n_rules: int, seed: int | np.random.Generator, hidden: tuple[int, ...] = PAPER_HIDDEN
    ) -> PolicySpec:
        """``n_rules`` ABCD rules, each connection assigned one at random ("500 from start")."""
        return cls.of_kind("hebbian", hidden, n_rules, seed)

    @classmethod
    def abc(cls, hidden: tuple[int, ...] = PAPER_HIDDEN) -> PolicySpec:
        """One 3-parameter ABC rule (no D, no η) per connection."""
        return cls.of_kind("abc", hidden)

    @classmethod
    def modulated(
        cls,
        hidden: tuple[int, ...] = PAPER_HIDDEN,
        n_rules: int | None = None,
        seed: int | np.random.Generator | None = None,
    ) -> PolicySpec:
        """Reward-modulated ABCD rules: one per connection, or ``n_rules`` assigned at random
        from ``seed`` (docs/models.md)."""
        return cls.of_kind("modulated", hidden, n_rules, seed)

    @classmethod
    def recurrent(
        cls,
        hidden: tuple[int, ...] = PAPER_HIDDEN,
        n_rules: int | None = None,
        seed: int | np.random.Generator | None = None,
    ) -> PolicySpec:
        """ABCD rules on a network whose first hidden layer is recurrent: one per connection
        (recurrent ones included), or ``n_rules`` assigned at random from ``seed``."""
        return cls.of_kind("recurrent", hidden, n_rules, seed)

    @classmethod
    def of_kind(
        cls,
        kind: str,
        hidden: tuple[int, ...] = PAPER_HIDDEN,
        n_rules: int | None = None,
        seed: int | np.random.Generator | None = None,
        input_noise: float = 0.0,
    ) -> PolicySpec:
        """A network of any registered kind at the start of a run: without rules (the weights
        are the genome), with one rule per connection, or with ``n_rules`` assigned at random
        from ``seed``. Every factory above is this one with its kind's name."""
        record = rule_kind(kind)
        if not record.has_rules:
            if n_rules is not None:
                raise ConfigError(f"a {kind} network has no rules to count")
            return cls(kind, hidden=hidden, input_noise=input_noise)
        n_connections = record.layout(OBS_DIM, tuple(hidden), ACT_DIM).n_connections
        if n_rules is None:
            assignment = rules.one_rule_per_connection(n_connections)
            return cls(kind, hidden, n_connections, assignment, input_noise)
        if seed is None:
            raise ConfigError("a random rule assignment needs a seed")
        assignment = rules.random_assignment(n_connections, n_rules, seed)
        return cls(kind, hidden, n_rules, assignment, input_noise)

    def with_rules(self, n_rules: int, assignment: np.ndarray) -> PolicySpec:
        """The same network with another rule set, e.g. after a merge."""
        if not self.rule_kind.has_rules:
            raise ValueError(f"a {self.kind} network has no rules to replace")
        return dataclasses.replace(self, n_rules=n_rules, assignment=assignment)

    # -- derived sizes ------------------------------------------------------------------------

    @property
    def rule_kind(self) -> RuleKind:
        """The record of this spec's kind (``kinds.RULE_KINDS``)."""
        return rule_kind(self.kind)

    @cached_property
    def layout(self) -> Layout:
        return self.rule_kind.layout(self.obs_dim, self.hidden, self.act_dim)

    @property
    def n_connections(self) -> int:
        """Every connection, a recurrent network's recurrent ones included."""
        return self.layout.n_connections

    @property
    def rule_width(self) -> int | None:
        """Parameters per rule (5 for ABCD and the kinds built on it, 3 for ABC); None for a
        static network."""
        return self.rule_kind.rule_width

    @property
    def rule_table_shape(self) -> tuple[int, int]:
        """``(n_rules, rule_width)``: the rule table a network with rules evolves (a static
        network has none: ValueError)."""
        if self.n_rules is None or self.rule_width is None:
            raise ValueError(f"a {self.kind} network has no rule table")
        return self.n_rules, self.rule_width

    @property
    def takes_reward(self) -> bool:
        """Whether the network learns from each step's reward (every network is handed it,
        ``learn(reward)``; the others ignore it)."""
        return self.rule_kind.takes_reward

    @property
    def num_params(self) -> int:
        """Genome length: the weights (static) or the rule table (every other kind)."""
        if not self.rule_kind.has_rules:
            return self.n_connections
        n_rules, width = self.rule_table_shape
        return n_rules * width

    # -- value semantics (the assignment is an array) -----------------------------------------

    def _key(self) -> tuple:
        assignment = None if self.assignment is None else self.assignment.tobytes()
        return (
            self.kind,
            self.hidden,
            self.n_rules,
            assignment,
            self.input_noise,
            self.obs_dim,
            self.act_dim,
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PolicySpec) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())
