"""What differs between two runs or presets (`antmorph diff A B`), the settings that decide
results first.

Two runs pool into one Table 1 row exactly when their identities match (:mod:`identity`), so
the first question about two configs is which of those settings differ: they are listed
first, with a branch's parent model and merge point. Then the settings that decide nothing
(:data:`~antmorph.report.identity.NOT_RESULT_DECIDING`, and the preset name, which is only a
label), then, for two runs, their seeds and the software and machine each was started with;
a run resumed under other software or on another machine is mentioned (each session's record
is :func:`~antmorph.store.provenance.provenance_differences` of its start, as `antmorph show`
prints it).

A side is a run (id or name) or a preset: a name that is no run's is a preset's, and a run's
name wins over a preset's. Nothing here writes to the store.
"""

from __future__ import annotations

import difflib
import time
from dataclasses import dataclass
from typing import Any

from antmorph.evolution.config import STORED_ORDER, STORED_UNLESS_DEFAULT, RunConfig
from antmorph.evolution.presets import PRESETS
from antmorph.report.identity import NOT_RESULT_DECIDING, IdentityResolver, ModelIdentity
from antmorph.store import (
    ProvenanceRecord,
    RunInfo,
    RunStatus,
    RunStore,
    UnknownRunError,
    config_hash,
)
from antmorph.store.provenance import (
    MACHINE_KEYS,
    comparable,
    provenance_differences,
    source_commit,
)
from antmorph.text import command, is_id, run_ref, shown


@dataclass(frozen=True)
class Difference:
    """One setting whose value differs: ``a`` and ``b`` as stored (JSON values; ``None`` where
    a side does not have the setting, or it is unset)."""

    setting: str
    a: Any
    b: Any

    def to_json(self) -> dict[str, Any]:
        return {"setting": self.setting, "a": self.a, "b": self.b}


@dataclass(frozen=True)
class Side:
    """A or B: a stored run, or a preset (``run`` None) as an unchanged `antmorph run --preset`
    would store it."""

    ref: str  # as typed
    kind: str  # "run" or "preset"
    name: str
    run: RunInfo | None
    identity: ModelIdentity
    config: dict[str, Any]  # every setting, normalised through RunConfig where it reads
    history: tuple[ProvenanceRecord, ...] = ()  # each start, branch and resume, oldest first
    parent: str | None = None  # a branch's parent: "run 3 'mine'", or "a deleted run"

    @property
    def stored_run(self) -> RunInfo:
        """The run of a run side (what only a comparison of two runs reads)."""
        assert self.run is not None, f"{self.ref} is a preset, not a stored run"
        return self.run

    @property
    def also_a_preset(self) -> bool:
        """A run whose name is a preset's too: the run is meant (say so)."""
        return self.run is not None and self.name in PRESETS

    def describe(self) -> str:
        """One line: what this side is, and its model."""
        model = f"model {self.identity.short} ({self.identity.label})"
        if self.run is None:
            return f"preset {self.name}: {model}"
        run = self.run
        what = [f"preset {run.preset or '-'}", f"seed {run.seed}", run.state]
        if run.branched_from_merge_id is not None:
            what.append(f"branch of {self.parent} at merge event {run.branched_from_merge_id}")
        elif run.parent_run_id is not None:  # branch --from-generation: its branch session says
            first = next((r.generation for r in self.history if r.kind == "branch"), None)
            after = "" if first is None else f" after generation {first - 1}"
            what.append(f"branch of {self.parent}{after}")
        if self.also_a_preset:
            what.append("the run, not the preset of that name")
        return f"run {run.id} {shown(run.name)} ({', '.join(what)}): {model}"

    def to_json(self) -> dict[str, Any]:
        run = self.run
        return {
            "ref": self.ref,
            "kind": self.kind,
            "id": None if run is None else run.id,
            "name": self.name,
            "preset": self.name if run is None else run.preset,
            "seed": None if run is None else run.seed,
            "state": None if run is None else run.state,
            "parent_run_id": None if run is None else run.parent_run_id,
            "branched_from_merge_id": None if run is None else run.branched_from_merge_id,
            "model": {
                "key": self.identity.key,
                "short": self.identity.short,
                "label": self.identity.label,
            },
        }


@dataclass(frozen=True)
class Resumed:
    """A later session of a side's run (a resume) that ran under other software or on another
    machine than the run's first session: one line per change."""

    side: str  # "a" or "b"
    kind: str
    generation: int
    at: float
    changes: tuple[str, ...]

    def describe(self, who: Side) -> str:
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(self.at))
        return (
            f"{self.side.upper()} (run {who.stored_run.id} {shown(who.name)}): its {self.kind} at "
            f"generation {self.generation} ({when}) ran under other software or another machine "
            f"than its start: {'; '.join(self.changes)}"
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "side": self.side,
            "kind": self.kind,
            "generation": self.generation,
            "at": self.at,
            "changes": list(self.changes),
        }


@dataclass(frozen=True)
class ConfigDiff:
    """What differs between A and B, in the order a reader needs it."""

    a: Side
    b: Side
    deciding: tuple[Difference, ...]  # the model's identity: its settings, a branch's parent
    other: tuple[Difference, ...]  # settings that change no result; the preset label
    seed: tuple[Difference, ...]  # two runs only: their seeds, when they differ
    provenance: tuple[Difference, ...]  # two runs only: their first sessions' software, machine
    resumed: tuple[Resumed, ...]  # a later session of either run under other software

    @property
    def same_model(self) -> bool:
        """Whether runs of A and B pool into one Table 1 row (one identity key)."""
        return self.a.identity.key == self.b.identity.key

    @property
    def same_side(self) -> bool:
        """A and B are one run, or one preset."""
        a, b = self.a, self.b
        if a.run is not None or b.run is not None:
            return a.run is not None and b.run is not None and a.run.id == b.run.id
        return a.name == b.name

    @property
    def differs(self) -> bool:
        return bool(self.deciding or self.other or self.seed or self.provenance)

    def groups(self) -> list[tuple[str, tuple[Difference, ...]]]:
        """(title, differences) of each group that has any, in reading order."""
        groups = [
            ("deciding results: the model", self.deciding),
            ("deciding nothing", self.other),
            ("the runs: seed, software and machine of their start", self.seed + self.provenance),
        ]
        return [(title, rows) for title, rows in groups if rows]

    def verdict(self) -> str:
        """Whether A and B are one model, in a sentence."""
        a, b = self.a.identity, self.b.identity
        if self.same_model:
            model = f"model {a.short} ({a.label})"
            if not self.differs:
                same = "alike" if not self.same_side else f"the same {self.a.kind}"
                return f"no differences: A and B are {same}; {model}, one Table 1 row"
            return (
                f"same {model}: every setting that decides results is equal, so their runs "
                "pool into one Table 1 row"
            )
        return (
            f"different models: A is {a.short} ({a.label}), B is {b.short} ({b.label}); their "
            "runs are two Table 1 rows"
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "sides": {"a": self.a.to_json(), "b": self.b.to_json()},
            "same_model": self.same_model,
            "differs": self.differs,
            "deciding": [d.to_json() for d in self.deciding],
            "other": [d.to_json() for d in self.other],
            "seed": [d.to_json() for d in self.seed],
            "provenance": [d.to_json() for d in self.provenance],
            "resumed": [r.to_json() for r in self.resumed],
        }


def diff_configs(store: RunStore | None, a: str, b: str) -> ConfigDiff:
    """A and B as typed (a run's id or name, or a preset's name) compared. ``store`` None: no
    database, so both must be presets. Call it inside ``store.reading()`` for one snapshot."""
    resolver = None if store is None else IdentityResolver(store)
    first, second = _side(store, resolver, a, "A"), _side(store, resolver, b, "B")
    both_runs = first.run is not None and second.run is not None
    return ConfigDiff(
        first,
        second,
        deciding=tuple(_branch_differences(first, second) + _deciding_differences(first, second)),
        other=tuple(_other_differences(first, second)),
        seed=tuple(_seed_difference(first, second)) if both_runs else (),
        provenance=tuple(_provenance_differences(first, second)) if both_runs else (),
        resumed=tuple(_resumed(first, "a") + _resumed(second, "b")),
    )


# -- the sides ------------------------------------------------------------------------------------


def _side(store: RunStore | None, resolver: IdentityResolver | None, ref: str, which: str) -> Side:
    """The run ``ref`` names, else the preset; a one-line UnknownRunError for neither."""
    key = run_ref(ref)
    if store is None:  # no database to look in: presets only
        if ref not in PRESETS:
            raise UnknownRunError(f"{which}: {shown(ref)} is no preset{_close_presets(ref)}")
        return _preset_side(ref)
    try:
        run = store.get_run(key)
    except UnknownRunError as error:
        if is_id(ref) or ref not in PRESETS:
            raise UnknownRunError(f"{which}: {error}{_no_preset(ref)}") from None
        return _preset_side(ref)
    assert resolver is not None  # given with the store
    return Side(
        ref,
        "run",
        run.name,
        run,
        identity=resolver(run),
        config=_full(run.config),
        history=tuple(store.provenance_history(run.id)),
        parent=_parent(store, run),
    )


def _preset_side(name: str) -> Side:
    config = PRESETS[name].to_dict()
    identity = IdentityResolver(None)(_unchanged_run(name, config))  # not a branch: no store
    return Side(name, "preset", name, None, identity=identity, config=config)


def _unchanged_run(preset: str, config: dict[str, Any]) -> RunInfo:
    """The run an unchanged ``antmorph run --preset PRESET`` would store, as far as a model's
    identity reads it (its config and preset; no parent): so that a preset's model is exactly
    its runs' model, by the one definition in :mod:`identity`."""
    return RunInfo(
        id=0,
        name=preset,
        preset=preset,
        config=config,
        config_hash=config_hash(config),
        seed=0,
        status=RunStatus.FINISHED,
        created_at=0.0,
        started_at=0.0,
        ended_at=None,
        heartbeat_at=0.0,
        provenance={},
        parent_run_id=None,
        branched_from_merge_id=None,
        is_stale=False,
    )


def _parent(store: RunStore, run: RunInfo) -> str | None:
    if run.parent_run_id is None:
        return None if run.branched_from_merge_id is None else "a deleted run"
    try:
        parent = store.get_run(run.parent_run_id, readable=False)
    except UnknownRunError:
        return "a deleted run"
    return f"run {parent.id} {shown(parent.name)}"


def _no_preset(ref: str) -> str:
    if is_id(ref):
        return ""
    return f"; nor is it a preset{_close_presets(ref)}"


def _close_presets(ref: str) -> str:
    close = difflib.get_close_matches(ref, list(PRESETS), n=3)
    maybe = f"did you mean {', '.join(close)}? " if close else ""
    return f" ({maybe}`{command('presets', database=None)}` lists them)"


def _full(config: dict[str, Any]) -> dict[str, Any]:
    """Every setting's value (a config stored before a field existed has its default); a config
    this antmorph cannot read, as stored (as :func:`identity.deciding_config` takes it)."""
    try:
        return RunConfig.from_dict(config).to_dict()
    except (TypeError, ValueError):
        return dict(config)


# -- the differences ------------------------------------------------------------------------------


def _in_stored_order(names) -> list[str]:
    order = {name: i for i, name in enumerate(STORED_ORDER)}
    return sorted(names, key=lambda name: (order.get(name, len(order)), name))


def _changed(names, a: dict[str, Any], b: dict[str, Any]) -> list[Difference]:
    """Settings whose values differ; one stored only away from its default (``optimizer``) is its
    default where absent."""

    def value(config: dict[str, Any], name: str) -> Any:
        return config.get(name, STORED_UNLESS_DEFAULT.get(name))

    return [
        Difference(name, value(a, name), value(b, name))
        for name in _in_stored_order(names)
        if value(a, name) != value(b, name)
        or ((name in a) != (name in b) and name not in STORED_UNLESS_DEFAULT)
    ]


def _deciding_differences(a: Side, b: Side) -> list[Difference]:
    first, second = a.identity.config, b.identity.config
    return _changed(first.keys() | second.keys(), first, second)


def _branch_differences(a: Side, b: Side) -> list[Difference]:
    """A branch's identity is its parent's model and the merge it starts from too."""
    first, second = _branch_point(a), _branch_point(b)
    return [
        Difference(name, first.get(name), second.get(name))
        for name in ("parent model", "branch point")
        if first.get(name) != second.get(name)
    ]


def _branch_point(side: Side) -> dict[str, Any]:
    branch = side.identity.branch
    if branch is None:
        return {}
    parent_key, generation, rules = branch
    if not parent_key:  # the parent is gone: the merge event id is all that is left of it
        return {"parent model": "deleted", "branch point": {"merge event": generation}}
    return {
        "parent model": parent_key[:8],
        "branch point": {"after generation": generation, "rules": rules},
    }


def _other_differences(a: Side, b: Side) -> list[Difference]:
    found = _changed(NOT_RESULT_DECIDING, a.config, b.config)
    preset_a = a.name if a.run is None else a.run.preset
    preset_b = b.name if b.run is None else b.run.preset
    if preset_a != preset_b:
        found.insert(0, Difference("preset", preset_a, preset_b))
    return found


def _seed_difference(a: Side, b: Side) -> list[Difference]:
    seed_a, seed_b = a.stored_run.seed, b.stored_run.seed
    return [] if seed_a == seed_b else [Difference("seed", seed_a, seed_b)]


def _first(side: Side) -> dict[str, Any]:
    """The provenance of the run's first session (its start or branch), its paths as this
    install records them (:func:`~antmorph.store.provenance.comparable`)."""
    if side.history:
        return comparable(dict(side.history[0].provenance or {}))
    return comparable(dict(side.stored_run.provenance or {}))  # no history kept: the run's own


def _provenance_differences(a: Side, b: Side) -> list[Difference]:
    """What the two runs' first sessions ran on, where it differs: package versions (those both
    recorded: an older antmorph tracked fewer), then what
    :func:`~antmorph.store.provenance.provenance_differences` compares besides (host, platform,
    interpreter, thread settings, source commit), and the CPU model."""
    first, second = _first(a), _first(b)
    versions_a, versions_b = first.get("versions") or {}, second.get("versions") or {}
    found = [
        Difference(name, versions_a[name], versions_b[name])
        for name in versions_a
        if name in versions_b and versions_a[name] != versions_b[name]
    ]
    found += _changed_keys(MACHINE_KEYS, first, second)
    threads_a, threads_b = first.get("thread_env") or {}, second.get("thread_env") or {}
    found += _changed_keys(sorted(threads_a.keys() | threads_b.keys()), threads_a, threads_b)
    if source_commit(first) != source_commit(second):
        found.append(Difference("source", source_commit(first), source_commit(second)))
    cpu_a, cpu_b = (first.get("cpu") or {}).get("model"), (second.get("cpu") or {}).get("model")
    if cpu_a != cpu_b:
        found.append(Difference("CPU", cpu_a, cpu_b))
    return found


def _changed_keys(keys, a: dict[str, Any], b: dict[str, Any]) -> list[Difference]:
    return [Difference(key, a.get(key), b.get(key)) for key in keys if a.get(key) != b.get(key)]


def _resumed(side: Side, which: str) -> list[Resumed]:
    """Each later session of the run whose software or machine is not its first session's."""
    if len(side.history) < 2:
        return []
    start = side.history[0].provenance or {}
    found = []
    for record in side.history[1:]:
        changes = provenance_differences(start, record.provenance or {})
        if changes:
            found.append(Resumed(which, record.kind, record.generation, record.at, tuple(changes)))
    return found
