"""``antmorph.open``: one database from Python, as pandas DataFrames and policies ready to act.

The same reads as the command line, through the same library functions, so a frame and the
command's output cannot disagree: ``runs()`` is ``antmorph runs --json``, ``generations()`` the
columns of ``antmorph export --format csv``, ``table1()`` the rows of ``antmorph report``,
``compare()`` ``antmorph compare``'s statistics, ``figures()`` ``report --plots`` and
``verify()`` ``antmorph verify``. Each
call reads one snapshot of the store (a run writing meanwhile never shows half a generation).

Read-only by default: a SQLite file is opened ``mode=ro`` (its bytes stay as they are, even if it
is not in WAL mode) and every write is refused. ``write=True`` opens it for what the computing
and managing commands do (``train``, ``resume``, ``branch``, ``evaluate``, ``rename``, ``tag``,
``note``, ``rm``, ``create_study``, ``run_study``) and for :func:`antmorph.evaluate_policy`,
which stores the scores of a policy trained elsewhere; ``create=True`` makes a new database
where there is none.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from antmorph.errors import ConfigError
from antmorph.evolution import external
from antmorph.evolution.checkpoints import stored_policy
from antmorph.evolution.config import RunConfig
from antmorph.evolution.loop import Listener
from antmorph.evolution.seeding import MAX_SEED
from antmorph.evolution.trained import TrainedPolicy
from antmorph.exec import Executor
from antmorph.exec.factory import check_workers, make_executor
from antmorph.report.export import export_run, run_summary_json, show_run
from antmorph.report.identity import IdentityResolver, ModelIdentity
from antmorph.store import Lineage, MissingDatabaseError, ProvenanceRecord, RunInfo, RunStore
from antmorph.store.engine import database_url, sqlite_file
from antmorph.text import run_ref

if TYPE_CHECKING:
    import pandas as pd

    from antmorph.api.replay import Replay
    from antmorph.verify import RunVerification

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

RUN_COLUMNS = ("run", "name", "label", "model_id", "seed")
"""What the long form of ``generations()`` puts before every generation's columns: which run
(its id), its name, its model (Table 1's label and the model id) and its seed."""

TIME_COLUMNS = ("created_at", "started_at", "ended_at", "heartbeat_at")
"""``runs()``'s times: epoch seconds in the store and in ``runs --json``, UTC datetimes here."""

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
    target: str | os.PathLike[str] | None = None, *, write: bool = False, create: bool = False
) -> Client:
    """A database by path or SQLAlchemy URL (``None``: ``$ANTMORPH_DB`` or ``./antmorph.db``),
    read-only unless ``write``. A missing file is an error, never a new empty database, unless
    ``create`` (which needs ``write``) asks for one."""
    if create and not write:
        raise ConfigError("create=True makes a database to write: pass write=True too")
    return Client(_store(target, write=write, create=create), writable=write)


def _store(
    target: str | os.PathLike[str] | None, *, write: bool = False, create: bool = False
) -> RunStore:
    """The store at ``target``; a SQLite file not to ``write`` is opened ``mode=ro`` (its bytes
    stay, whatever journal mode it is in)."""
    url = database_url(target)
    path = sqlite_file(url)
    if path is not None and not path.exists() and not create:
        raise MissingDatabaseError(f"no antmorph database at {path}")
    if path is not None and not write:
        url = url.update_query_dict({"mode": "ro"})
    return RunStore(url, create=create)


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
    """The model's label as ``antmorph report`` shows it, told apart from the database's other
    models (``demo* · 12 gen`` beside ``demo* · 50 gen``)."""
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
        model: str | None = None,
        study: str | None = None,
    ) -> pd.DataFrame:
        """One row per run, ``antmorph runs``'s filters (any of the states and presets, every
        tag, a shell pattern for the name), and ``model`` (a model id, or a prefix of 6 or more
        of its characters, or a label, Table 1's or the starred preset alone, as ``compare``
        takes them) and ``study`` (the runs and
        branches a study trains): the columns of ``antmorph runs --json``, its times as
        timezone-aware UTC datetimes (``NaT`` where none) instead of epoch seconds, then
        ``label`` (Table 1's, told apart from every other model of the database) and
        ``model_id`` (runs with the same id are one Table 1 row) and every config field as
        ``config.<field>``."""
        import pandas as pd

        with self.store.reading():
            summaries = self.store.find_runs(
                states=_listed(state), presets=_listed(preset), tags=_listed(tag), name=name
            )
            if study is not None:
                trained = self._study_runs(study)
                summaries = [s for s in summaries if s.run.name in trained]
            identity = IdentityResolver(self.store)
            shown = _shown_labels(self.store, identity)
            rows = []
            for summary in summaries:
                model_identity = identity(summary.run)
                if model is not None and not _is_model(model_identity, shown, str(model)):
                    continue
                row = run_summary_json(summary)
                row["tags"] = tuple(row["tags"])
                row["label"] = shown[model_identity.key]
                row["model_id"] = model_identity.key
                row["external"] = external.is_external(summary.run.config)
                row.update({f"config.{k}": _cell(v) for k, v in _config(summary.run).items()})
                rows.append(row)
        frame = pd.DataFrame(rows)
        if frame.empty:
            return pd.DataFrame(columns=["id", "name", "preset", "state", "label", "model_id"])
        for column in TIME_COLUMNS:
            frame[column] = pd.to_datetime(frame[column].astype("float64"), unit="s", utc=True)
        for column in ("seconds_per_generation", "eta_s"):  # NaN unless the run trains now
            frame[column] = frame[column].astype("float64")
        return frame.set_index("id", drop=False).rename_axis(None)

    def _study_runs(self, study: str) -> set[str]:
        """The names of the runs and branches study ``study`` trains (an unknown study is
        refused, naming the known ones); inside a reading."""
        from antmorph.store.studies import StudyStore
        from antmorph.study.specs import trained_names

        return set(trained_names(StudyStore(self.store).get(study).tasks))

    def run(self, ref: int | str) -> RunDetails:
        """A run by id or name: config, model id, lineage and provenance."""
        with self.store.reading():
            run = self.store.get_run(run_ref(ref))
            resolver = IdentityResolver(self.store)
            identity = resolver(run)
            label = _shown_labels(self.store, resolver)[identity.key]
            is_external = external.is_external(run.config)
            return RunDetails(
                run.id,
                run.name,
                run.preset,
                run.seed,
                run.state,
                run.config if is_external else RunConfig.from_dict(run.config),
                identity.key,
                label,
                self.store.lineage(run.id),
                tuple(self.store.provenance_history(run.id)),
                run.tags,
                run.note,
                is_external,
            )

    # -- what a run stored ------------------------------------------------------------------

    def generations(
        self,
        run: int | str | None = None,
        *,
        runs: list[int | str] | None = None,
        model: str | None = None,
        study: str | None = None,
        tag: str | list[str] | None = None,
        preset: str | list[str] | None = None,
        name: str | None = None,
        state: str | list[str] | None = None,
    ) -> pd.DataFrame:
        """One run's curve, or the curves of many in long form.

        ``generations(run)``: one row per generation, the columns of ``antmorph export
        --format csv`` (fitness summaries; the population's fitness values are in ``fitness``,
        one array per row). Without ``run``: one row per generation of every run selected
        (``runs``, a list of ids or names, in that order, and the filters of :meth:`runs`, in
        id order; all of them: every run), the columns ``run`` (its id), ``name``, ``label``,
        ``model_id`` and ``seed`` first, so that
        ``frame.groupby(["label", "generation"])["fitness_mean"].mean()`` is each model's mean
        curve across its seeds. A policy from elsewhere has no generations: no rows."""
        import pandas as pd

        filters = {
            "model": model,
            "study": study,
            "tag": tag,
            "preset": preset,
            "name": name,
            "state": state,
        }
        if run is not None:
            if runs is not None or any(v is not None for v in filters.values()):
                raise ConfigError(
                    "generations(run) is one run's curve: give either a run, or runs=[...] "
                    "and filters for the long form"
                )
            with self.store.reading():
                info = self.store.get_run(run_ref(run))
                return _curve(self.store.generations(info.id))
        with self.store.reading():
            selected = self.runs(
                state=state, preset=preset, tag=tag, name=name, model=model, study=study
            )
            if runs is not None:
                wanted = [self.store.get_run(run_ref(r)).id for r in runs]
                selected = selected.loc[[i for i in dict.fromkeys(wanted) if i in selected.index]]
            frames = []
            for row in selected.itertuples():
                curve = _curve(self.store.generations(int(row.id)))
                if curve.empty:  # a policy from elsewhere, or a run before its first generation
                    continue
                for column, value in zip(
                    RUN_COLUMNS, (int(row.id), row.name, row.label, row.model_id, int(row.seed))
                ):
                    curve.insert(RUN_COLUMNS.index(column), column, value)
                frames.append(curve)
        columns = [*RUN_COLUMNS, *GENERATION_COLUMNS, "fitness"]
        if not frames:
            return pd.DataFrame(columns=columns)
        frame = pd.concat(frames, ignore_index=True)
        return frame.astype({"run": np.int64, "seed": np.int64})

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

    def show(self, run: int | str) -> dict:
        """What ``antmorph show RUN`` prints, as ``show --json`` gives it (JSON-able): the run
        and its model, lineage, config, last generation (with its training time, pace and, while
        its process trains it, ``eta_s``), kept checkpoints, merges, evaluation batches and
        each stint's provenance."""
        return show_run(self.store, run_ref(run))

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
            report = build_report(self.store, self._selected(runs), protocol)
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

    def compare(
        self, *models: int | str, protocol: str = "paper", include_unfinished: bool = False
    ) -> pd.DataFrame:
        """``antmorph compare A B [C]...``: one row per pair of models and score (``original``,
        ``novel``, ``worst_novel``): the difference of means with its 95% interval (``ci_low``,
        ``ci_high``; ``interval_method``: Welch's, or the paired t where the runs pair by seed,
        ``paired`` and ``pairing`` saying why), the Hodges–Lehmann shift with its exact interval
        and the confidence it holds (``shift_*``), the two-sided exact test (``test_method``:
        Mann–Whitney U, or Wilcoxon signed-rank when paired; ``p_value``, raw), its Holm p and BH
        q over every comparison of the call (``p_holm``, ``q_bh``), Cliff's δ and the sentence
        the command prints. A model is a Table 1 label, a model id (prefix), a preset or a run;
        with fewer than 3 runs a side the test columns are empty (``enough_runs`` False)."""
        import pandas as pd

        from antmorph.evolution.evaluation import resolve_protocol
        from antmorph.report.compare import build_comparison

        refs = [str(model) for model in models]
        with self.store.reading():
            chosen = resolve_protocol(self.store, protocol)
            found = build_comparison(
                self.store, refs, chosen, include_unfinished=include_unfinished
            )
        return pd.DataFrame([c.to_row() for c in found.comparisons])

    def figures(
        self,
        directory: str | os.PathLike[str],
        protocol: str = "paper",
        *,
        runs: list[int | str] | None = None,
        fmt: str = "png",
        strip_steps: int | None = None,
        labels: Mapping[str, str] | None = None,
        palette: str = "tab10",
        x: str = "generations",
    ) -> list[Path]:
        """``antmorph report --plots DIRECTORY``: training curves, score boxes, score vs
        reduction, filmstrips and rule strips of the runs (default: every run), written into
        ``directory`` (made if missing); returns the files written. ``labels``: a model (its
        label in the report, or its id) → what the figures call it (``--label``); ``palette``:
        a matplotlib colormap name (``--palette``); ``x``: ``"generations"`` or
        ``"env-steps"``, the training curves' x axis (``--x``). A bad value is a ValueError
        before anything is written."""
        from antmorph.evolution.evaluation import resolve_protocol
        from antmorph.report.build import build_report, write_figures
        from antmorph.report.figures import FigureOptions

        if fmt not in ("png", "pdf", "svg"):
            raise ConfigError(f"fmt must be png, pdf or svg, got {fmt!r}")
        options = FigureOptions(dict(labels or {}), palette, x)
        target = Path(directory)
        with self.store.reading():
            chosen = resolve_protocol(self.store, protocol)
            built = build_report(self.store, self._selected(runs), chosen)
            return write_figures(built, target, fmt, strip_steps, warn=_warn, options=options)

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

    def replay(
        self,
        run: int | str,
        *,
        body: str = "standard",
        episode: int = 0,
        steps: int | None = None,
        generation: int | None = None,
        protocol: str | None = None,
        policy: Any = None,
    ) -> Replay:
        """Evaluation episode ``episode`` of ``run`` on ``body`` (a name as ``--morphologies``
        takes it, or a Morphology), played again as ``antmorph evaluate`` played it: a
        :class:`~antmorph.api.replay.Replay` with its ``score``, ``steps``, ``distance``
        (metres), summed ``terms``, the ``stored`` score (equal to the last bit: ``matches``),
        the joint positions of every step (``qpos``, ``trajectory``), ``frames()`` to film it,
        and the episode ``seed`` with ``env_kwargs`` that replay it in Gymnasium.

        The task follows from the body (the training reward on the standard body, distance on
        the others); the length and checkpoint from what the run stored: where it stored that
        episode at several (two protocols of other lengths), ``steps`` or ``protocol`` (its
        length) and ``generation`` choose. An episode never stored plays from the last
        checkpoint at ``steps`` (1,000 by default), ``stored`` None. An external policy's run
        replays with ``policy=`` the policy it scored (a baseline's is built in). Reads only."""
        from antmorph.api.replay import replay
        from antmorph.evolution.evaluation import resolve_protocol

        if protocol is not None:
            length = resolve_protocol(self.store, protocol).max_steps
            if steps is not None and steps != length:
                raise ConfigError(
                    f"protocol {protocol} plays {length:,} steps, not steps={steps}: give one"
                )
            steps = length
        if steps is not None:
            steps = _count(steps, "steps")
        if generation is not None and (
            isinstance(generation, bool) or not isinstance(generation, (int, np.integer))
        ):
            raise ConfigError(f"generation must be an integer from 0, got {generation!r}")
        with self.store.reading():
            info = self.store.get_run(run_ref(run))
            return replay(
                self.store,
                info,
                body,
                episode,
                steps=steps,
                generation=None if generation is None else int(generation),
                policy=policy,
            )

    def verify(
        self,
        run: int | str,
        *,
        generations: int = 3,
        episodes: int = 5,
        executor: str | Executor = "pool",
        workers: int | None = None,
        ray_address: str | None = None,
        progress: Callable[[int, int, str], None] | None = None,
    ) -> RunVerification:
        """``antmorph verify RUN``: replay ``generations`` training generations (spread over
        the run, each from the kept checkpoint before it), every merge and ``episodes`` stored
        evaluation episodes on this install, and compare bit for bit. The result's ``differs``
        says whether anything did, ``checks`` what, ``to_json()`` what ``--json`` prints (with
        the versions of each session beside this install's). Reads only."""
        from antmorph.verify import plan_run, replay

        if isinstance(generations, bool) or not isinstance(generations, int) or generations < 0:
            raise ConfigError(f"generations must be a count (0 or more), got {generations!r}")
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 0:
            raise ConfigError(f"episodes must be a count (0 or more), got {episodes!r}")
        with self.store.reading():
            info = self.store.get_run(run_ref(run))
            plan = plan_run(self.store, info.id, generations=generations, episodes=episodes)
        with self._executor(executor, workers, ray_address) as (chosen, _):
            return replay(plan, chosen, progress=progress)

    # -- studies --------------------------------------------------------------------------

    def studies(self) -> pd.DataFrame:
        """``antmorph study list --json``: one row per study (scale, seeds, models, the grid
        swept for each model as ``{setting: values}``, empty where none, protocol, tasks and
        how many are in each state, and its training so far as numbers: ``generations_done`` of
        ``generations_total`` over its runs and branches), indexed by name."""
        import pandas as pd

        from antmorph.store.studies import StudyStore

        with self.store.reading():
            studies = StudyStore(self.store)
            infos = [studies.get(name) for name in studies.names()]
            runs = {summary.run.name: summary for summary in self.store.list_runs()}
        rows = []
        for info in infos:
            settings = info.settings
            progress = [_task_progress(task, runs) for task in info.tasks]
            trained = [
                (done, total)
                for done, total in progress
                if done is not None and total is not None  # both, or neither: a task that trains
            ]
            rows.append(
                {
                    "study": info.name,
                    "scale": settings["scale"],
                    "seeds": tuple(settings["seeds"]),
                    "models": tuple(settings["models"]),
                    "grid": dict(settings.get("grid") or {}),
                    "protocol": settings["protocol"],
                    "tasks": len(info.tasks),
                    **{state.lower(): n for state, n in info.counts().items()},
                    "generations_done": sum(done for done, _ in trained),
                    "generations_total": sum(total for _, total in trained),
                }
            )
        columns = ["study", "scale", "seeds", "models", "grid", "protocol", "tasks"]
        frame = pd.DataFrame(rows, columns=None if rows else columns)
        return frame.set_index("study", drop=False).rename_axis(None)

    def study(self, name: str) -> pd.DataFrame:
        """``antmorph study show NAME --json``'s tasks: one row per task (kind, state, the run it
        trains or scores, its progress, holder, attempts, dependencies, planned env steps,
        error), indexed by task key, in the plan's order; a training task's progress also as
        numbers, ``generations_done`` of ``generations_total`` (``<NA>`` for the tasks that
        score or report), so ``tasks.generations_done.sum() / tasks.generations_total.sum()``
        is the study's training progress."""
        import pandas as pd

        from antmorph.store.studies import StudyStore
        from antmorph.study.specs import task_json

        with self.store.reading():
            info = StudyStore(self.store).get(name)
            runs = {summary.run.name: summary for summary in self.store.list_runs()}
        rows = [task_json(task, runs) for task in info.tasks]
        for task, row in zip(info.tasks, rows):
            row["state"] = getattr(row["state"], "value", row["state"])  # the text, not the enum
            row["generations_done"], row["generations_total"] = _task_progress(task, runs)
        frame = pd.DataFrame(rows)
        frame = frame.astype({"generations_done": "Int64", "generations_total": "Int64"})
        return frame.set_index("key", drop=False).rename_axis(None)

    def create_study(
        self,
        name: str,
        scale: str = "paper",
        *,
        seeds: int | list[int] | Literal["auto"] | None = None,
        models: list[str] | None = None,
        protocol: str | None = None,
        morphologies: list[str] | None = None,
        episodes: int | None = None,
        episode_steps: int | None = None,
        settings: dict[str, Any] | None = None,
        merge_at: tuple[int, ...] | None = None,
        branches: int | None = None,
        report_dir: str | os.PathLike[str] | None = None,
        figures: bool = True,
        primary: str | None = None,
        pilot: str | os.PathLike[str] | None = None,
        grid: dict[str, list[Any]] | None = None,
    ) -> pd.DataFrame:
        """``antmorph study create NAME --scale SCALE``: store every run, branch, evaluation
        and the report of a study, with their dependencies; returns its tasks (:meth:`study`).
        Nothing runs yet (:meth:`run_study` does; ``antmorph study plan`` estimates the cost).

        ``seeds``: a count (5: seeds 0-4) or a list; ``models``: presets; ``settings``: typed
        settings of every run over the scale's (as :meth:`train`'s); ``protocol``,
        ``morphologies``, ``episodes``, ``episode_steps``, ``merge_at``, ``branches``,
        ``report_dir`` (default ``./NAME-report``), ``figures`` and ``primary`` (the declared
        comparisons, ``"abcd>static:novel,384rules>abcd:novel"``) as the command's options;
        ``seeds="auto"`` with ``pilot`` (a database of evaluated runs): the seeds the pilot says
        the comparisons need for 80% power, as ``--seeds auto --pilot``; ``grid``: a sweep,
        setting → typed values (``{"sigma_init": [0.05, 0.1], "popsize": [64, 128]}``), each
        combination a model of its own, as ``--grid sigma_init=0.05,0.1 --grid popsize=64,128``.
        The same study again changes nothing; another plan under an existing name is refused.
        """
        from antmorph.api.commands import plan_study
        from antmorph.env.morphology import bodies
        from antmorph.study.plan import store_plan

        store = self._writing("create_study")
        if isinstance(seeds, bool):
            raise TypeError(f"seeds must be a count, a list of seeds or 'auto', got {seeds!r}")
        if isinstance(seeds, (int, np.integer)):
            chosen_seeds: int | list[int] | Literal["auto"] | None = _count(seeds, "seeds")
        elif seeds is None or seeds == "auto":
            chosen_seeds = seeds
        else:
            chosen_seeds = [_seed(seed) for seed in seeds]
        with contextlib.ExitStack() as opened:
            pilot_store = None
            if pilot is not None:  # only read, as antmorph.open(pilot) reads
                pilot_store = opened.enter_context(_store(pilot))
            planned = plan_study(
                store,
                name,
                scale,
                seeds=chosen_seeds,
                pilot=pilot_store,
                models=None if models is None else list(_listed(models)),
                protocol=protocol,
                bodies=None if morphologies is None else bodies(_listed(morphologies)),
                episodes=None if episodes is None else _count(episodes, "episodes"),
                episode_steps=(
                    None if episode_steps is None else _count(episode_steps, "episode_steps")
                ),
                settings=_typed(dict(settings or {})),
                merge_at=None if merge_at is None else _typed({"merge_at": merge_at})["merge_at"],
                branches=branches,
                report_dir=report_dir,
                figures=figures,
                primary=primary,
                grid=_grid(grid),
            )
        store_plan(store, planned.plan, planned.protocol, warn=_warn)
        return self.study(name)

    def run_study(
        self,
        name: str,
        *,
        executor: str = "pool",
        workers: int | None = None,
        ray_address: str | None = None,
        concurrent: int = 1,
        retry_failed: bool = False,
    ) -> pd.DataFrame:
        """``antmorph study run NAME``: execute the study's ready tasks, ``concurrent`` at a
        time, until it is done (its report written); returns its tasks (:meth:`study`). Other
        processes may share the work; none takes a task another live process holds.

        KeyboardInterrupt stops every task after its current generation or chunk of episodes
        and is raised again: the same call continues, with results identical to a study that
        never stopped. A task that failed is a RuntimeError naming it (``retry_failed=True``
        runs failed tasks again)."""
        from antmorph.store.studies import StudyStore
        from antmorph.study.runner import Events, SlotExecutors, StudyRunner

        store = self._writing("run_study")
        if isinstance(concurrent, bool) or not isinstance(concurrent, int) or concurrent < 1:
            raise ConfigError(f"concurrent must be a positive integer, got {concurrent!r}")
        with StudyStore(store) as studies:
            studies.get(name)  # an unknown study is refused before any worker starts
            if retry_failed:
                studies.retry_failed(name)
        if executor == "pool":  # refused before any task is claimed
            check_workers(workers, warn=_warn, option="workers=")
        with SlotExecutors(executor, workers, ray_address, _warn, option="workers=") as pick:
            runner = StudyRunner(store.url, name, pick, concurrent=concurrent, events=Events())
            outcome = runner.run()
        tasks = self.study(name)
        done = int((tasks["state"] == "DONE").sum())
        if outcome.interrupted:
            raise KeyboardInterrupt(
                f"study {name}: {done}/{len(tasks)} tasks done; run_study({name!r}) continues"
            )
        if outcome.failed or (tasks["state"] == "FAILED").any():
            first = outcome.failed[0] if outcome.failed else "see .study(name)"
            raise RuntimeError(
                f"study {name}: a task failed ({first}); fix, then run_study({name!r}, "
                "retry_failed=True)"
            )
        return tasks

    # -- the database ---------------------------------------------------------------------

    def check(self) -> list[str]:
        """``antmorph db check``: every problem in the database, one line each (a blob that
        fails its checksum, JSON or a config that does not parse, a blob whose shape does not
        fit its run, SQLite's own structure); empty when it is sound. Reads only."""
        from antmorph.evolution.checkpoints import initial_network

        return self.store.check(network_of=initial_network)

    def backup(self, destination: str | os.PathLike[str]) -> int:
        """``antmorph db backup DEST``: one consistent, checked single-file copy of a SQLite
        database while runs write into it (never over an existing file); returns its size in
        bytes. Reads only."""
        return self.store.backup(destination)

    # -- training, scoring and managing runs (write=True) --------------------------------------
    # What `antmorph run`, `resume`, `branch`, `evaluate`, `rename`, `tag`, `note` and `rm` do,
    # through the same library calls, so that a run trained here and one trained by the command
    # with the same settings and seed store the same results, and refuse the same things.

    def train(
        self,
        preset: str = "demo",
        *,
        seed: int = 0,
        name: str | None = None,
        executor: str | Executor = "pool",
        workers: int | None = None,
        ray_address: str | None = None,
        on_generation: Listener | None = None,
        **settings: Any,
    ) -> RunDetails:
        """Evolve a run from ``preset`` to its end: ``antmorph run --preset PRESET --seed SEED``.

        ``settings`` change the preset's by their flat names, as ``--set`` does, with typed
        values (``popsize=8``, ``merge_at=(20, 35)``, ``hidden=(64, 32)``, ``sigma_init=0.05``);
        ``antmorph.evolution.settings.setting_names()`` lists them. ``executor``: ``"pool"``
        (worker processes, ``workers`` of them, one per core by default), ``"serial"``,
        ``"ray"``, or an executor of your own, which stays open. ``on_generation`` is called
        with each stored generation's :class:`~antmorph.evolution.loop.GenerationReport`.

        KeyboardInterrupt stores the run INTERRUPTED and raises
        :class:`~antmorph.evolution.loop.RunInterruptedError`, which names it: :meth:`resume`
        continues it to the result it would have had.
        """
        from antmorph.api import commands

        store = self._writing("train")
        config = commands.training_config(preset, _typed(settings), warn=_warn)
        with self._executor(executor, workers, ray_address) as (chosen, owned):
            info = commands.train(
                store,
                config,
                _seed(seed),
                chosen,
                preset=preset,
                name=name,
                listener=on_generation,
                close_executor=owned,
            )
        return self.run(info.id)

    def resume(
        self,
        run: int | str,
        *,
        force: bool = False,
        executor: str | Executor = "pool",
        workers: int | None = None,
        ray_address: str | None = None,
        on_generation: Listener | None = None,
    ) -> RunDetails:
        """Continue a stopped run (INTERRUPTED, FAILED or STALE) from its last committed
        generation to its end: ``antmorph resume RUN``. ``force``, the executor and
        ``on_generation`` as for ``antmorph resume --force`` and :meth:`train`."""
        from antmorph.evolution import loop

        store = self._writing("resume")
        with self._executor(executor, workers, ray_address) as (chosen, owned):
            run_id = loop.resume(
                store,
                run_ref(run),
                chosen,
                listener=on_generation,
                warn=_warn,
                force=force,
                close_executor=owned,
            )
        return self.run(run_id)

    def branch(
        self,
        merge: int,
        *,
        generations: int | None = None,
        merge_at: tuple[int, ...] = (),
        name: str | None = None,
        executor: str | Executor = "pool",
        workers: int | None = None,
        ray_address: str | None = None,
        on_generation: Listener | None = None,
        **settings: Any,
    ) -> RunDetails:
        """Continue the rule set of merge event ``merge`` (a ``merge_id`` of :meth:`merges`) as
        its own run: ``antmorph branch --from-merge MERGE``, to the parent's generation count
        unless ``generations`` says otherwise, with no further merges unless ``merge_at`` asks,
        and ``settings`` as for :meth:`train` (``optimizer="cma"``: CMA-ES from the merge)."""
        from antmorph.evolution import loop

        store = self._writing("branch")
        with self._executor(executor, workers, ray_address) as (chosen, owned):
            run_id = loop.branch(
                store,
                _count(merge, "merge"),
                chosen,
                generations=None if generations is None else _count(generations, "generations"),
                merge_at=tuple(_typed({"merge_at": merge_at})["merge_at"]),
                settings=_typed(settings),
                name=name,
                listener=on_generation,
                close_executor=owned,
            )
        return self.run(run_id)

    def branch_from_generation(
        self,
        run: int | str,
        generation: int,
        *,
        generations: int | None = None,
        merge_at: tuple[int, ...] | None = None,
        name: str | None = None,
        executor: str | Executor = "pool",
        workers: int | None = None,
        ray_address: str | None = None,
        on_generation: Listener | None = None,
        **settings: Any,
    ) -> RunDetails:
        """Continue ``run`` from the checkpoint it kept after ``generation`` (numbered from 0;
        before its first merge) as its own run: ``antmorph branch RUN --from-generation G``,
        with the parent's seed and config but ``generations``, ``merge_at`` (default: the
        parent's merges; ``()`` for none) and ``settings`` as for :meth:`train`. αABCD's
        checkpoint after generation 599 with ``merge_at=PAPER_MERGES`` is Evolve & Merge, 600
        generations sooner, the same model in every report (docs/training.md)."""
        from antmorph.evolution import loop

        if isinstance(generation, bool) or not isinstance(generation, (int, np.integer)):
            raise ConfigError(f"generation must be an integer from 0, got {generation!r}")
        merges = None if merge_at is None else tuple(_typed({"merge_at": merge_at})["merge_at"])
        store = self._writing("branch")
        plan = loop.continuation(
            store,
            run_ref(run),
            int(generation),
            generations=None if generations is None else _count(generations, "generations"),
            merge_at=merges,
            settings=_typed(settings),
            name=name,
        )
        for message in plan.warnings:
            _warn(message)
        with self._executor(executor, workers, ray_address) as (chosen, owned):
            run_id = loop.branch_from_generation(
                store, plan, chosen, listener=on_generation, close_executor=owned
            )
        return self.run(run_id)

    def evaluate(
        self,
        run: int | str,
        protocol: str = "paper",
        *,
        generation: int | None = None,
        morphologies: list[str] | None = None,
        episodes: int | None = None,
        episode_steps: int | None = None,
        executor: str | Executor = "pool",
        workers: int | None = None,
        ray_address: str | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> dict[str, Any]:
        """Score the run's ES mean under ``protocol`` and store the episodes: ``antmorph
        evaluate RUN --protocol PROTOCOL``; returns what ``--json`` prints for it (orig.,
        novel and worst-body scores, per-body means, episodes stored and added).

        Only missing episodes are played, one commit per chunk: after a KeyboardInterrupt the
        same call continues. ``morphologies`` (names as ``--morphologies`` takes them,
        ``"novel"`` and ``"harsh"`` included), ``episodes`` and ``episode_steps`` make another
        protocol, as the options do; ``generation`` scores a checkpoint kept after it (a run
        still training is scored only so). ``progress(done, total)`` after every commit."""
        from antmorph.api import commands
        from antmorph.env.morphology import bodies
        from antmorph.evolution.evaluation import resolve_protocol

        store = self._writing("evaluate")
        chosen_protocol = resolve_protocol(
            store,
            protocol,
            bodies=None if morphologies is None else bodies(_listed(morphologies)),
            episodes=None if episodes is None else _count(episodes, "episodes"),
            max_steps=None if episode_steps is None else _count(episode_steps, "episode_steps"),
        )
        [info] = commands.runs_to_evaluate(store, [run_ref(run)], generation)
        with self._executor(executor, workers, ray_address) as (chosen, _):
            evaluated = commands.evaluate(
                store,
                info,
                chosen,
                chosen_protocol,
                generation=generation,
                progress=progress,
                warn=_warn,
            )
        return evaluated.summary()

    def rename(self, run: int | str, new_name: str) -> RunDetails:
        """``antmorph rename RUN NEW_NAME`` (a study's run keeps its planned name)."""
        store = self._writing("rename")
        return self.run(store.rename_run(store.get_run(run_ref(run)).id, new_name).id)

    def tag(self, run: int | str, *tags: str, remove: bool = False) -> RunDetails:
        """Add ``tags`` to the run, or ``remove`` them: ``antmorph tag [--untag]``."""
        store = self._writing("tag")
        changed = (
            store.tag_run(run_ref(run), remove=tags)
            if remove
            else store.tag_run(run_ref(run), add=tags)
        )
        return self.run(changed.id)

    def note(self, run: int | str, text: str | None) -> RunDetails:
        """Attach a free-text note to the run (``None`` clears it): ``antmorph note``."""
        store = self._writing("note")
        return self.run(store.note_run(run_ref(run), text).id)

    def rm(self, *runs: int | str, branches: bool = False) -> list[RunInfo]:
        """Delete runs and everything stored for them: ``antmorph rm``. A run with branches
        (whose history starts in it) is deleted only with ``branches=True``, which deletes
        them too; a running run is refused, and then nothing is deleted. Returns what went."""
        store = self._writing("rm")
        with store.reading():
            named = [store.get_run(run_ref(r), readable=False) for r in runs]
            ids = {r.id for r in named}
            unnamed = [b for r in named for b in store.branches(r.id) if b.id not in ids]
        if unnamed and not branches:
            listed = ", ".join(f"{b.id} {b.name!r}" for b in unnamed)
            raise ConfigError(f"these runs have branches: {listed}; branches=True deletes them too")
        return store.delete_runs(sorted(ids), confirmed=ids | {b.id for b in unnamed})

    def _selected(self, runs: list[int | str] | None) -> list[RunInfo]:
        """The runs named (ids or names), or every run; inside a reading."""
        if runs is None:
            return [summary.run for summary in self.store.list_runs()]
        return [self.store.get_run(run_ref(r)) for r in runs]

    def _writing(self, verb: str) -> RunStore:
        if not self.writable:
            raise ConfigError(
                f"{verb} writes to the database: open it with antmorph.open(..., write=True)"
            )
        return self.store

    @contextmanager
    def _executor(
        self, executor: str | Executor, workers: int | None, ray_address: str | None
    ) -> Iterator[tuple[Executor, bool]]:
        """(the executor, whether this call made it and closes it)."""
        if not isinstance(executor, str):
            yield executor, False
            return
        with make_executor(executor, workers, ray_address, warn=_warn, option="workers=") as made:
            yield made, True


def _listed(value: str | list[str] | tuple[str, ...] | None) -> tuple[str, ...]:
    if value is None:
        return ()
    return (value,) if isinstance(value, str) else tuple(value)


def _warn(message: str) -> None:
    from antmorph.errors import spelled

    warnings.warn(spelled(message), stacklevel=4)


def _typed(settings: dict[str, Any]) -> dict[str, Any]:
    """Keyword settings checked as a ``--config`` file's typed values are (one clear
    ValueError for an unknown name or a value of the wrong type)."""
    from antmorph.evolution.settings import coerce_setting

    return {name: coerce_setting(name, value) for name, value in settings.items()}


def _grid(grid: dict[str, Any] | None) -> dict[str, list[Any]] | None:
    """``create_study``'s grid: each value checked as a typed setting (``_typed``); a setting's
    values a list or tuple, never one bare value or a string (which would iterate by letter)."""
    if grid is None:
        return None
    if not isinstance(grid, dict):
        raise TypeError(f"grid must be a dict of setting -> values, got {grid!r}")
    checked = {}
    for name, values in grid.items():
        if not isinstance(values, (list, tuple)):
            raise TypeError(f"grid[{name!r}] must be a list of values, got {values!r}")
        checked[name] = [_typed({name: value})[name] for value in values]
    return checked


def _count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _seed(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {value!r}")
    if not 0 <= value <= MAX_SEED:
        raise ConfigError(f"seed must be 0 … 2**63 - 1, got {value}")
    return int(value)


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


def _curve(curves) -> pd.DataFrame:
    """A run's stored generation curves as ``generations(run)``'s frame."""
    import pandas as pd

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


def _task_progress(task, runs: dict) -> tuple[int | None, int | None]:
    """(generations stored, generations planned) of a study task that trains, as the text
    ``task_json`` writes (``16/16 generations``) counts them; (None, None) for any other."""
    from antmorph.study.specs import training_of

    spec = training_of(task)
    if spec is None:
        return None, None
    summary = runs.get(spec.name)
    last = None if summary is None else summary.last_generation
    return (0 if last is None else last + 1), spec.generations


def _shown_labels(store: RunStore, identity: IdentityResolver) -> dict[str, str]:
    """model id → the label ``antmorph report`` shows the model under, told apart from every
    other model of the database (``demo* · 12 gen`` beside ``demo* · 50 gen``); inside a
    reading."""
    from antmorph.report.identity import labels

    return labels([identity(summary.run) for summary in store.list_runs()])


def _is_model(identity: ModelIdentity, shown: dict[str, str], ref: str) -> bool:
    """Whether a model is ``ref``: its label as Table 1 shows it or as its base and star
    alone, or its id or 6 or more of its first characters (as ``compare`` takes a model)."""
    if ref in (shown[identity.key], identity.label):
        return True
    return len(ref) >= 6 and identity.key.startswith(ref)


def _integral(column: str) -> bool:
    return column in ("generation", "nonfinite", "rule_count", "env_steps")
