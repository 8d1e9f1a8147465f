"""Rule kinds: what makes each kind of network, as one record, and the registry every list of
kinds is read from.

A kind is a :class:`RuleKind` registered beside its network's code in one line (as dm_control's
suite adds a task beside its domain): ``network.py`` registers the five it defines (``static``,
``hebbian``, ``abc``, ``modulated``, ``recurrent``), and importing :mod:`antmorph.policies`
imports it, so every kind is known wherever a spec is made. Everything that differs between
kinds is read from its record: the spec's checks, genome length and layout (``spec.py``), the
network ``build_policy`` makes, and the settings a run's config applies to it
(``RunConfig.policy_spec``, ``config.applies_to``), so a new kind (docs/architecture.md, "A new
rule type") is a network class, its kernels and one ``register(RuleKind(...))``, and
tests/test_rule_kinds.py holds it to the contract every kind keeps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from antmorph.errors import ConfigError
from antmorph.policies.layout import Layout


@dataclass(frozen=True)
class RuleKind:
    """One kind of network: its name (a run's ``model``), the network class that runs it, and
    what it evolves and reads."""

    name: str
    network: Callable[[Any], Any]
    """Builds the network (a ``network.Policy``) of a spec of this kind (``build_policy``);
    typed loosely because the spec and the networks import this module, not it them."""
    columns: tuple[str, ...] = ()
    """A rule's parameters, the rule table's columns (``rules.py``); empty: the kind has no
    rules, its genome is the weights (``static``)."""
    takes_reward: bool = False
    """Whether its ``learn(reward)`` uses the step's reward (every network takes it; the others
    ignore it)."""
    recurrent: bool = False
    """Whether its first hidden layer takes its own previous activation (``Layout.recurrent``)."""
    random_rules: bool = True
    """Whether a run's ``n_rules`` applies: K rules assigned at random from the run's seed; False:
    always one rule per connection (``abc``, as the paper's)."""
    noisy_inputs: bool = False
    """Whether a run's ``input_noise`` applies (the paper's noisy static baselines)."""

    def __post_init__(self) -> None:
        if self.random_rules and not self.columns:
            raise ValueError(f"kind {self.name!r} has no rules to assign at random")

    @property
    def has_rules(self) -> bool:
        return bool(self.columns)

    @property
    def rule_width(self) -> int | None:
        """Parameters per rule; None for a kind without rules."""
        return len(self.columns) or None

    def layout(self, obs_dim: int, hidden: tuple[int, ...], act_dim: int) -> Layout:
        """Where this kind's connections and activations live (its connection count is
        ``layout(...).n_connections``)."""
        return Layout.of(obs_dim, hidden, act_dim, self.recurrent)


RULE_KINDS: dict[str, RuleKind] = {}
"""Every registered kind by name, in registration order."""


def register(kind: RuleKind) -> RuleKind:
    """Make ``kind`` known by its name; a name is one kind only."""
    known = RULE_KINDS.get(kind.name)
    if known is not None and known != kind:
        raise ValueError(f"policy kind {kind.name!r} is registered already")
    RULE_KINDS[kind.name] = kind
    return kind


def rule_kind(name: Any) -> RuleKind:
    """The kind named ``name``, or a ValueError naming the kinds there are."""
    kind = RULE_KINDS.get(name) if isinstance(name, str) else None
    if kind is None:
        raise ConfigError(f"unknown policy kind {name!r}; expected one of {kind_names()}")
    return kind


def kind_names(where: Callable[[RuleKind], bool] | None = None) -> tuple[str, ...]:
    """The registered kinds' names, in registration order; ``where``: those it holds for."""
    return tuple(k.name for k in RULE_KINDS.values() if where is None or where(k))
