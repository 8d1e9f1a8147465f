"""The paper's models as named run configurations, and a demo that finishes in minutes.

A ``RunConfig`` is everything that decides a run's results apart from its seed; it is stored
with the run (as JSON) and hashed. Options of ``antmorph run`` override single fields.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from antmorph.env.morphology import PORT_VERSION, by_name, check_port_version
from antmorph.evolution.protocols import HML, get_protocol
from antmorph.policies import PolicySpec
from antmorph.policies.spec import ACT_DIM, OBS_DIM, PAPER_HIDDEN, SMALL_HIDDEN
from antmorph.text import parse_float, parse_int, plural, shown

PAPER_MERGES = (600, 800, 1000, 1200, 1400)
"""Evolve & Merge: merge after 600 generations, then every 200 (12,288 → … → 384 rules)."""

MAX_COUNT = 1_000_000
"""Most generations, population, episode steps or checkpoint interval a run may ask for: 625 ×
the paper's generations, 2,000 × its population, 1,000 × its episodes. A larger count is a typo
(or a run that could never end), refused before anything starts."""

MAX_HIDDEN_UNITS, MAX_HIDDEN_LAYERS = 4096, 8
"""The widest hidden layer and the most hidden layers (the paper's network is 128, 64)."""


@dataclass(frozen=True)
class RunConfig:
    """A model and its ES settings (paper values as defaults)."""

    model: str  # "static", "hebbian" or "abc"
    hidden: tuple[int, ...] = PAPER_HIDDEN
    n_rules: int | None = None  # None: one rule per connection; K: K rules, random assignment
    input_noise: float = 0.0  # σ of the observation noise in training episodes
    generations: int = 1600
    popsize: int = 500
    episode_steps: int = 1000
    merge_at: tuple[int, ...] = ()  # after how many generations the rule count is halved
    morphology: str = "standard"  # the training body
    sigma_init: float = 0.1
    sigma_decay: float = 0.999
    sigma_limit: float = 0.01
    learning_rate: float = 0.1
    learning_rate_decay: float = 0.9999
    learning_rate_limit: float = 0.001
    weight_decay: float = 0.0
    init_std: float = 0.1  # the ES mean starts N(0, init_std²)
    fresh_es_at_merge: bool = False  # True: σ and lr back to their initial values at a merge
    checkpoint_every: int = 100  # keep an ES snapshot every this many generations
    training_protocol: str = "antbullet"  # a name in protocols.PROTOCOLS (docs/training.md)
    port_version: int = PORT_VERSION  # the port's dynamics (antmorph.env.morphology.PORT_VERSIONS)
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "merge_at", tuple(sorted(int(g) for g in self.merge_at)))
        checks = [
            (self.model in ("static", "hebbian", "abc"), f"unknown model {shown(self.model)}"),
            *_count_checks(self),
            (self.popsize % 2 == 0, f"popsize must be even (mirrored pairs), got {self.popsize}"),
            (not (self.model == "static" and self.merge_at), "a static network has no rules"),
            (all(0 < g < self.generations for g in self.merge_at),
             f"merges must fall inside the run's {plural(self.generations, 'generation')}"),
            (len(set(self.merge_at)) == len(self.merge_at), "merge generations repeat"),
            *_network_checks(self),
            *_es_checks(self),
        ]  # fmt: skip
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        by_name(self.morphology)  # raises on a bad body
        check_port_version(self.port_version)
        protocol = get_protocol(self.training_protocol)  # raises on an unknown protocol
        if self.episode_steps <= protocol.burn_in_steps:
            raise ValueError(
                f"episode-steps must exceed the {protocol.name} protocol's "
                f"{protocol.burn_in_steps} burn-in steps"
            )

    def policy_spec(self, seed: int) -> PolicySpec:
        """The network at generation 0 (the random assignment is drawn from the run's seed)."""
        from antmorph.evolution import seeding

        if self.model == "static":
            return PolicySpec.static(self.hidden, self.input_noise)
        if self.model == "abc":
            return PolicySpec.abc(self.hidden)
        if self.n_rules is None:
            return PolicySpec.hebbian_per_connection(self.hidden)
        assignment_rng = seeding.rng(seed, seeding.Purpose.INIT, 1)
        return PolicySpec.hebbian_random_rules(self.n_rules, assignment_rng, self.hidden)

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["hidden"] = list(self.hidden)
        data["merge_at"] = list(self.merge_at)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """A stored config. One stored before port versions existed was trained on version 1:
        it keeps replaying there."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown config fields: {', '.join(sorted(unknown))}")
        return cls(**{"port_version": 1, **data})

    def replace(self, **changes: Any) -> RunConfig:
        return dataclasses.replace(self, **changes)


def _count_checks(config: RunConfig) -> list[tuple[bool, str]]:
    """Every count in 1 … MAX_COUNT (popsize from 2), the message naming the setting's range."""
    counts = (("generations", 1), ("popsize", 2), ("episode_steps", 1), ("checkpoint_every", 1))
    return [
        (low <= value <= MAX_COUNT, f"{name.replace('_', '-')} must be {low} … {MAX_COUNT:,}, "
         f"got {shown(value)}" + (" (too large)" if value > MAX_COUNT else ""))
        for name, low in counts
        for value in [getattr(config, name)]
    ]  # fmt: skip


def _network_checks(config: RunConfig) -> list[tuple[bool, str]]:
    """Layer widths a machine can hold, and no more rules than connections to follow them."""
    hidden = config.hidden
    layers = (OBS_DIM, *hidden, ACT_DIM)
    connections = sum(a * b for a, b in zip(layers, layers[1:]))
    n_rules = config.n_rules
    return [
        (len(hidden) <= MAX_HIDDEN_LAYERS and all(1 <= h <= MAX_HIDDEN_UNITS for h in hidden),
         f"hidden takes at most {MAX_HIDDEN_LAYERS} layers of 1 … {MAX_HIDDEN_UNITS:,} units, "
         f"got {shown(','.join(map(str, hidden)))}"),
        (n_rules is None or 1 <= n_rules <= connections,
         f"n_rules must be 1 … {connections:,} (the network's connections) or none, got "
         f"{shown(n_rules)}"),
    ]  # fmt: skip


def _es_checks(config: RunConfig) -> list[tuple[bool, str]]:
    """OpenAI-ES's settings in the ranges where they mean something: a step size and a learning
    rate above 0, decays that shrink them (a factor in (0, 1]) to a limit between 0 and the
    start, and no negative noise, weight decay or initial spread."""

    def finite(value) -> bool:
        return isinstance(value, (int, float)) and math.isfinite(value)

    def check(name: str, ok: bool, words: str) -> tuple[bool, str]:
        value = getattr(config, name)
        return finite(value) and ok, f"{name} must be {words}, got {shown(value)}"

    c = config
    return [
        check("sigma_init", c.sigma_init > 0, "> 0"),
        check("sigma_decay", 0 < c.sigma_decay <= 1, "in (0, 1]"),
        check("sigma_limit", 0 <= c.sigma_limit <= c.sigma_init,
              f"in [0, sigma_init = {c.sigma_init:g}]"),
        check("learning_rate", c.learning_rate > 0, "> 0"),
        check("learning_rate_decay", 0 < c.learning_rate_decay <= 1, "in (0, 1]"),
        check("learning_rate_limit", 0 <= c.learning_rate_limit <= c.learning_rate,
              f"in [0, learning_rate = {c.learning_rate:g}]"),
        check("weight_decay", c.weight_decay >= 0, ">= 0"),
        check("init_std", c.init_std >= 0, ">= 0"),
        check("input_noise", c.input_noise >= 0, ">= 0"),
    ]  # fmt: skip


PRESETS: dict[str, RunConfig] = {
    "static": RunConfig("static", description="plain static network 28-128-64-8 (12,288)"),
    "small-static": RunConfig(
        "static", hidden=SMALL_HIDDEN, description="small static network 28-32-16-8 (1,536)"
    ),
    "noisy-0.05": RunConfig(
        "static", input_noise=0.05, description="static, input noise N(0, 0.05) in training"
    ),
    "noisy-0.1": RunConfig(
        "static", input_noise=0.1, description="static, input noise N(0, 0.1) in training"
    ),
    "rules-500": RunConfig(
        "hebbian", n_rules=500, description="500 ABCD rules from the start, random assignment"
    ),
    "abc": RunConfig("abc", description="ABC rule (no D, no η) per connection (36,864)"),
    "abcd": RunConfig("hebbian", description="αABCD: one ABCD rule per connection (61,440)"),
    "evolve-merge": RunConfig(
        "hebbian",
        merge_at=PAPER_MERGES,
        description="Evolve & Merge: 12,288 rules halved at 600/800/1,000/1,200/1,400",
    ),
    "demo": RunConfig(
        "hebbian",
        n_rules=1536,
        generations=30,
        popsize=40,
        episode_steps=300,
        merge_at=(10, 20),
        checkpoint_every=10,
        description="Evolve & Merge in miniature (1,536 → 768 → 384 rules), minutes on 2 cores",
    ),
}
"""The paper's models (Table 1; the 6,144 … 384-rule models are branches of evolve-merge's
merge events, `antmorph branch --from-merge`), and the demo."""

PRESETS.update(
    {
        f"{name}-{HML.name}": config.replace(
            training_protocol=HML.name,
            description=f"{config.description}; trained under the {HML.name} protocol",
        )
        for name, config in list(PRESETS.items())
    }
)
"""Every model also trained under HebbianMetaLearning's protocol (``static-hml`` …
``demo-hml``), so that a study can compare the two (docs/training.md). The protocol is the
run's ``training_protocol`` setting; these are the same configs with that one field changed."""


def get_preset(name: str) -> RunConfig:
    try:
        return PRESETS[name]
    except KeyError:
        known = ", ".join(PRESETS)
        raise ValueError(f"unknown preset {shown(name)}; choose from {known}") from None


# -- settings from the command line and config files (`antmorph run --set`, `--config`) ---------
# Generic over the dataclass's fields and type hints, so a field added to RunConfig can be set
# without touching this code.

_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")
_NONE = ("none", "null")


def setting_names() -> list[str]:
    """Every field of RunConfig, in declaration order: what `--set` and `--config` accept."""
    return [f.name for f in dataclasses.fields(RunConfig)]


def parse_setting(name: str, text: str) -> Any:
    """The value of ``name`` from command-line text: ``768``, ``0.05``, ``true``, ``64,32``,
    ``none``. An unknown name, an empty value or a value of the wrong type is a one-line
    ValueError that lists the settings, or says what the setting takes (numbers in ASCII digits:
    ``８`` is refused, not read as 8)."""
    hint = _setting_type(name)
    if not text.strip():
        raise ValueError(f"{name}= is empty: {name} takes {_describe(hint)}")
    try:
        value = _parse(text.strip(), hint)
    except ValueError:
        ascii_only = " in ASCII digits (0-9)" if _foreign_digits(text) else ""
        raise ValueError(
            f"{name}={shown(text)}: {name} takes {_describe(hint)}{ascii_only}"
        ) from None
    _check_setting(name, value)
    return value


def coerce_setting(name: str, value: Any) -> Any:
    """The value of ``name`` from a TOML file: typed already (``[64, 32]``, ``0.05``), or text
    parsed as on the command line (``"none"``)."""
    if isinstance(value, str):
        return parse_setting(name, value)
    hint = _setting_type(name)
    try:
        value = _coerce(value, hint)
    except ValueError:
        raise ValueError(f"{name} = {shown(value)}: {name} takes {_describe(hint)}") from None
    _check_setting(name, value)
    return value


def configure(
    base: RunConfig, changes: Mapping[str, Any], *, warn: Callable[[str], None] | None = None
) -> RunConfig:
    """``base`` (a preset) with ``changes``; a preset cut short loses the merges past its end.

    Only the base's merges are dropped, with a warning: merges that ``changes`` asks for and
    that fall outside the run stay an error (RunConfig refuses them).
    """
    changes = dict(changes)
    generations = changes.get("generations", base.generations)
    if "merge_at" not in changes:
        kept = tuple(g for g in base.merge_at if g < generations)
        dropped = [g for g in base.merge_at if g >= generations]
        if dropped and warn is not None:
            warn(
                f"the preset's merges after {', '.join(map(str, dropped))} generations fall "
                f"outside the run's {plural(generations, 'generation')}: dropped (--merge-at "
                "sets merges)"
            )
        changes["merge_at"] = kept
    return base.replace(**changes)


def _setting_type(name: str) -> Any:
    hints = typing.get_type_hints(RunConfig)
    if name not in hints or name not in setting_names():
        close = difflib.get_close_matches(name, setting_names(), n=1)
        maybe = f" (did you mean {close[0]}?)" if close else ""
        raise ValueError(
            f"unknown setting {shown(name)}{maybe}; settings: {', '.join(setting_names())}"
        )
    return hints[name]


def _check_setting(name: str, value: Any) -> None:
    """What the type cannot say: merges are given in order, never silently reordered."""
    if name == "merge_at" and list(value) != sorted(set(value)):
        suggestion = ",".join(map(str, sorted(set(value)))) or "none"
        raise ValueError(
            f"merge generations must increase without repeats, got "
            f"{','.join(map(str, value))}; did you mean {suggestion}?"
        )


def _foreign_digits(text: str) -> bool:
    """Whether ``text`` holds a digit of another script (``８``), which Python's int() reads."""
    return any(c.isdigit() and not c.isascii() for c in text)


def _optional(hint: Any) -> tuple[Any, bool]:
    """(the type, whether None is allowed) of ``X``, ``X | None`` or ``Optional[X]``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0], len(args) < len(typing.get_args(hint))
    return hint, False


def _parse(text: str, hint: Any) -> Any:
    inner, nullable = _optional(hint)
    if nullable and text.lower() in _NONE:
        return None
    if typing.get_origin(inner) is tuple:
        if text.lower() in _NONE:
            return ()
        element = typing.get_args(inner)[0]
        return tuple(_parse(part.strip(), element) for part in text.split(","))
    if inner is bool:
        if text.lower() not in _TRUE + _FALSE:
            raise ValueError(text)
        return text.lower() in _TRUE
    if inner is int:
        return parse_int(text)
    if inner is float:
        return parse_float(text)
    return _coerce(text, inner)


def _coerce(value: Any, hint: Any) -> Any:
    inner, nullable = _optional(hint)
    origin = typing.get_origin(inner)
    if value is None and nullable:
        return None
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(value)
        return tuple(_coerce(v, typing.get_args(inner)[0]) for v in value)
    if origin is typing.Literal:
        if value not in typing.get_args(inner):
            raise ValueError(value)
        return value
    if inner is bool:
        if not isinstance(value, bool):
            raise ValueError(value)
        return value
    if inner is int:
        if isinstance(value, (bool, float)):
            raise ValueError(value)
        return parse_int(value) if isinstance(value, str) else int(value)
    if inner is float:
        if isinstance(value, str):
            return parse_float(value)
        if isinstance(value, bool) or not math.isfinite(number := float(value)):
            raise ValueError(value)
        return number
    if inner is str:
        if not isinstance(value, str):
            raise ValueError(value)
        return value
    raise ValueError(value)  # a type this parser does not know: refuse rather than guess


def _describe(hint: Any) -> str:
    """What a setting takes, in words: 'an integer or none', 'integers like 64,32'."""
    inner, nullable = _optional(hint)
    if typing.get_origin(inner) is tuple:
        words = "integers like 64,32 (or none)" if typing.get_args(inner)[0] is int else "a list"
    elif typing.get_origin(inner) is typing.Literal:
        words = "one of " + ", ".join(map(str, typing.get_args(inner)))
    else:
        words = {int: "an integer", float: "a number", bool: "true or false", str: "text"}.get(
            inner, str(inner)
        )
    return f"{words} or none" if nullable else words
