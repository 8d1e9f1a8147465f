"""A study's tasks from its models × seeds × scale: what `antmorph study create` stores.

Every task carries what it needs to run on any machine: a run its exact config (``to_dict``) and
a deterministic name, so that a task restarted after a kill finds and resumes its own run; a
branch its parent task and merge; an evaluation its target and protocol; the report its
directory. Tasks are ordered so that the runs that gate branches start first.
"""

from __future__ import annotations

import itertools
import json
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from antmorph.errors import ConfigError, option
from antmorph.evolution.config import RunConfig, configure
from antmorph.evolution.evaluation import EvaluationProtocol
from antmorph.evolution.presets import get_preset
from antmorph.evolution.seeding import MAX_SEED
from antmorph.evolution.settings import setting_text
from antmorph.report.primary import Primary, check_sides
from antmorph.store.records import Plan, PlannedTask
from antmorph.study.scales import BRANCHED_MERGES, Scale
from antmorph.study.specs import (
    BranchTaskSpec,
    EvaluateTaskSpec,
    ReportTaskSpec,
    RunTaskSpec,
    training_spec,
)
from antmorph.text import name_problem, plural, shown

REPORT_KEY = "report"

MAX_SEEDS = 1000
"""Most seeds a study may have (the paper has 5): more is a typo for a seed list."""

NOT_GRIDDED = {
    "merge_at": f"{option('merge_at')} (it applies to the models that merge)",
    "model": option("models"),
}
"""Settings a grid does not take, and what sets them instead."""

MAX_GRID_POINTS = 1000
"""Most combinations a grid may have: more is a typo for a value list."""


def build_plan(
    name: str,
    scale: Scale,
    *,
    seeds: Sequence[int],
    models: Sequence[str],
    protocol: EvaluationProtocol,
    overrides: dict[str, Any] | None = None,
    merge_at: tuple[int, ...] | None = None,
    branches: int | None = None,
    report_dir: str | None = None,
    figures: bool = True,
    primary: Sequence[Primary] | None = None,
    grid: Mapping[str, Sequence[Any]] | None = None,
) -> Plan:
    """The plan; a ValueError names the first bad name, model, seed list or setting.

    ``branches``: from how many of each merging run's first merges to branch; None: the paper's
    four, or every merge but the last where there are fewer. More than there are is refused.
    ``primary``: the comparisons declared in advance (:mod:`antmorph.report.primary`), each
    side a model of the study or a rule count its merging models reach; stored only when given,
    so a plan without them keeps its hash.
    ``grid``: setting → its values (typed, as ``overrides``); every combination of them is a
    model of its own, for each of ``models``: its runs, branches and evaluations, a row of the
    report, named by its settings (``abcd-sigma_init=0.05-popsize=64``). Stored only when
    given, as ``primary`` is.
    """
    problem = name_problem(name, "a study name")
    if problem is not None:
        raise ConfigError(problem)
    _check_seeds(list(seeds))
    _check_unique("model", list(models))
    if not models:
        raise ConfigError("a study needs at least one model")
    overrides = dict(overrides or {})
    axes = _check_grid(grid, overrides)
    points = grid_points(axes)
    configs = {
        (model, point): _config(model, scale, {**overrides, **dict(point)}, merge_at)
        for model in models
        for point in points
    }
    _check_distinct(configs)
    first = {model: configs[model, points[0]] for model in models}  # every point merges alike
    branches = _branch_count(first, branches)
    order = sorted(models, key=lambda m: (not first[m].merge_at, list(models).index(m)))
    runs, branched, evaluations = [], [], []
    for model in order:
        for point in points:
            config, key = configs[model, point], model_key(model, point)
            for seed in seeds:
                run = _run_task(name, model, seed, config, key)
                runs.append(run)
                branched += _branch_tasks(run, config, seed, branches, key)
    for task in [*runs, *branched]:
        _check_run_name(name, training_spec(task).name)
        evaluations.append(_evaluate_task(task, protocol))
    report = PlannedTask(
        REPORT_KEY,
        "report",
        ReportTaskSpec(protocol.name, report_dir, figures).to_json(),
        0,
        tuple((task.key, None) for task in evaluations),
    )
    settings: dict[str, Any] = {
        "scale": scale.name,
        "seeds": list(seeds),
        "models": list(models),
        "protocol": protocol.name,
        "protocol_definition": protocol.definition,
        "overrides": overrides,
        "merge_at": None if merge_at is None else list(merge_at),
        "branches": branches,
        "report_dir": report_dir,
    }
    if primary:
        named = [model_key(model, point) for model in models for point in points] if axes else []
        check_sides(primary, list(models), _rule_counts(configs.values()), named)
        settings["primary"] = [p.to_json() for p in primary]
    if axes:
        settings["grid"] = {setting: list(values) for setting, values in axes}
    return Plan(name, settings, (*runs, *branched, *evaluations, report))


Point = tuple[tuple[str, Any], ...]
"""One combination of a grid: (setting, value) in the grid's order; () without a grid."""


def grid_points(axes: Sequence[tuple[str, Sequence[Any]]]) -> list[Point]:
    """Every combination of the axes' values, the first axis slowest; [()] without axes."""
    names = [setting for setting, _ in axes]
    return [tuple(zip(names, values)) for values in itertools.product(*(v for _, v in axes))]


def model_key(model: str, point: Point) -> str:
    """A model at a grid point as its tasks' keys and runs' names hold it: the preset and each
    setting (``abcd-sigma_init=0.05-popsize=64``); the preset alone without a grid."""
    return "-".join([model, *(f"{setting}={setting_text(v)}" for setting, v in point)])


def _check_grid(
    grid: Mapping[str, Sequence[Any]] | None, overrides: dict[str, Any]
) -> list[tuple[str, tuple[Any, ...]]]:
    """The grid as (setting, values) pairs: each setting one a run can take and a grid can
    vary, not also a --set, with at least one value and none twice; at most MAX_GRID_POINTS
    combinations."""
    from antmorph.report.identity import NOT_RESULT_DECIDING

    axes = []
    for setting, values in (grid or {}).items():
        if setting in NOT_GRIDDED:
            raise ConfigError(f"{option('grid')} {setting}: use {NOT_GRIDDED[setting]}")
        if setting in NOT_RESULT_DECIDING:
            raise ConfigError(
                f"{option('grid')} {setting}: {setting} decides no result, so every grid "
                "point would be the same model"
            )
        if setting in overrides:
            raise ConfigError(
                f"{setting} is both in {option('settings')} and in {option('grid')}: give it once"
            )
        values = tuple(values)
        if not values:
            raise ConfigError(
                f"{option('grid')} {setting}= has no values: give them, e.g. {setting}=A,B"
            )
        shown_values = [setting_text(v) for v in values]
        repeated = sorted({v for v in shown_values if shown_values.count(v) > 1})
        if repeated:
            raise ConfigError(
                f"{option('grid')} {setting} repeats {', '.join(repeated)}: each value once"
            )
        axes.append((setting, values))
    size = 1
    for _, values in axes:
        size *= len(values)
    if size > MAX_GRID_POINTS:
        raise ConfigError(
            f"the grid has {size:,} combinations; a study takes at most {MAX_GRID_POINTS:,}"
        )
    return axes


def _check_distinct(configs: dict[tuple[str, Point], RunConfig]) -> None:
    """Two grid points of a model that decide the same results would be one model, one row of
    the report: refused, naming them."""
    from antmorph.report.identity import deciding_config

    seen: dict[tuple[str, str], Point] = {}
    for (model, point), config in configs.items():
        identity = (model, json.dumps(deciding_config(config.to_dict()), sort_keys=True))
        if identity in seen:
            raise ConfigError(
                f"model {model}: grid points {model_key(model, seen[identity])} and "
                f"{model_key(model, point)} are the same model (the setting changes nothing "
                "it runs)"
            )
        seen[identity] = point


def _rule_counts(configs) -> set[int]:
    """Every rule count a merging model's runs and branches have: its start, halved per merge."""
    counts = set()
    for config in configs:
        if not config.merge_at:
            continue
        rules = config.policy_spec(seed=0).n_rules
        for _ in config.merge_at:
            rules = max(1, rules // 2)
            counts.add(rules)
    return counts


def _check_seeds(seeds: list) -> None:
    """At least one seed (a study of none has a report that can never be written), each a
    stored seed, no more than MAX_SEEDS."""
    if not seeds:
        raise ConfigError("a study needs at least one seed: a count such as 5, or a list 0,1,2")
    if len(seeds) > MAX_SEEDS:
        raise ConfigError(f"a study has at most {MAX_SEEDS:,} seeds, got {len(seeds):,}")
    bad = next((s for s in seeds if isinstance(s, bool) or not 0 <= s <= MAX_SEED), None)
    if bad is not None:
        raise ConfigError(f"seeds are 0 … 2**63 - 1, got {shown(bad)}")
    _check_unique("seed", seeds)


def _branch_count(configs: dict[str, RunConfig], asked: int | None) -> int:
    """The branches asked for, checked against the merges there are (never the last: its rule
    set is the run's own end); None: BRANCHED_MERGES, fewer where the schedule is shorter
    (stored as asked, so that a plan's hash stays that of the same command)."""
    merging = {model: c.merge_at for model, c in configs.items() if c.merge_at}
    available = max((len(m) - 1 for m in merging.values()), default=0)
    if asked is None or asked <= available:
        return BRANCHED_MERGES if asked is None else asked
    if not merging:
        raise ConfigError(
            f"{option('branches')} {asked}: no model of the study merges "
            f"({', '.join(configs)}), so there is nothing to branch from"
        )
    longest = max(merging.values(), key=len)
    raise ConfigError(
        f"{option('branches')} {asked}: the merging models merge {len(longest)} times (after "
        f"{', '.join(map(str, longest))} generations), so at most "
        f"{plural(available, 'branch')} (never from the last merge, whose rules are the run's "
        "own end)"
    )


def _check_run_name(study: str, run_name: str) -> None:
    """A run name the store would refuse (too long) is refused now, not by a task that fails
    forever."""
    from antmorph.store.runs import check_name

    try:
        check_name(run_name)
    except ValueError as error:
        raise ConfigError(f"study {shown(study)}: its run {shown(run_name)}: {error}") from None


def _check_unique(what: str, values: list) -> None:
    repeated = sorted({str(v) for v in values if values.count(v) > 1})
    if repeated:
        raise ConfigError(f"the {what} list repeats {', '.join(repeated)}: each {what} once")


def _config(model: str, scale: Scale, overrides: dict[str, Any], merge_at) -> RunConfig:
    """The preset at the scale: the scale's budget, the overrides, and for a model that merges,
    the scale's merge schedule (or the one asked for)."""
    base = get_preset(model)
    changes = {**scale.settings(), **overrides}
    merges = base.merge_at and (merge_at if merge_at is not None else scale.merge_at)
    changes["merge_at"] = tuple(merges or ())
    try:
        return configure(base, changes)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"model {model}: {error}") from None


def _run_task(study: str, model: str, seed: int, config: RunConfig, key: str) -> PlannedTask:
    """``key``: the model at its grid point (:func:`model_key`), in the task's key and name."""
    spec = RunTaskSpec(model, seed, f"{study}-{key}-s{seed}", config.to_dict())
    return PlannedTask(
        f"run/{key}/s{seed}", "run", spec.to_json(), _steps(config, config.generations)
    )


def _branch_tasks(
    run: PlannedTask, config: RunConfig, seed: int, limit: int, key: str
) -> list[PlannedTask]:
    """Branches from the run's merges but the last (whose rule set is the run's own end)."""
    tasks: list[PlannedTask] = []
    rules = config.policy_spec(seed).n_rules if config.model != "static" else 0
    assert rules is not None  # every model but the static one has rules
    branch_config = config.replace(merge_at=())
    for generation in config.merge_at[:-1][:limit]:
        rules = max(1, rules // 2)
        parent = training_spec(run)
        spec = BranchTaskSpec(
            parent.preset,
            seed,
            run.key,
            generation,
            rules,
            f"{parent.name}-{rules}rules",
            branch_config.to_dict(),
        )
        tasks.append(
            PlannedTask(
                f"branch/{key}/s{seed}/{rules}rules",
                "branch",
                spec.to_json(),
                _steps(config, config.generations - generation),
                ((run.key, generation),),
            )
        )
    return tasks


def _evaluate_task(target: PlannedTask, protocol: EvaluationProtocol) -> PlannedTask:
    spec = EvaluateTaskSpec(target.key, training_spec(target).name, protocol.name)
    cost = protocol.size * protocol.max_steps
    return PlannedTask(
        f"evaluate/{target.key}", "evaluate", spec.to_json(), cost, ((target.key, None),)
    )


def _steps(config: RunConfig, generations: int) -> int:
    return generations * config.es.popsize * config.episode_steps


def study_protocol(
    store,
    scale: Scale,
    name: str | None,
    *,
    bodies: Sequence | None = None,
    episodes: int | None = None,
    steps: int | None = None,
) -> EvaluationProtocol:
    """The protocol a study scores under: the scale's own without a name or options, a scale's
    protocol by name, or what :func:`~antmorph.evolution.evaluation.resolve_protocol` makes of
    a stored name or of options (``store``: where stored protocols are looked up)."""
    from antmorph.evolution.evaluation import resolve_protocol
    from antmorph.study.scales import SCALES

    own = {s.protocol.name: s.protocol for s in SCALES.values()}
    if bodies is None and episodes is None and steps is None and (name is None or name in own):
        return own[name] if name else scale.protocol
    return resolve_protocol(store, name, bodies=bodies, episodes=episodes, max_steps=steps)


def check_report_dir(directory: Path, what: str) -> None:
    """The report directory must be creatable and writable now, not when the report task
    fails at the end of a study: its nearest existing ancestor is a writable directory, and one
    made in it (and removed at once) shows that it takes new entries. Permission bits do not
    say so for root, nor on /proc or a read-only mount."""
    existing = directory
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"{what} {directory} cannot be created: {existing} is not a directory")
    verb = "written" if existing == directory else "created"
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"{what} {directory} cannot be {verb}: {existing} is not writable here")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".antmorph-check-", dir=existing))
    except OSError as error:
        reason = error.strerror or str(error)
        raise ConfigError(f"{what} {directory} cannot be {verb}: {existing}: {reason}") from None


def store_plan(
    store, plan: Plan, protocol: EvaluationProtocol, *, warn: Callable[[str], None] | None = None
) -> bool:
    """Store ``plan`` and its protocol in ``store`` (a RunStore); whether it was created. The same
    plan again changes nothing, also from another directory or with another report directory
    (its report still goes where it was created, which ``warn`` is told); another plan under an
    existing name is refused (ConfigError)."""
    from antmorph.store.studies import StudyStore

    with StudyStore(store) as studies:
        if plan.name in studies.names():
            existing = studies.get(plan.name)
            stored_dir = existing.settings.get("report_dir")
            if existing.plan_hash in (plan.hash, with_report_dir(plan, stored_dir).hash):
                if stored_dir != plan.settings.get("report_dir") and warn is not None:
                    warn(
                        f"study {plan.name} exists: its report goes to {stored_dir}, where it "
                        "was created"
                    )
                return False
            studies.create(plan)  # raises: another plan under this name
        store.define_protocol(protocol.name, protocol.definition)
        _, created = studies.create(plan)
    return created


def with_report_dir(plan: Plan, report_dir: str | None) -> Plan:
    """``plan`` with its report written to ``report_dir``: the same study (a report directory is
    where results go, not what they are)."""
    tasks = tuple(
        replace(task, spec={**task.spec, "out": report_dir})
        if task.kind == "report" and "out" in task.spec
        else task
        for task in plan.tasks
    )
    return replace(plan, settings={**plan.settings, "report_dir": report_dir}, tasks=tasks)
