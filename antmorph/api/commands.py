"""The work behind `antmorph run`, `evaluate` and `study create`, written once.

The command line parses its options, calls these and prints what they return; the Python API
(:class:`~antmorph.api.client.Client`) checks its arguments' types, calls the same functions
and returns what they return. So a run trained from Python and one trained by the command with
the same settings and seed store the same results, an evaluation returns the same summary as
`--json` prints, a study planned either way stores the same plan (and its report the same
default directory), and both refuse the same things with the same messages, each naming the
parameters as its caller spells them (:func:`antmorph.errors.option`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from antmorph.errors import ConfigError, option

if TYPE_CHECKING:
    from antmorph.env.morphology import Morphology
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.evaluation import EvaluationProtocol, EvaluationResult, Progress
    from antmorph.evolution.loop import Began, Listener
    from antmorph.exec.base import Executor
    from antmorph.exec.factory import Warn
    from antmorph.report.scores import RunScores
    from antmorph.store import RunInfo, RunStore
    from antmorph.study.plan import Plan
    from antmorph.study.power import PowerRow


# -- antmorph run -------------------------------------------------------------------------------


def training_config(preset: str, changes: Mapping[str, Any], *, warn: Warn) -> RunConfig:
    """The config ``antmorph run --preset PRESET`` trains: the preset's settings changed by
    ``changes`` (flat setting names, typed values); a preset cut short by ``generations`` loses
    its later merges with a warning."""
    from antmorph.evolution.config import configure
    from antmorph.evolution.presets import get_preset

    return configure(get_preset(preset), changes, warn=warn)


def train(
    store: RunStore,
    config: RunConfig,
    seed: int,
    executor: Executor,
    *,
    preset: str,
    name: str | None = None,
    listener: Listener | None = None,
    close_executor: bool = False,
    began: Began | None = None,
) -> RunInfo:
    """Create a run of ``config`` and evolve it to its end; the run as its last commit left it
    (renamed meanwhile, it has its new name). Without a ``name``: ``PRESET-sSEED``."""
    from antmorph.evolution import loop

    ended: list[RunInfo] = []
    loop.start(
        store,
        config,
        seed,
        executor,
        name=name,
        preset=preset,
        listener=listener,
        close_executor=close_executor,
        ended=ended.append,
        began=began,
    )
    return ended[0]


# -- antmorph evaluate --------------------------------------------------------------------------


@dataclass(frozen=True)
class Evaluated:
    """One run scored: what was played (``result``) and what it scores under ``protocol``."""

    run: RunInfo
    protocol: str
    result: EvaluationResult
    scores: RunScores

    def summary(self) -> dict[str, Any]:
        """What `antmorph evaluate --json` prints for the run: orig., novel and worst-body
        scores, per-body means, the episodes stored and those this call added."""
        from antmorph.report.tables import run_json

        return run_json(self.scores) | {"protocol": self.protocol, "added": self.result.added}


def runs_to_evaluate(
    store: RunStore, refs: Sequence[int | str], generation: int | None
) -> list[RunInfo]:
    """The runs ``refs`` name, each refusal (no such run, one still training without a kept
    ``generation``, an external model) made before any episode plays."""
    from antmorph.evolution.evaluation import scored_checkpoint

    if not refs:
        raise ConfigError("give a run to score")
    runs = [store.get_run(ref) for ref in refs]
    for run in runs:
        scored_checkpoint(store, run, generation)
    return runs


def evaluate(
    store: RunStore,
    run: RunInfo,
    executor: Executor,
    protocol: EvaluationProtocol,
    *,
    generation: int | None = None,
    progress: Progress | None = None,
    warn: Warn,
) -> Evaluated:
    """Score the ES mean of ``run`` (of its checkpoint kept after ``generation``) under
    ``protocol``, playing only the episodes not stored yet, one commit per chunk."""
    from antmorph.evolution.evaluation import evaluate_run, is_training
    from antmorph.report.scores import run_scores

    if is_training(run):
        warn(
            f"run {run.id} ({run.name}) is still training: scoring the ES mean of generation "
            f"{generation}, a checkpoint it keeps for good"
        )
    result = evaluate_run(
        store, run.id, executor, protocol, progress=progress, generation=generation
    )
    scored = store.get_run(run.id)  # as the evaluation's last commit left it
    return Evaluated(
        scored, protocol.name, result, run_scores(store, scored, protocol, result.checkpoint)
    )


# -- antmorph study create ----------------------------------------------------------------------


@dataclass(frozen=True)
class PlannedStudy:
    """A study's plan, not stored yet, and the protocol it scores under; ``power``: the pilot's
    comparison that set the seed count, where ``seeds="auto"`` asked the pilot, and ``beyond``
    how many of its comparisons no study could power."""

    plan: Plan
    protocol: EvaluationProtocol
    power: PowerRow | None = None
    beyond: int = 0

    @property
    def report_dir(self) -> str:
        return str(self.plan.settings["report_dir"])


def default_report_dir(name: str) -> Path:
    """Where a study's report goes unless told: ``./NAME-report``, made absolute at creation
    (a study run from another directory writes to the same place)."""
    return Path(f"{name}-report").resolve()


def plan_study(
    protocols: Any,
    name: str,
    scale: str,
    *,
    seeds: int | Sequence[int] | Literal["auto"] | None = None,
    pilot: RunStore | None = None,
    models: Sequence[str] | None = None,
    protocol: str | None = None,
    bodies: Sequence[Morphology] | None = None,
    episodes: int | None = None,
    episode_steps: int | None = None,
    settings: Mapping[str, Any] | None = None,
    merge_at: tuple[int, ...] | None = None,
    branches: int | None = None,
    report_dir: str | os.PathLike[str] | None = None,
    figures: bool = True,
    primary: str | None = None,
    grid: Mapping[str, Sequence[Any]] | None = None,
) -> PlannedStudy:
    """The plan of study ``name`` at ``scale``, every value checked and nothing stored: then
    :func:`~antmorph.study.plan.store_plan` stores it (the command line opens, and so creates,
    the database only then). ``protocols``: where stored protocols are looked up (a RunStore;
    anything with ``protocols()`` where there is no database yet).

    ``seeds``: a count (5: seeds 0-4), a list, ``"auto"`` with ``pilot`` (a store of evaluated
    runs, opened by the caller to be only read: as many seeds as its comparisons, the declared
    ones if any, need for 80% power), or None (the scale's); ``settings``: typed
    settings of every run over the scale's; ``report_dir``: default ``./NAME-report``."""
    from antmorph.evolution.presets import get_preset
    from antmorph.report.primary import parse_primaries
    from antmorph.study import build_plan, get_scale
    from antmorph.study.plan import MAX_SEEDS, check_report_dir, study_protocol

    if report_dir is not None and not str(report_dir).strip():
        raise ConfigError(f"{option('report_dir')} is empty: give a directory, e.g. ./quick-report")
    chosen_scale = get_scale(scale)
    declared = None if primary is None else parse_primaries(primary)
    if (seeds == "auto") != (pilot is not None):
        raise ConfigError(
            f"{option('seeds')} auto and {option('pilot')} go together: the pilot says how many "
            "seeds"
        )
    overrides = dict(settings or {})
    if "merge_at" in overrides:
        raise ConfigError(
            f"merge_at is set by {option('merge_at')}, not {option('settings')} (it applies to "
            "the models that merge)"
        )
    model_list = list(chosen_scale.models if models is None else models)
    for model in model_list:
        get_preset(model)  # one line naming the presets
    chosen = study_protocol(
        protocols, chosen_scale, protocol, bodies=bodies, episodes=episodes, steps=episode_steps
    )
    power, beyond = None, 0
    if seeds == "auto":
        from antmorph.study.power import power_from_pilot, seeds_needed

        assert pilot is not None
        rows = power_from_pilot(pilot, chosen.name, primary=declared or ())
        power, beyond = seeds_needed(rows), sum(row.seeds_observed is None for row in rows)
        assert power.seeds_observed is not None  # seeds_needed picks a comparison within reach
        seed_list = list(range(power.seeds_observed))
    elif seeds is None:
        seed_list = list(range(chosen_scale.seeds))
    elif isinstance(seeds, int):
        if not 1 <= seeds <= MAX_SEEDS:
            raise ConfigError(
                f"{option('seeds')} {seeds}: a study has 1 … {MAX_SEEDS:,} seeds (a count such "
                "as 5, or a list such as 0,1,2)"
            )
        seed_list = list(range(seeds))
    else:
        seed_list = list(seeds)
    out = default_report_dir(name) if report_dir is None else Path(report_dir).resolve()
    plan = build_plan(
        name,
        chosen_scale,
        seeds=seed_list,
        models=model_list,
        protocol=chosen,
        overrides=overrides,
        merge_at=merge_at,
        branches=branches,
        report_dir=str(out),
        figures=figures,
        primary=declared,
        grid=grid,
    )
    check_report_dir(
        out, option("report_dir") if report_dir is not None else "the report directory"
    )
    return PlannedStudy(plan, chosen, power, beyond)
