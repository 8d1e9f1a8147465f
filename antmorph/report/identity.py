"""Which runs are the same model: one Table 1 row is a set of runs that share every setting
that decides results.

The identity of a run is its stored config, normalised through :class:`RunConfig` (so a config
written before a field existed equals one with that field's default), without the settings that
decide nothing: its description and how often snapshots are kept. The seed is not part of it: the
runs of a model differ by seed. A branch is its parent's identity, the merge it starts from
(generation and rule count) and its own settings. A branch from a generation whose settings decide
that generation's state as its parent's do (``loop.same_until``: it changed only its length and
later merges) stores what a run of its config from scratch stores, and is that model; any other is
its parent's identity, the generation and rule count it starts from, and its settings. The preset
name is only a label. A policy from elsewhere is its policy (its content hash, or where a
function is imported from) and the port it was played on, never its name
(:func:`antmorph.evolution.external.identity`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

from antmorph.evolution import external
from antmorph.evolution.config import STORED_UNLESS_DEFAULT, RunConfig
from antmorph.evolution.presets import PRESETS
from antmorph.store import RunInfo, RunStore
from antmorph.text import plural

NOT_RESULT_DECIDING = ("description", "checkpoint_every", *external.NOT_DECIDING)
"""Config fields that change no stored result: left out of a model's identity."""


@dataclass(frozen=True)
class ModelIdentity:
    """``key``: a hash of everything that decides results; ``base``: the preset (or, for a
    branch, its rule count and its parent's preset) that labels start from."""

    key: str
    base: str
    config: dict[str, Any]
    default: dict[str, Any] | None  # the deciding config of the preset, if there is one
    branch: tuple[str, int, int] | None = None  # (parent key, merge generation, rules after)

    @property
    def short(self) -> str:
        return self.key[:8]

    @property
    def label(self) -> str:
        """The base, starred when its settings are not the preset's own."""
        customised = self.default is not None and self.config != self.default
        return f"{self.base}*" if customised else self.base


def deciding_config(config: dict[str, Any]) -> dict[str, Any]:
    """The config as every field's value, minus what decides nothing."""
    try:
        full = RunConfig.from_dict(config).to_dict()
    except (TypeError, ValueError):  # a config this antmorph cannot read: compare it as stored
        full = dict(config)
    return {k: v for k, v in sorted(full.items()) if k not in NOT_RESULT_DECIDING}


class IdentityResolver:
    """Identities of runs, parents looked up once (a branch's identity includes its parent's)."""

    def __init__(self, store: RunStore | None) -> None:
        self.store = store  # None: no run of a branch to look up (a preset's unchanged run)
        self._cache: dict[int, ModelIdentity] = {}

    def __call__(self, run: RunInfo) -> ModelIdentity:
        if run.id not in self._cache:
            self._cache[run.id] = self._identity(run)
        return self._cache[run.id]

    def _identity(self, run: RunInfo) -> ModelIdentity:
        config = deciding_config(run.config)
        if external.is_external(run.config):  # its policy and port, as the scoring finds it
            config = external.identity(run.config)
        name = run.preset
        preset = PRESETS.get(name) if name else None
        default = None if preset is None else deciding_config(preset.to_dict())
        base = name if preset is not None and name else f"{config.get('model', '?')} (no preset)"
        if external.is_external(run.config):
            kind = "baseline" if external.is_baseline(run.config) else "external"
            base = f"{external.external_name(run.config)} ({kind})"
        branch = None
        if run.branched_from_merge_id is not None:
            event = self._merge_event(run)
            if event is not None:
                parent = self(self._stored().get_run(event.run_id))
                branch = (parent.key, event.generation, event.rules_after)
                base = f"{plural(event.rules_after, 'rule')} of {parent.label}"
                default = None  # a branch's settings follow its parent's, shown by the base
            else:  # the parent is gone: the merge event id is all that is left of it
                branch = ("", run.branched_from_merge_id, 0)
                base = f"branch of merge {run.branched_from_merge_id} · {base}"
        elif run.parent_run_id is not None:  # a branch from a generation
            continued = self._continued(run)
            if continued is not None:
                branch, parent_label = continued
                base = f"{parent_label} continued after generation {branch[1]}"
                default = None  # a branch's settings follow its parent's, shown by the base
        payload = json.dumps({"config": config, "branch": branch}, sort_keys=True)
        key = hashlib.sha256(payload.encode()).hexdigest()
        return ModelIdentity(key, base, config, default, branch)

    def _continued(self, run: RunInfo) -> tuple[tuple[str, int, int], str] | None:
        """For a branch from a generation that is not the model of its own config, its branch
        (its parent's key, the generation and the rules in force there) and its parent's label;
        ``None`` for one that is: its parent is a model of its own config, and every setting
        that decides that generation is its parent's."""
        from antmorph.evolution.loop import same_until

        lineage = self._stored().lineage(run.id)
        generation = lineage.branched_after
        if not lineage.ancestors or generation is None:  # only a hand edit gets here
            return ("", -1, 0), f"run {run.parent_run_id}"
        parent = lineage.ancestors[0]
        identity = self(parent)
        try:
            parent_config = RunConfig.from_dict(parent.config)
            exact = identity.branch is None and same_until(
                parent_config, RunConfig.from_dict(run.config), generation
            )
            rules = parent_config.policy_spec(parent.seed).n_rules or 0
        except (TypeError, ValueError):  # a config this antmorph cannot read
            exact, rules = False, 0
        return None if exact else ((identity.key, generation, rules), identity.label)

    def _stored(self) -> RunStore:
        assert self.store is not None, "a branch is looked up in its store"
        return self.store

    def _merge_event(self, run: RunInfo):
        parent_id = run.parent_run_id
        if parent_id is None:
            return None
        try:
            events = self._stored().merge_events(parent_id)
        except Exception:  # noqa: BLE001 — a parent deleted under us reads as gone
            return None
        return next((e for e in events if e.id == run.branched_from_merge_id), None)


ALWAYS_NAMED = {"optimizer": "openes"}
"""Settings every label names where they are not this value (``demo* · optimizer=cma``): what
a model is is then read from its label alone, whichever models stand beside it."""


def labels(identities: list[ModelIdentity]) -> dict[str, str]:
    """key → what a reader sees: the label and the :data:`ALWAYS_NAMED` settings away from their
    usual value, then the settings that tell apart models of the same label (``demo* · 12 gen``
    vs ``demo* · 50 gen``), then the short hash if that is not enough. A star marks settings
    that are not the preset's own; `antmorph show` lists them."""
    unique = list({i.key: i for i in identities}.values())
    groups: dict[str, list[ModelIdentity]] = {}
    for identity in unique:
        named_always = [
            _setting(k, _value(identity.config, k))
            for k, usual in ALWAYS_NAMED.items()
            if _value(identity.config, k) != usual
        ]
        groups.setdefault(" · ".join([identity.label, *named_always]), []).append(identity)
    named: dict[str, str] = {}
    for label, members in groups.items():
        if len(members) == 1:
            named[members[0].key] = label
            continue
        fields = sorted(
            {
                k
                for m in members
                for k in m.config
                if len({_show(_value(n.config, k)) for n in members}) > 1
            }
        )
        for m in members:
            parts = [_setting(k, _value(m.config, k)) for k in fields]
            if m.branch is not None and not parts:
                parts = [f"merge at {m.branch[1] + 1}"]
            named[m.key] = " · ".join([label, *parts])
    counts: dict[str, int] = {}
    for label in named.values():
        counts[label] = counts.get(label, 0) + 1
    return {
        key: label if counts[label] == 1 else f"{label} #{key[:8]}" for key, label in named.items()
    }


def _value(config: dict[str, Any], key: str) -> Any:
    """A setting of a deciding config; one stored only away from its default (``optimizer``)
    is its default where absent."""
    return config.get(key, STORED_UNLESS_DEFAULT.get(key))


def _setting(key: str, value: Any) -> str:
    if key == "generations":
        return f"{value} gen"
    if key == "port_version":
        return f"port {value}"
    return f"{key}={_show(value)}"


def _show(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(map(str, value)) or "none"
    return str(value)
