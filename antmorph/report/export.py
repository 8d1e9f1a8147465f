"""Everything stored for a run, as plain JSON-able data in a stable order.

Two runs with the same config and seed export identical content once ids, names and times
are left out (``content_only=True``): that is the reproducibility check users can run.
Non-finite floats become the strings "nan", "inf" and "-inf" (JSON has no such numbers).
"""

from __future__ import annotations

import csv
import io
import json
import math
from typing import Any

import numpy as np

from antmorph.store import RunStore, RunSummary
from antmorph.store.records import seconds_per_generation
from antmorph.text import command


def _number(value: float) -> float | str:
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def _floats(array: np.ndarray) -> list:
    return [_number(v) for v in np.asarray(array, dtype=float).ravel()]


def run_summary_json(summary: RunSummary) -> dict:
    """A run as `antmorph runs --json` lists it (and ``antmorph.open(...).runs()`` frames it)."""
    run = summary.run
    return {
        "id": run.id,
        "name": run.name,
        "preset": run.preset,
        "state": run.state,
        "status": run.status.value,
        "seed": run.seed,
        "config_hash": run.config_hash,
        "generations_done": 0 if summary.last_generation is None else summary.last_generation + 1,
        "generations": run.config.get("generations"),
        "best_mean": summary.best_mean_fitness,
        "seconds_per_generation": summary.seconds_per_generation,  # while it trains
        "eta_s": summary.eta_s,
        "created_at": run.created_at,
        "started_at": run.started_at,
        "ended_at": run.ended_at,
        "heartbeat_at": run.heartbeat_at,
        "holder": run.holder,
        "parent_run_id": run.parent_run_id,
        "branched_from_merge_id": run.branched_from_merge_id,
        "tags": list(run.tags),
        "note": run.note,
    }


def show_run(store: RunStore, run_ref: int | str) -> dict:
    """What `antmorph show RUN` prints, as data (`show --json`): the run and its model, its
    lineage, config, last generation, kept checkpoints, merge events, evaluation batches and
    every stint's provenance, from one snapshot. `export` adds every generation's fitnesses,
    the rule tables and every episode."""
    from antmorph.evolution.checkpoints import kept_generations
    from antmorph.report.identity import IdentityResolver

    with store.reading():
        run = store.get_run(run_ref)
        curves = store.generations(run.id)
        lineage = store.lineage(run.id)
        model = IdentityResolver(store)(run)
        last = None
        if curves.generation.size:
            i = curves.generation.size - 1
            pace = seconds_per_generation(curves.wall_time_s)
            live = RunSummary(run, int(curves.generation[i]), None, pace)  # while it trains:
            eta_s = live.eta_s if run.state == "RUNNING" else None  # not STALE, not stopped
            last = {
                "stored": int(curves.generation.size),
                "first": int(curves.generation[0]),
                "last": int(curves.generation[i]),
                "fitness_mean": _number(curves.fitness_mean[i]),
                "fitness_max": _number(curves.fitness_max[i]),
                "sigma": float(curves.sigma[i]),
                "rule_count": int(curves.rule_count[i]),
                "env_steps": int(curves.env_steps.sum()),
                "wall_time_s": float(curves.wall_time_s.sum()),  # training, not waiting
                "seconds_per_generation": pace,
                "eta_s": eta_s,
            }
        return {
            "id": run.id,
            "name": run.name,
            "preset": run.preset,
            "seed": run.seed,
            "state": run.state,
            "status": run.status.value,
            "config_hash": run.config_hash,
            "model": {"id": model.key, "label": model.label},
            "created_at": run.created_at,
            "started_at": run.started_at,
            "ended_at": run.ended_at,
            "holder": run.holder,
            "tags": list(run.tags),
            "note": run.note,
            "lineage": {
                "ancestors": [{"id": r.id, "name": r.name} for r in lineage.ancestors],
                "children": [{"id": r.id, "name": r.name} for r in lineage.children],
                "parent_run_id": run.parent_run_id,
                "branched_from_merge_id": run.branched_from_merge_id,
                "branched_after_generation": lineage.branched_after,
            },
            "config": run.config,
            "generations": last,
            "kept_generations": kept_generations(store, run.id),
            "merge_events": [
                {
                    "id": event.id,
                    "generation": event.generation,
                    "rules_before": event.rules_before,
                    "rules_after": event.rules_after,
                    "inertia": _number(event.inertia),
                }
                for event in store.merge_events(run.id)
            ],
            "evaluation_batches": [_batch(b) for b in store.evaluations(run.id)],
            "provenance": [
                {"kind": r.kind, "at": r.at, "generation": r.generation, "provenance": r.provenance}
                for r in store.provenance_history(run.id)
            ],
        }


def export_run(store: RunStore, run_ref: int | str, *, content_only: bool = False) -> dict:
    """The run, its generations, merge events, checkpoints' generations and evaluations, all
    read from one snapshot: a run writing meanwhile never shows half a generation."""
    with store.reading():
        return _export(store, run_ref, content_only=content_only)


def _export(store: RunStore, run_ref: int | str, *, content_only: bool) -> dict:
    run = store.get_run(run_ref)
    curves = store.generations(run.id)
    generations = [
        {
            "generation": int(curves.generation[i]),
            "fitness": _floats(curves.fitness[i]),
            "fitness_mean": _number(curves.fitness_mean[i]),
            "fitness_max": _number(curves.fitness_max[i]),
            "fitness_min": _number(curves.fitness_min[i]),
            "fitness_std": _number(curves.fitness_std[i]),
            "nonfinite": int(curves.nonfinite_count[i]),
            "sigma": float(curves.sigma[i]),
            "learning_rate": float(curves.learning_rate[i]),
            "rule_count": int(curves.rule_count[i]),
            "env_steps": int(curves.env_steps[i]),
            **({} if content_only else {"wall_time_s": float(curves.wall_time_s[i])}),
        }
        for i in range(curves.generation.size)
    ]
    merges = [
        {
            **({} if content_only else {"id": event.id}),
            "generation": event.generation,
            "rules_before": event.rules_before,
            "rules_after": event.rules_after,
            "inertia": _number(event.inertia),
            "cluster_sizes": [int(c) for c in event.cluster_sizes],
            "rule_table_after": _floats(event.rule_table_after),
        }
        for event in store.merge_events(run.id)
    ]
    batches = store.evaluations(run.id)
    evaluations = _evaluations(batches)
    checkpoint = store.latest_checkpoint(run.id)
    data: dict[str, Any] = {
        "run": {
            "preset": run.preset,
            "seed": run.seed,
            "config": run.config,
            "config_hash": run.config_hash,
            "status": run.status.value,
            "final_mean": None if checkpoint is None else _final_mean(store, run, checkpoint),
        },
        "generations": generations,
        "merge_events": merges,
        "evaluations": evaluations,
    }
    if not content_only:
        data["evaluation_batches"] = [_batch(b) for b in batches]
        data["run"].update(
            id=run.id,
            name=run.name,
            created_at=run.created_at,
            ended_at=run.ended_at,
            parent_run_id=run.parent_run_id,
            branched_from_merge_id=run.branched_from_merge_id,
            provenance=run.provenance,
            tags=list(run.tags),
            note=run.note,
        )
    return data


def _batch(batch) -> dict:
    """One `evaluate` call's stored batch, by what it scored and how many episodes it holds."""
    return {
        "id": batch.id,
        "generation": batch.generation,
        "max_steps": batch.max_steps,
        "protocol": batch.protocol,
        "recorded_at": batch.recorded_at,
        "episodes": len(batch.episodes),
    }


def _evaluations(batches) -> list[dict]:
    """Evaluation episodes by the ES mean (generation) and episode length they belong to, each
    once and in a stable order, whichever `evaluate` calls stored them: an evaluation stopped
    and continued exports as one done at once."""
    groups: dict[tuple[int, int | None], dict[tuple, Any]] = {}
    for batch in batches:
        group = groups.setdefault((batch.generation, batch.max_steps), {})
        for e in batch.episodes:
            group.setdefault((e.morphology, e.task or "", e.episode), e)
    return [
        {
            "generation": generation,
            "max_steps": max_steps,
            "episodes": [
                {
                    "morphology": e.morphology,
                    "ankles": list(e.ankles),
                    # a body beyond the paper's: the parameters it changes (thighs, masses, gears)
                    **({} if e.body_parameters is None else json.loads(e.body_parameters)),
                    "task": e.task,
                    "episode": e.episode,
                    "score": _number(e.score),
                    "alive": _number(e.alive),
                    "progress": _number(e.progress),
                    "electricity": _number(e.electricity),
                    "joints_at_limit": _number(e.joints_at_limit),
                    "feet_collision": _number(e.feet_collision),
                    "steps": e.steps,
                }
                for _, e in sorted(groups[(generation, max_steps)].items())
            ],
        }
        for generation, max_steps in sorted(groups, key=lambda k: (k[0], k[1] or 0))
    ]


def _final_mean(store: RunStore, run, checkpoint) -> list:
    """The optimizer's mean of the last checkpoint; a state that passes its checksum yet does not
    decode is one line naming the run (`antmorph db check` finds it too)."""
    import struct

    from antmorph.evolution.checkpoints import genome
    from antmorph.store import DamagedRecordError

    try:
        return _floats(genome(checkpoint.state))
    except (ValueError, struct.error) as error:
        raise DamagedRecordError(
            f"run {run.id} ({run.name}): the checkpoint of generation {checkpoint.generation} is "
            f"not an ES state ({error}), in {store.location}; `{command('db', 'check')}` lists "
            "every damaged record"
        ) from error


def generations_csv(data: dict) -> str:
    """The per-generation table as CSV (one row per generation, fitness summaries only)."""
    columns = [k for k in (data["generations"][0] if data["generations"] else {}) if k != "fitness"]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(data["generations"])
    return buffer.getvalue()
