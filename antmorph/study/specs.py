"""A study task's spec as a typed value: what :mod:`antmorph.study.plan` stores in
``study_tasks.spec`` for each kind of task, and what the runner, `study show` and the ETA read.

``from_json`` takes the stored JSON object; ``to_json`` gives it back key for key, in the same
order, so ``json.dumps(spec.to_json())`` is the stored text. A spec with a key missing or one
this version does not know is refused (ValueError): it was written by another antmorph.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar, TypeVar

from antmorph.errors import ConfigError

_S = TypeVar("_S", bound="_Spec")


class _Spec:
    kind: ClassVar[str]

    @classmethod
    def from_json(cls: type[_S], data: dict[str, Any]) -> _S:
        names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
        if sorted(data) != sorted(names):
            missing = sorted(set(names) - set(data))
            unknown = sorted(set(data) - set(names))
            raise ConfigError(
                f"a {cls.kind} task's spec has keys {sorted(data)}: "
                f"missing {missing}, unknown {unknown}"
            )
        return cls(**data)

    def to_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]


@dataclass(frozen=True)
class RunTaskSpec(_Spec):
    """A run: its preset, seed, deterministic name and exact config (``RunConfig.to_dict``)."""

    kind: ClassVar[str] = "run"
    preset: str
    seed: int
    name: str
    config: dict[str, Any]

    @property
    def start_generation(self) -> int:
        """The generation its first generation here is numbered from."""
        return 0

    @property
    def generations(self) -> int:
        return self.config["generations"]


@dataclass(frozen=True)
class BranchTaskSpec(_Spec):
    """A branch of the ``parent`` task's run from its merge before ``merge_generation``, which
    left ``rules`` rules."""

    kind: ClassVar[str] = "branch"
    preset: str
    seed: int
    parent: str
    merge_generation: int
    rules: int
    name: str
    config: dict[str, Any]

    @property
    def start_generation(self) -> int:
        return self.merge_generation

    @property
    def generations(self) -> int:
        return self.config["generations"]


@dataclass(frozen=True)
class EvaluateTaskSpec(_Spec):
    """The evaluation of the ``target`` task's run (named ``run``) under ``protocol``."""

    kind: ClassVar[str] = "evaluate"
    target: str
    run: str
    protocol: str


@dataclass(frozen=True)
class ReportTaskSpec(_Spec):
    """The report under ``protocol`` into ``out`` (None: the study's report directory), with
    the figures or without."""

    kind: ClassVar[str] = "report"
    protocol: str
    out: str | None = None
    figures: bool = True

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ReportTaskSpec:
        """An older study's spec may lack ``out`` and ``figures`` (None and True then; its
        ``to_json`` then has them)."""
        return super().from_json({"out": None, "figures": True, **data})


TaskSpec = RunTaskSpec | BranchTaskSpec | EvaluateTaskSpec | ReportTaskSpec
TrainingSpec = RunTaskSpec | BranchTaskSpec

SPECS: dict[str, type[TaskSpec]] = {
    spec.kind: spec for spec in (RunTaskSpec, BranchTaskSpec, EvaluateTaskSpec, ReportTaskSpec)
}


def parse_spec(kind: str, data: dict[str, Any]) -> TaskSpec:
    """The spec of a task of ``kind`` from its stored JSON."""
    try:
        cls = SPECS[kind]
    except KeyError:
        raise ConfigError(f"unknown task kind {kind!r}") from None
    return cls.from_json(data)


def task_spec(task) -> TaskSpec:
    """A stored or planned task's spec (``task``: with ``kind`` and ``spec``)."""
    return parse_spec(task.kind, task.spec)


def training_spec(task) -> TrainingSpec:
    """A run's or branch's spec: the tasks that train a run (one of another kind is the
    caller's mistake: TypeError)."""
    spec = task_spec(task)
    if not isinstance(spec, RunTaskSpec | BranchTaskSpec):
        raise TypeError(f"a {task.kind} task trains no run")
    return spec


def training_of(task) -> TrainingSpec | None:
    """The spec of a task that trains a run (a run or a branch); None for one that scores or
    reports."""
    spec = task_spec(task)
    return spec if isinstance(spec, RunTaskSpec | BranchTaskSpec) else None


def trained_names(tasks) -> list[str]:
    """The names of the runs and branches that ``tasks`` (a study's) train, in plan order: a
    study's run is named by its plan."""
    return [spec.name for spec in map(training_of, tasks) if spec is not None]


def task_json(task, runs: dict) -> dict:
    """A stored task as `study show --json` lists it: its key, kind, state (and whether its
    holder is stale), the run it trains or scores (once that run exists), the run's progress in
    generations, its holder, attempts, dependencies, planned env steps and error. ``runs``: the
    database's run summaries by name."""
    spec = task_spec(task)
    trains = training_of(task)
    scores = spec.run if isinstance(spec, EvaluateTaskSpec) else None
    run_name = trains.name if trains is not None else scores
    summary = runs.get(run_name)
    progress = "-"
    if trains is not None and summary is not None:
        done = (summary.last_generation + 1) if summary.last_generation is not None else 0
        progress = f"{done}/{trains.generations} generations"
    elif trains is not None:
        progress = f"0/{trains.generations} generations"
    return {
        "key": task.key,
        "kind": task.kind,
        "state": task.state,
        "stale": task.stale,
        "run": run_name if summary is not None else None,
        "progress": progress,
        "holder": task.holder,
        "attempts": task.attempts,
        "depends": list(task.depends),
        "cost_steps": task.cost_steps,
        "error": task.error,
    }
