"""``RunConfig``: everything that decides a run's results apart from its seed, validated.

It is stored with the run (as JSON, :meth:`RunConfig.to_dict`) and hashed; the named configs
are :mod:`antmorph.evolution.presets`, and options of ``antmorph run`` override single fields
(:func:`configure`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from antmorph.env.morphology import PORT_VERSION, by_name, check_port_version
from antmorph.errors import ConfigError, option
from antmorph.evolution import optimizers
from antmorph.evolution.es import ESSettings
from antmorph.evolution.protocols import get_protocol
from antmorph.policies import PolicySpec
from antmorph.policies.kinds import RULE_KINDS, kind_names
from antmorph.policies.spec import ACT_DIM, OBS_DIM, PAPER_HIDDEN
from antmorph.text import MAX_COUNT, plural, shown

MAX_HIDDEN_UNITS, MAX_HIDDEN_LAYERS = 4096, 8
"""The widest hidden layer and the most hidden layers (the paper's network is 128, 64)."""


@dataclass(frozen=True)
class RunConfig:
    """A model and its ES settings (paper values as defaults)."""

    model: str  # a kind in antmorph.policies.kinds.RULE_KINDS: "static", "hebbian", "abc",
    #   "modulated" (reward-modulated ABCD rules), "recurrent" (recurrent first hidden layer)
    hidden: tuple[int, ...] = PAPER_HIDDEN
    n_rules: int | None = None  # None: one rule per connection; K: K rules, random assignment
    input_noise: float = 0.0  # σ of the observation noise in training episodes
    generations: int = 1600
    es: ESSettings = ESSettings()  # popsize, σ and learning-rate schedules (evolution/es.py)
    episode_steps: int = 1000
    merge_at: tuple[int, ...] = ()  # after how many generations the rule count is halved
    morphology: str = "standard"  # the training body
    init_std: float = 0.1  # the ES mean starts N(0, init_std²)
    fresh_es_at_merge: bool = False  # True: σ and lr back to their initial values at a merge
    checkpoint_every: int = 100  # keep an ES snapshot every this many generations
    training_protocol: str = "antbullet"  # a name in protocols.PROTOCOLS (docs/training.md)
    port_version: int = PORT_VERSION  # the port's dynamics (antmorph.env.morphology.PORT_VERSIONS)
    optimizer: str = "openes"  # a name in optimizers.OPTIMIZERS: "openes" (es.py), "cma", ...
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "merge_at", tuple(sorted(int(g) for g in self.merge_at)))
        checks = [
            (self.model in RULE_KINDS, f"unknown model {shown(self.model)}"),
            *_count_checks(self),
            (not (self.merge_at and not _has_rules(self)), f"a {self.model} network has no rules"),
            (
                all(0 < g < self.generations for g in self.merge_at),
                f"merges must fall inside the run's {plural(self.generations, 'generation')}",
            ),
            (len(set(self.merge_at)) == len(self.merge_at), "merge generations repeat"),
            *_network_checks(self),
            *_start_checks(self),
            *_optimizer_checks(self),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)
        by_name(self.morphology)  # raises on a bad body
        check_port_version(self.port_version)
        protocol = get_protocol(self.training_protocol)  # raises on an unknown protocol
        if self.episode_steps <= protocol.burn_in_steps:
            raise ConfigError(
                f"episode_steps must exceed the {protocol.name} protocol's "
                f"{protocol.burn_in_steps} burn-in steps"
            )

    def policy_spec(self, seed: int) -> PolicySpec:
        """The network at generation 0 (the random assignment is drawn from the run's seed).

        Only the settings its kind reads (``kinds.RuleKind``, :func:`applies_to`) reach the spec:
        a config stored before :func:`check_effective` with another one set keeps its network."""
        from antmorph.evolution import seeding

        kind = RULE_KINDS[self.model]
        n_rules = self.n_rules if kind.random_rules else None
        rng = None if n_rules is None else seeding.rng(seed, seeding.Purpose.INIT, 1)
        noise = self.input_noise if kind.noisy_inputs else 0.0
        return PolicySpec.of_kind(self.model, self.hidden, n_rules, rng, noise)

    def setting(self, name: str) -> Any:
        """A setting by its flat name (``popsize`` as well as ``generations``)."""
        return getattr(self.es if name in ES_SETTINGS else self, name)

    def to_dict(self) -> dict[str, Any]:
        """The canonical stored form: flat, in :data:`STORED_ORDER` (the ES settings between
        the other fields, where they stood before they became one value). Stored JSON and config
        hashes depend on it: tests/test_cli_settings.py checks it against stored configs."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "es"}
        values |= dataclasses.asdict(self.es)
        values["hidden"] = list(self.hidden)
        values["merge_at"] = list(self.merge_at)
        return {
            name: values[name]
            for name in STORED_ORDER
            if name not in STORED_UNLESS_DEFAULT or values[name] != STORED_UNLESS_DEFAULT[name]
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """A stored config. One stored before port versions existed was trained on version 1:
        it keeps replaying there."""
        unknown = set(data) - set(STORED_ORDER)
        if unknown:
            raise ConfigError(f"unknown config fields: {', '.join(sorted(unknown))}")
        return cls.of(**{"port_version": 1, **data})

    @classmethod
    def of(cls, model: str, **settings: Any) -> RunConfig:
        """A config from flat settings, as ``--set`` and the stored form name them."""
        es = {name: settings.pop(name) for name in ES_SETTINGS if name in settings}
        return cls(model, es=ESSettings(**es), **settings)

    def replace(self, **changes: Any) -> RunConfig:
        """This config with some flat settings changed (``popsize=8`` goes into ``es``)."""
        es = {name: changes.pop(name) for name in ES_SETTINGS if name in changes}
        if es:
            changes["es"] = dataclasses.replace(changes.get("es", self.es), **es)
        return dataclasses.replace(self, **changes)


ES_SETTINGS = tuple(f.name for f in dataclasses.fields(ESSettings))
"""The ES's settings, which a config keeps as one value (``config.es``) and stores flat."""

STORED_ORDER = (
    "model",
    "hidden",
    "n_rules",
    "input_noise",
    "generations",
    "popsize",
    "episode_steps",
    "merge_at",
    "morphology",
    "sigma_init",
    "sigma_decay",
    "sigma_limit",
    "learning_rate",
    "learning_rate_decay",
    "learning_rate_limit",
    "weight_decay",
    "init_std",
    "fresh_es_at_merge",
    "checkpoint_every",
    "training_protocol",
    "port_version",
    "optimizer",
    "description",
)
"""Every setting by its flat name, in the order of the stored JSON (the order the fields had
when each was a field of RunConfig): what ``--set`` and ``--config`` accept."""

STORED_UNLESS_DEFAULT = {"optimizer": "openes"}
"""Settings stored only when they differ from their default: every config stored before they
existed (and every run that leaves them alone) keeps its JSON, its hash and its model id."""


def _count_checks(config: RunConfig) -> list[tuple[bool, str]]:
    """Every count in 1 … MAX_COUNT, the message naming the setting's range (the population's
    is checked by ESSettings)."""
    counts = (("generations", 1), ("episode_steps", 1), ("checkpoint_every", 1))  # popsize: es
    return [
        (
            low <= value <= MAX_COUNT,
            f"{name.replace('_', '-')} must be {low} … {MAX_COUNT:,}, "
            f"got {shown(value)}" + (" (too large)" if value > MAX_COUNT else ""),
        )
        for name, low in counts
        for value in [getattr(config, name)]
    ]


def _network_checks(config: RunConfig) -> list[tuple[bool, str]]:
    """Layer widths a machine can hold, and no more rules than connections to follow them."""
    hidden = config.hidden
    kind = RULE_KINDS.get(config.model)  # an unknown model is refused before these
    recurrent = kind is not None and kind.recurrent
    sizes_ok = len(hidden) <= MAX_HIDDEN_LAYERS and all(1 <= h <= MAX_HIDDEN_UNITS for h in hidden)
    connections = (
        kind.layout(OBS_DIM, hidden, ACT_DIM).n_connections
        if kind is not None and sizes_ok and (hidden or not recurrent)
        else 0  # a message above says why there is no network to count
    )
    n_rules = config.n_rules
    return [
        (
            sizes_ok,
            f"hidden takes at most {MAX_HIDDEN_LAYERS} layers of 1 … {MAX_HIDDEN_UNITS:,} units, "
            f"got {shown(','.join(map(str, hidden)))}",
        ),
        (not (recurrent and not hidden), "a recurrent network needs a hidden layer"),
        (
            n_rules is None or 1 <= n_rules <= connections,
            f"n_rules must be 1 … {connections:,} (the network's connections) or none, got "
            f"{shown(n_rules)}",
        ),
    ]


def _start_checks(config: RunConfig) -> list[tuple[bool, str]]:
    """No negative initial spread or observation noise (the ES's own settings check
    themselves, :class:`~antmorph.evolution.es.ESSettings`)."""

    def check(name: str) -> tuple[bool, str]:
        value = getattr(config, name)
        ok = isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
        return ok, f"{name} must be >= 0, got {shown(value)}"

    return [check("init_std"), check("input_noise")]


def _optimizer_checks(config: RunConfig) -> list[tuple[bool, str]]:
    """A registered optimizer, and no setting it would silently ignore where it says so
    (CMA-ES's ``weight_decay``; the σ and learning-rate schedules, which every config has, it
    ignores: docs/models.md)."""
    return optimizers.problems(config.optimizer, config.es)


def _has_rules(config: RunConfig) -> bool:
    kind = RULE_KINDS.get(config.model)
    return kind is None or kind.has_rules  # an unknown model is refused by its own check


def applies_to() -> dict[str, tuple[str, ...]]:
    """The settings only some models read (:meth:`RunConfig.policy_spec`, the merge), from the
    kinds' records: a static network has no rules to count or merge, an ``abc`` network has one
    rule per connection, and only the static network is trained on noisy observations (the
    paper's noisy baselines)."""
    return {
        "n_rules": kind_names(lambda kind: kind.random_rules),
        "input_noise": kind_names(lambda kind: kind.noisy_inputs),
        "fresh_es_at_merge": kind_names(lambda kind: kind.has_rules),
    }


def check_effective(config: RunConfig) -> RunConfig:
    """``config``, unless it sets a setting its model never reads to other than its default:
    that would be stored, hashed and shown as if it changed the run, and change nothing.

    A new config is checked (:func:`configure`: ``run --set``, ``--config``, ``Client.train``,
    ``study create --set``; a branch's ``--set``), a stored one is not: a run stored before
    this check with such a setting keeps loading, and keeps its hash."""
    for name, models in applies_to().items():
        default = _DEFAULTS[name]
        value = getattr(config, name)
        if config.model not in models and value != default:
            raise ConfigError(
                f"{name}={shown(value)} has no effect on model {config.model}: it applies to "
                f"{', '.join(models)}"
            )
    return config


_DEFAULTS = {f.name: f.default for f in dataclasses.fields(RunConfig)}


def configure(
    base: RunConfig, changes: Mapping[str, Any], *, warn: Callable[[str], None] | None = None
) -> RunConfig:
    """``base`` (a preset) with ``changes``; a preset cut short loses the merges past its end.

    Only the base's merges are dropped, with a warning: merges that ``changes`` asks for and
    that fall outside the run stay an error (RunConfig refuses them), as does a setting the
    model never reads (:func:`check_effective`).
    """
    changes = dict(changes)
    generations = changes.get("generations", base.generations)
    if "merge_at" not in changes:
        kept = tuple(g for g in base.merge_at if g < generations)
        dropped = [g for g in base.merge_at if g >= generations]
        if dropped and warn is not None:
            warn(
                f"the preset's merges after {', '.join(map(str, dropped))} generations fall "
                f"outside the run's {plural(generations, 'generation')}: dropped "
                f"({option('merge_at')} sets merges)"
            )
        changes["merge_at"] = kept
    return check_effective(base.replace(**changes))
