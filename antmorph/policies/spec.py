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
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from antmorph.policies import rules
from antmorph.policies.layout import Layout

KINDS = ("static", "hebbian", "abc", "modulated", "recurrent")
REWARDED_KINDS = ("modulated",)
"""The kinds whose ``learn`` takes the step's reward (``network.Policy.takes_reward``)."""
PAPER_HIDDEN = (128, 64)
SMALL_HIDDEN = (32, 16)
OBS_DIM = 28
ACT_DIM = 8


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
        if self.kind not in KINDS:
            raise ValueError(f"unknown policy kind {self.kind!r}; expected one of {KINDS}")
        object.__setattr__(self, "hidden", tuple(int(n) for n in self.hidden))
        if not (np.isfinite(self.input_noise) and self.input_noise >= 0):
            raise ValueError(f"input_noise must be a finite σ >= 0, got {self.input_noise}")
        object.__setattr__(self, "input_noise", float(self.input_noise))
        n_connections = self.n_connections
        if self.kind == "static":
            if self.n_rules is not None or self.assignment is not None:
                raise ValueError("a static network has no rules: leave n_rules and assignment out")
            return
        if self.n_rules is None or self.assignment is None:
            raise ValueError(f"a {self.kind!r} network needs n_rules and an assignment")
        if not isinstance(self.n_rules, (int, np.integer)):
            raise ValueError(f"n_rules must be an integer, got {self.n_rules!r}")
        if not 1 <= self.n_rules <= n_connections:
            raise ValueError(f"n_rules must be in [1, {n_connections}], got {self.n_rules}")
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
        return cls("static", hidden=hidden, input_noise=input_noise)

    @classmethod
    def hebbian_per_connection(cls, hidden: tuple[int, ...] = PAPER_HIDDEN) -> PolicySpec:
        """One ABCD rule per connection (αABCD; where Evolve & Merge starts)."""
        n_connections = Layout.of(OBS_DIM, hidden, ACT_DIM).n_connections
        return cls(
            "hebbian",
            hidden=hidden,
            n_rules=n_connections,
            assignment=rules.one_rule_per_connection(n_connections),
        )

    @classmethod
    def hebbian_random_rules(
        cls, n_rules: int, seed: int | np.random.Generator, hidden: tuple[int, ...] = PAPER_HIDDEN
    ) -> PolicySpec:
        """``n_rules`` ABCD rules, each connection assigned one at random ("500 from start")."""
        n_connections = Layout.of(OBS_DIM, hidden, ACT_DIM).n_connections
        return cls(
            "hebbian",
            hidden=hidden,
            n_rules=n_rules,
            assignment=rules.random_assignment(n_connections, n_rules, seed),
        )

    @classmethod
    def abc(cls, hidden: tuple[int, ...] = PAPER_HIDDEN) -> PolicySpec:
        """One 3-parameter ABC rule (no D, no η) per connection."""
        n_connections = Layout.of(OBS_DIM, hidden, ACT_DIM).n_connections
        return cls(
            "abc",
            hidden=hidden,
            n_rules=n_connections,
            assignment=rules.one_rule_per_connection(n_connections),
        )

    @classmethod
    def modulated(
        cls,
        hidden: tuple[int, ...] = PAPER_HIDDEN,
        n_rules: int | None = None,
        seed: int | np.random.Generator | None = None,
    ) -> PolicySpec:
        """Reward-modulated ABCD rules: one per connection, or ``n_rules`` assigned at random
        from ``seed`` (docs/models.md)."""
        return cls._with_rule_table("modulated", hidden, n_rules, seed)

    @classmethod
    def recurrent(
        cls,
        hidden: tuple[int, ...] = PAPER_HIDDEN,
        n_rules: int | None = None,
        seed: int | np.random.Generator | None = None,
    ) -> PolicySpec:
        """ABCD rules on a network whose first hidden layer is recurrent: one per connection
        (recurrent ones included), or ``n_rules`` assigned at random from ``seed``."""
        return cls._with_rule_table("recurrent", hidden, n_rules, seed)

    @classmethod
    def _with_rule_table(
        cls,
        kind: str,
        hidden: tuple[int, ...],
        n_rules: int | None,
        seed: int | np.random.Generator | None,
    ) -> PolicySpec:
        n_connections = Layout.of(OBS_DIM, hidden, ACT_DIM, kind == "recurrent").n_connections
        if n_rules is None:
            return cls(
                kind,
                hidden=hidden,
                n_rules=n_connections,
                assignment=rules.one_rule_per_connection(n_connections),
            )
        if seed is None:
            raise ValueError("a random rule assignment needs a seed")
        assignment = rules.random_assignment(n_connections, n_rules, seed)
        return cls(kind, hidden=hidden, n_rules=n_rules, assignment=assignment)

    def with_rules(self, n_rules: int, assignment: np.ndarray) -> PolicySpec:
        """The same network with another rule set, e.g. after a merge."""
        if self.kind == "static":
            raise ValueError("a static network has no rules to replace")
        return dataclasses.replace(self, n_rules=n_rules, assignment=assignment)

    # -- derived sizes ------------------------------------------------------------------------

    @cached_property
    def layout(self) -> Layout:
        return Layout.of(self.obs_dim, self.hidden, self.act_dim, self.kind == "recurrent")

    @property
    def n_connections(self) -> int:
        """Every connection, a recurrent network's recurrent ones included."""
        return self.layout.n_connections

    @property
    def rule_width(self) -> int | None:
        """Parameters per rule (5 for ABCD and the kinds built on it, 3 for ABC); None for a
        static network."""
        return rules.RULE_WIDTH.get(self.kind)

    @property
    def takes_reward(self) -> bool:
        """Whether the network learns from each step's reward (``learn(reward)``)."""
        return self.kind in REWARDED_KINDS

    @property
    def num_params(self) -> int:
        """Genome length: the weights (static) or the rule table (every other kind)."""
        if self.kind == "static":
            return self.n_connections
        return self.n_rules * self.rule_width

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
