"""``antmorph.open``: one database from Python, as pandas DataFrames and policies ready to act.

The same reads as the command line, through the same library functions, so a frame and the
command's output cannot disagree: ``runs()`` is ``antmorph runs --json``, ``generations()`` the
columns of ``antmorph export --format csv``, ``table1()`` the rows of ``antmorph report``. Each
call reads one snapshot of the store (a run writing meanwhile never shows half a generation).

Read-only by default: a SQLite file is opened ``mode=ro`` (its bytes stay as they are, even if it
is not in WAL mode) and every write is refused; ``write=True`` is for
:func:`antmorph.evaluate_policy`, which stores the scores of a policy trained elsewhere.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from antmorph.evolution import external
from antmorph.evolution.checkpoints import stored_policy
from antmorph.evolution.config import RunConfig
from antmorph.evolution.trained import TrainedPolicy
from antmorph.report.export import export_run, run_summary_json
from antmorph.report.identity import IdentityResolver
from antmorph.store import Lineage, ProvenanceRecord, RunInfo, RunStore, StoreError
from antmorph.store.engine import database_url, sqlite_file
from antmorph.text import run_ref

if TYPE_CHECKING:
    import pandas as pd

GENERATION_COLUMNS = (
    "generation",
    "fitness_mean",
    "fitness_max",
    "fitness_min",
    "fitness_std",
    "nonfinite",
    "sigma",
    "learning_rate",
    "rule_count",
    "env_steps",
    "wall_time_s",
)
"""``generations()``'s columns: those of ``antmorph export --format csv``, in its order."""

EPISODE_COLUMNS = (
    "generation",
    "protocol",
    "max_steps",
    "morphology",
    "task",
    "episode",
    "score",
    "alive",
    "progress",
    "electricity",
    "joints_at_limit",
    "feet_collision",
    "steps",
)


def open(  # noqa: A001 — antmorph.open, as sqlite3.connect or h5py.File: the entry point
    target: str | os.PathLike[str] | None = None, *, write: bool = False
) -> Client:
    """A database by path or SQLAlchemy URL (``None``: ``$ANTMORPH_DB`` or ``./antmorph.db``),
    read-only unless ``write``. A missing file is an error, never a new empty database."""
    url = database_url(target)
    path = sqlite_file(url)
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}")
    if path is not None and not write:
        url = url.update_query_dict({"mode": "ro"})
    return Client(RunStore(url, create=False), writable=write)


@dataclass(frozen=True)
class RunDetails:
    """One run as ``db.run(ref)`` gives it: what decided it, what it is, where it came from."""

    id: int
    name: str
    preset: str | None
    seed: int
    state: str
    config: RunConfig | dict[str, Any]
    """A RunConfig; for an external policy's scores, the stored dict (it has no training)."""
    model_id: str
    """The model identity's hash: runs with the same id are one Table 1 row."""
    label: str
    lineage: Lineage
    provenance: tuple[ProvenanceRecord, ...]
    """The software and machine of each stint (start, every resume), oldest first."""
    tags: tuple[str, ...]
    note: str | None
    external: bool

    @property
    def parent(self) -> RunInfo | None:
        return self.lineage.ancestors[-1] if self.lineage.ancestors else None


class Client:
    """The runs, curves, merges, evaluations and Table 1 of one database (module docstring)."""

    def __init__(self, store: RunStore, *, writable: bool = False) -> None:
        self.store = store
        self.writable = writable

    @property
    def location(self) -> str:
        return self.store.location

    def close(self) -> None:
        self.store.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"antmorph.open({self.location!r}{', write=True' if self.writable else ''})"

    # -- runs -------------------------------------------------------------------------------

    def runs(
        self,
        *,
        state: str | list[str] | None = None,
        preset: str | list[str] | None = None,
        tag: str | list[str] | None = None,
        name: str | None = None,
    ) -> pd.DataFrame:
        """One row per run, ``antmorph runs``'s filters (any of the states and presets, every
        tag, a shell pattern for the name): the columns of ``antmorph runs --json``, then
        ``model_id`` and every config field as ``config.<field>``."""
        import pandas as pd

        with self.store.reading():
            summaries = self.store.find_runs(
                states=_listed(state), presets=_listed(preset), tags=_listed(tag), name=name
            )
            identity = IdentityResolver(self.store)
            rows = []
            for summary in summaries:
                row = run_summary_json(summary)
                row["tags"] = tuple(row["tags"])
                row["model_id"] = identity(summary.run).key
                row["external"] = external.is_external(summary.run.config)
                row.update({f"config.{k}": _cell(v) for k, v in _config(summary.run).items()})
                rows.append(row)
        frame = pd.DataFrame(rows)
        if frame.empty:
            return pd.DataFrame(columns=["id", "name", "preset", "state", "model_id"])
        return frame.set_index("id", drop=False).rename_axis(None)

    def run(self, ref: int | str) -> RunDetails:
        """A run by id or name: config, model id, lineage and provenance."""
        with self.store.reading():
            run = self.store.get_run(run_ref(ref))
            identity = IdentityResolver(self.store)(run)
            is_external = external.is_external(run.config)
            return RunDetails(
                run.id,
                run.name,
                run.preset,
                run.seed,
                run.state,
                run.config if is_external else RunConfig.from_dict(run.config),
                identity.key,
                identity.label,
                self.store.lineage(run.id),
                tuple(self.store.provenance_history(run.id)),
                run.tags,
                run.note,
                is_external,
            )

    # -- what a run stored ------------------------------------------------------------------

    def generations(self, run: int | str) -> pd.DataFrame:
        """One row per generation: the columns of ``antmorph export --format csv`` (fitness
        summaries; the population's fitness values are in ``fitness``, one array per row)."""
        import pandas as pd

        with self.store.reading():
            info = self.store.get_run(run_ref(run))
            curves = self.store.generations(info.id)
        columns = {
            "generation": curves.generation,
            "fitness_mean": curves.fitness_mean,
            "fitness_max": curves.fitness_max,
            "fitness_min": curves.fitness_min,
            "fitness_std": curves.fitness_std,
            "nonfinite": curves.nonfinite_count,
            "sigma": curves.sigma,
            "learning_rate": curves.learning_rate,
            "rule_count": curves.rule_count,
            "env_steps": curves.env_steps,
            "wall_time_s": curves.wall_time_s,
        }
        frame = pd.DataFrame(
            {
                name: np.asarray(values, dtype=np.int64 if _integral(name) else np.float64)
                for name, values in columns.items()
            },
            columns=list(GENERATION_COLUMNS),
        )
        frame["fitness"] = [np.asarray(f, dtype=np.float64) for f in curves.fitness]
        return frame

    def merges(self, run: int | str) -> pd.DataFrame:
        """One row per merge event: generation, rules before and after, K-Means inertia, the
        cluster sizes and the merged rule table (arrays), and the event's id (for ``branch``)."""
        import pandas as pd

        with self.store.reading():
            info = self.store.get_run(run_ref(run))
            events = self.store.merge_events(info.id)
        return pd.DataFrame(
            [
                {
                    "merge_id": e.id,
                    "generation": e.generation,
                    "rules_before": e.rules_before,
                    "rules_after": e.rules_after,
                    "inertia": float(e.inertia),
                    "cluster_sizes": np.asarray(e.cluster_sizes),
                    "rule_table_after": np.asarray(e.rule_table_after),
                }
                for e in events
            ],
            columns=[
                "merge_id",
                "generation",
                "rules_before",
                "rules_after",
                "inertia",
                "cluster_sizes",
                "rule_table_after",
            ],
        )

    def evaluations(self, run: int | str, *, protocol: str | None = None) -> pd.DataFrame:
        """One row per stored evaluation episode (each once, as ``export`` lists them), with the
        protocol that stored it; ``protocol`` keeps that protocol's episodes only."""
        import pandas as pd

        with self.store.reading():
            info = self.store.get_run(run_ref(run))
            batches = self.store.evaluations(info.id)
        seen: dict[tuple, dict] = {}
        for batch in batches:
            if protocol is not None and batch.protocol != protocol:
                continue
            for e in batch.episodes:
                key = (batch.generation, batch.max_steps, e.morphology, e.task or "", e.episode)
                seen.setdefault(
                    key,
                    {
                        "generation": batch.generation,
                        "protocol": batch.protocol,
                        "max_steps": batch.max_steps,
                        "morphology": e.morphology,
                        "task": e.task,
                        "episode": e.episode,
                        "score": e.score,
                        "alive": e.alive,
                        "progress": e.progress,
                        "electricity": e.electricity,
                        "joints_at_limit": e.joints_at_limit,
                        "feet_collision": e.feet_collision,
                        "steps": e.steps,
                    },
                )
        return pd.DataFrame([seen[k] for k in sorted(seen)], columns=list(EPISODE_COLUMNS))

    def export(self, run: int | str, *, content_only: bool = False) -> dict:
        """Everything stored for a run, as ``antmorph export`` prints it (JSON-able)."""
        return export_run(self.store, run_ref(run), content_only=content_only)

    # -- Table 1 ----------------------------------------------------------------------------

    def table1(
        self, protocol: str = "paper", *, runs: list[int | str] | None = None
    ) -> pd.DataFrame:
        """Table 1 as ``antmorph report`` builds it: one row per model, the mean, standard
        deviation and number of seeds of each score, the model id and whether it is a policy
        from elsewhere; finished runs that lack the protocol's scores count in ``left_out``."""
        import pandas as pd

        from antmorph.report.build import build_report
        from antmorph.report.tables import rows_json

        with self.store.reading():
            chosen = (
                [s.run for s in self.store.list_runs()]
                if runs is None
                else [self.store.get_run(run_ref(r)) for r in runs]
            )
            report = build_report(self.store, chosen, protocol)
        rows = []
        for row in rows_json(report.rows):
            flat = {
                "label": row["label"],
                "model_id": row["model_id"],
                "external": external.is_external(row["config"]),
                "parameters": row["parameters"],
            }
            for metric in ("original", "novel", "worst_novel"):
                for part in ("mean", "std", "n"):
                    flat[f"{metric}_{part}"] = row[metric][part] if metric in row else None
            flat["runs"] = tuple(r["name"] for r in row["runs"])
            flat["left_out"] = len(row["left_out"])
            rows.append(flat)
        return pd.DataFrame(rows)

    def diff(self, a: int | str, b: int | str):
        """What differs between two runs or presets, the settings that decide results first:
        ``antmorph diff A B`` (a :class:`~antmorph.report.diff.ConfigDiff`; ``.to_json()``)."""
        from antmorph.report.diff import diff_configs

        with self.store.reading():
            return diff_configs(self.store, str(a), str(b))

    # -- policies ---------------------------------------------------------------------------

    def policy(
        self, run: int | str, generation: int | None = None, *, steps: int | None = None
    ) -> TrainedPolicy:
        """The ES mean of the run's last checkpoint (or the one kept after ``generation``),
        ready to act: what ``antmorph evaluate`` scores. ``steps``: the episode length it is
        meant for (AntBullet's 1,000 by default), kept in its file."""
        with self.store.reading():
            info = self.store.get_run(run_ref(run))
            stored = stored_policy(self.store, info.id, generation, steps)
            model = IdentityResolver(self.store)(info).key
        return TrainedPolicy.of(stored, run_id=info.id, model_id=model, preset=info.preset)


def _listed(value: str | list[str] | tuple[str, ...] | None) -> tuple[str, ...]:
    if value is None:
        return ()
    return (value,) if isinstance(value, str) else tuple(value)


def _config(run: RunInfo) -> dict[str, Any]:
    if external.is_external(run.config):
        return dict(run.config)
    try:
        return RunConfig.from_dict(run.config).to_dict()
    except (TypeError, ValueError):
        return dict(run.config)


def _cell(value: Any) -> Any:
    """A config value as a DataFrame cell: lists become tuples (hashable, comparable)."""
    return tuple(value) if isinstance(value, list) else value


def _integral(column: str) -> bool:
    return column in ("generation", "nonfinite", "rule_count", "env_steps")
