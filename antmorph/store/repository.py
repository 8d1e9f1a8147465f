"""The run store: the operations the run loop, the CLI and the reports call.

Each method is one transaction. Writes take SQLite's write lock up front (``BEGIN IMMEDIATE``);
reads are deferred transactions, which in WAL mode see one consistent snapshot and never block
the writer. A generation, its checkpoint, its merge and the heartbeat commit together or not at
all, so the last checkpoint is always the last committed generation.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy.engine import URL
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from antmorph.store import arrays
from antmorph.store.engine import READER, database_url, describe
from antmorph.store.errors import DuplicateRunNameError, RunInProgressError, StoreError
from antmorph.store.models import (
    Checkpoint as CheckpointRow,
)
from antmorph.store.models import (
    Evaluation,
    EvaluationBatch,
    EvaluationProtocol,
    Generation,
    MergeEvent,
    RuleAssignment,
    Run,
)
from antmorph.store.provenance import collect_provenance, config_hash
from antmorph.store.records import (
    BranchPoint,
    Checkpoint,
    EvaluationEpisode,
    GenerationCurves,
    GenerationRecord,
    Lineage,
    MergeRecord,
    RunInfo,
    RunStatus,
    RunSummary,
    StoredProtocol,
)
from antmorph.store.records import (
    EvaluationBatch as EvaluationBatchRecord,
)
from antmorph.store.records import (
    MergeEvent as MergeEventRecord,
)
from antmorph.store.schema import open_database

DEFAULT_STALE_AFTER_S = 300.0
"""A RUNNING run without a heartbeat for this long is taken as dead (the run loop beats at least
once per generation; a generation at pop 500 takes well under a minute)."""


class RunStore:
    """Every run, generation, checkpoint, merge, assignment and evaluation of one database.

    ``target`` is a path, a SQLAlchemy URL, or ``None`` for ``$ANTMORPH_DB`` / ``./antmorph.db``.
    With ``create=False`` a missing database is an error instead of a new file (for commands
    that only read). The store pickles as its URL: a child process reconnects on its own.
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | URL | None = None,
        *,
        create: bool = True,
        stale_after_s: float = DEFAULT_STALE_AFTER_S,
    ) -> None:
        self.url = database_url(target)
        self.location = describe(self.url)
        self.stale_after_s = stale_after_s
        self._engine = open_database(self.url, create=create)
        self._writes = sessionmaker(self._engine, expire_on_commit=False)
        self._reads = sessionmaker(self._engine.execution_options(**READER), expire_on_commit=False)

    def __getstate__(self) -> dict[str, Any]:
        return {"url": self.url, "stale_after_s": self.stale_after_s}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["url"], create=False, stale_after_s=state["stale_after_s"])

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._engine.dispose()

    @contextmanager
    def _transaction(self, *, write: bool = True) -> Iterator[Session]:
        """The one place that commits, rolls back and translates database errors."""
        session = (self._writes if write else self._reads)()
        try:
            yield session
            session.commit()
        except SQLAlchemyError as error:
            session.rollback()
            reason = getattr(error, "orig", None) or error
            raise StoreError(f"database error in {self.location}: {reason}") from error
        except BaseException:
            session.rollback()
            raise
        finally:
            session.close()

    # -- the run loop ---------------------------------------------------------------------------

    def create_run(
        self,
        *,
        name: str,
        config: dict[str, Any],
        seed: int,
        initial_assignment: np.ndarray | None,
        preset: str | None = None,
        provenance: dict[str, Any] | None = None,
        branched_from_merge_id: int | None = None,
    ) -> int:
        """A new RUNNING run; returns its id.

        ``initial_assignment`` is version 0 of the rule assignment (``None`` for a static
        network). A branch names its merge event; its parent is that event's run.
        """
        now = time.time()
        with self._transaction() as session:
            if Run.find_by_name(session, name) is not None:
                raise DuplicateRunNameError(
                    f"a run named {name!r} already exists in {self.location}"
                )
            parent_run_id = None
            if branched_from_merge_id is not None:
                event = MergeEvent.find_or_raise(session, branched_from_merge_id, self.location)
                parent_run_id = event.run_id
            run = Run(
                name=name,
                preset=preset,
                config=config,
                config_hash=config_hash(config),
                seed=int(seed),
                status=RunStatus.RUNNING.value,
                created_at=now,
                started_at=now,
                heartbeat_at=now,
                provenance=collect_provenance() if provenance is None else provenance,
                parent_run_id=parent_run_id,
                branched_from_merge_id=branched_from_merge_id,
            )
            session.add(run)
            session.flush()
            if initial_assignment is not None:
                session.add(
                    RuleAssignment(
                        run_id=run.id,
                        version=0,
                        rule_index=arrays.encode_indices(initial_assignment),
                    )
                )
            return run.id

    def record_generation(
        self,
        run_id: int,
        generation: GenerationRecord,
        checkpoint: bytes,
        *,
        merge: MergeRecord | None = None,
        keep_every: int | None = None,
    ) -> int | None:
        """Commit one generation with its checkpoint, its merge if any, and the heartbeat.

        ``checkpoint`` is the ES state after the generation (after its merge). It replaces the
        run's rolling checkpoint and is kept for good at a merge and after every ``keep_every``-th
        generation (``(generation + 1) % keep_every == 0``). Returns the merge event's id.
        """
        now = time.time()
        index = int(generation.generation)  # numpy integers do not bind in sqlite3
        fitness = arrays.encode_float64(generation.fitness)
        with self._transaction() as session:
            run = Run.find_or_raise(session, run_id, self.location)
            assignment = RuleAssignment.latest(session, run_id)
            if merge is not None:
                assignment = RuleAssignment(
                    run_id=run_id,
                    version=assignment.version + 1 if assignment else 0,
                    generation=index,
                    rule_index=arrays.encode_indices(merge.assignment),
                )
                session.add(assignment)
            session.add(
                Generation(
                    run_id=run_id,
                    generation=index,
                    **_fitness_summary(generation.fitness),
                    sigma=float(generation.sigma),
                    learning_rate=float(generation.learning_rate),
                    rule_count=int(generation.rule_count),
                    env_steps=int(generation.env_steps),
                    wall_time_s=float(generation.wall_time_s),
                    recorded_at=now,
                    fitness=fitness,
                )
            )
            CheckpointRow.drop_rolling(session, run_id)
            periodic = keep_every is not None and (index + 1) % keep_every == 0
            kept = "merge" if merge is not None else "periodic" if periodic else None
            saved = CheckpointRow(
                run_id=run_id,
                generation=index,
                rule_assignment=assignment,
                kept=kept,
                recorded_at=now,
                state=checkpoint,
            )
            session.add(saved)
            run.heartbeat_at = now
            if merge is None:
                return None
            session.flush()
            event = MergeEvent(
                run_id=run_id,
                generation=index,
                rules_before=len(merge.rule_table_before),
                rules_after=len(merge.rule_table_after),
                inertia=float(merge.inertia),
                checkpoint_id=saved.id,
                assignment_id=assignment.id,
                recorded_at=now,
                cluster_sizes=arrays.encode_indices(merge.cluster_sizes),
                rule_table_before=arrays.encode_array(merge.rule_table_before),
                rule_table_after=arrays.encode_array(merge.rule_table_after),
            )
            session.add(event)
            session.flush()
            return event.id

    def latest_checkpoint(self, run_id: int) -> Checkpoint | None:
        """Where the run would resume: its last checkpoint, or for a branch that has none yet,
        the post-merge checkpoint it branched from; ``None`` for a run with nothing done."""
        with self._transaction(write=False) as session:
            return self._resume_point(session, Run.find_or_raise(session, run_id, self.location))

    def resume_run(self, run_id: int, *, force: bool = False) -> Checkpoint | None:
        """Make a run RUNNING again and return the checkpoint to continue from.

        Anything recorded beyond that checkpoint is deleted (there is none unless a writer broke
        the one-transaction rule). A RUNNING run with a fresh heartbeat is refused: its process
        may still be writing, unless ``force`` says its process is known to be dead.
        """
        now = time.time()
        with self._transaction() as session:
            run = Run.find_or_raise(session, run_id, self.location)
            alive = run.status == RunStatus.RUNNING.value and not self._is_stale(run, now)
            if alive and not force:
                raise RunInProgressError(
                    f"run {run.name!r} is running (heartbeat {now - run.heartbeat_at:.0f} s ago);"
                    f" resume it once its process has stopped, or with --force if it was killed"
                )
            checkpoint = self._resume_point(session, run)
            last = checkpoint.generation if checkpoint is not None else -1
            for model in (MergeEvent, CheckpointRow, RuleAssignment, Generation):
                model.delete_after(session, run_id, last)
            run.status = RunStatus.RUNNING.value
            run.started_at = run.heartbeat_at = now
            run.ended_at = None
            return checkpoint

    def set_status(self, run_id: int, status: RunStatus) -> None:
        """End a run: FINISHED, FAILED or INTERRUPTED (use :meth:`resume_run` to restart one)."""
        status = RunStatus(status)
        if status is RunStatus.RUNNING:
            raise ValueError("a run becomes RUNNING through create_run or resume_run")
        with self._transaction() as session:
            run = Run.find_or_raise(session, run_id, self.location)
            run.status = status.value
            run.ended_at = time.time()

    def heartbeat(self, run_id: int) -> None:
        """Say the run's process is alive (``record_generation`` does this too)."""
        with self._transaction() as session:
            Run.find_or_raise(session, run_id, self.location).heartbeat_at = time.time()

    def define_protocol(self, name: str, definition: dict[str, Any]) -> None:
        """Keep an evaluation protocol under ``name``; a name, once stored, is one definition.

        Raises :class:`StoreError` when ``name`` already means another definition.
        """
        with self._transaction() as session:
            stored = EvaluationProtocol.find_by_name(session, name)
            if stored is None:
                session.add(
                    EvaluationProtocol(name=name, definition=definition, created_at=time.time())
                )
            elif stored.definition != definition:
                raise StoreError(
                    f"evaluation protocol {name!r} in {self.location} is defined otherwise "
                    f"({_describe_protocol(stored.definition)}); choose another name"
                )

    def protocols(self) -> list[StoredProtocol]:
        """Every evaluation protocol this database has used, in the order they were defined."""
        with self._transaction(write=False) as session:
            rows = session.scalars(sa.select(EvaluationProtocol).order_by(EvaluationProtocol.id))
            return [StoredProtocol(r.name, r.definition, r.created_at) for r in rows]

    def evaluated(self, run_id: int, generation: int, max_steps: int) -> set[tuple[str, str, int]]:
        """(body, task, episode) already stored for this ES mean and episode length."""
        with self._transaction(write=False) as session:
            return Evaluation.keys_of(session, run_id, int(generation), int(max_steps))

    def record_evaluation(
        self,
        run_id: int,
        generation: int,
        episodes: Sequence[EvaluationEpisode],
        *,
        max_steps: int | None = None,
        protocol: str | None = None,
        batch_id: int | None = None,
    ) -> int:
        """Store evaluation episodes of the ES mean of ``generation``; returns the batch id.

        The first call of an `evaluate` opens a batch; later chunks pass its ``batch_id`` and
        are added to it, each in its own transaction, so an evaluation stopped halfway keeps
        what it finished. With ``max_steps``, an episode already stored for the same ES mean,
        episode length, body, task and index (by any batch) is not stored twice.
        """
        with self._transaction() as session:
            Run.find_or_raise(session, run_id, self.location)
            if batch_id is None:
                protocol_row = (
                    None if protocol is None else EvaluationProtocol.find_by_name(session, protocol)
                )
                batch = EvaluationBatch(
                    run_id=run_id,
                    generation=int(generation),
                    recorded_at=time.time(),
                    protocol_id=None if protocol_row is None else protocol_row.id,
                    max_steps=None if max_steps is None else int(max_steps),
                )
                session.add(batch)
                session.flush()
                batch_id = batch.id
            done: set[tuple[str, str, int]] = set()
            if max_steps is not None:
                done = Evaluation.keys_of(session, run_id, int(generation), int(max_steps))
            rows = [
                _evaluation_row(batch_id, episode)
                for episode in episodes
                if (episode.morphology, episode.task, episode.episode) not in done
            ]
            if rows:
                session.execute(sa.insert(Evaluation), rows)
            return batch_id

    # -- lookups and reports --------------------------------------------------------------------

    def get_run(self, ref: int | str) -> RunInfo:
        """A run by id or name."""
        with self._transaction(write=False) as session:
            return self._run_info(Run.find_or_raise(session, ref, self.location), time.time())

    def list_runs(self) -> list[RunSummary]:
        """Every run with its last generation and best mean fitness, in id order."""
        now = time.time()
        with self._transaction(write=False) as session:
            return [
                RunSummary(self._run_info(run, now), last, best)
                for run, last, best in session.execute(Run.select_with_progress())
            ]

    def stale_runs(self) -> list[RunInfo]:
        """RUNNING runs whose heartbeat is older than ``stale_after_s``: dead, resumable."""
        cutoff = time.time() - self.stale_after_s
        query = sa.select(Run).where(
            Run.status == RunStatus.RUNNING.value, Run.heartbeat_at < cutoff
        )
        with self._transaction(write=False) as session:
            return [self._run_info(run, time.time()) for run in session.scalars(query)]

    def generations(self, run_id: int) -> GenerationCurves:
        """All generation curves of a run, from one query."""
        with self._transaction(write=False) as session:
            Run.find_or_raise(session, run_id, self.location)
            rows = Generation.curves(session, run_id)
        columns = dict(zip(rows[0]._fields, zip(*rows))) if rows else {}

        def column(name: str, dtype: type) -> np.ndarray:
            values = columns.get(name, ())
            if dtype is float:
                values = [math.nan if value is None else value for value in values]
            return np.array(values, dtype=dtype)

        blobs = columns.get("fitness", ())
        fitness = np.frombuffer(b"".join(blobs), dtype=arrays.FLOAT64_LE).reshape(len(blobs), -1)
        return GenerationCurves(
            run_id=run_id,
            generation=column("generation", int),
            fitness=fitness.copy(),
            fitness_mean=column("fitness_mean", float),
            fitness_max=column("fitness_max", float),
            fitness_min=column("fitness_min", float),
            fitness_std=column("fitness_std", float),
            nonfinite_count=column("nonfinite_count", int),
            sigma=column("sigma", float),
            learning_rate=column("learning_rate", float),
            rule_count=column("rule_count", int),
            env_steps=column("env_steps", int),
            wall_time_s=column("wall_time_s", float),
        )

    def merge_events(self, run_id: int) -> list[MergeEventRecord]:
        """The merges of a run in generation order."""
        with self._transaction(write=False) as session:
            Run.find_or_raise(session, run_id, self.location)
            return [_merge_event(event) for event in MergeEvent.of_run(session, run_id)]

    def get_merge_event(self, event_id: int) -> BranchPoint:
        """A merge event with its post-merge checkpoint and assignment: what a branch needs."""
        with self._transaction(write=False) as session:
            event = MergeEvent.find_or_raise(session, event_id, self.location)
            checkpoint = session.get(CheckpointRow, event.checkpoint_id)
            return BranchPoint(_merge_event(event), _checkpoint(checkpoint))

    def evaluations(self, run_id: int) -> list[EvaluationBatchRecord]:
        """Every evaluation of a run, batch by batch, episodes in recorded order."""
        with self._transaction(write=False) as session:
            Run.find_or_raise(session, run_id, self.location)
            batches = session.execute(
                sa.select(EvaluationBatch, EvaluationProtocol.name)
                .outerjoin(EvaluationProtocol, EvaluationProtocol.id == EvaluationBatch.protocol_id)
                .where(EvaluationBatch.run_id == run_id)
                .order_by(EvaluationBatch.id)
            ).all()
            rows = Evaluation.of_run(session, run_id)
        episodes: dict[int, list[EvaluationEpisode]] = {batch.id: [] for batch, _ in batches}
        for row in rows:
            episodes[row.batch_id].append(_evaluation_episode(row))
        return [
            EvaluationBatchRecord(
                batch.id, run_id, batch.generation, batch.recorded_at, tuple(episodes[batch.id]),
                protocol=protocol, max_steps=batch.max_steps,
            )  # fmt: skip
            for batch, protocol in batches
        ]

    def lineage(self, run_id: int) -> Lineage:
        """The parent chain (parent first) and the direct children of a run."""
        now = time.time()
        with self._transaction(write=False) as session:
            run = Run.find_or_raise(session, run_id, self.location)
            return Lineage(
                self._run_info(run, now),
                tuple(self._run_info(r, now) for r in Run.ancestors(session, run.id)),
                tuple(self._run_info(r, now) for r in Run.children(session, run.id)),
            )

    # -- helpers --------------------------------------------------------------------------------

    def _is_stale(self, run: Run, now: float) -> bool:
        return run.status == RunStatus.RUNNING.value and now - run.heartbeat_at > self.stale_after_s

    def _run_info(self, run: Run, now: float) -> RunInfo:
        return RunInfo(
            id=run.id,
            name=run.name,
            preset=run.preset,
            config=run.config,
            config_hash=run.config_hash,
            seed=run.seed,
            status=RunStatus(run.status),
            created_at=run.created_at,
            started_at=run.started_at,
            ended_at=run.ended_at,
            heartbeat_at=run.heartbeat_at,
            provenance=run.provenance,
            parent_run_id=run.parent_run_id,
            branched_from_merge_id=run.branched_from_merge_id,
            is_stale=self._is_stale(run, now),
        )

    @staticmethod
    def _resume_point(session: Session, run: Run) -> Checkpoint | None:
        own = CheckpointRow.latest(session, run.id)
        if own is not None:
            return _checkpoint(own)
        if run.branched_from_merge_id is None:
            return None
        event = session.get(MergeEvent, run.branched_from_merge_id)
        return _checkpoint(session.get(CheckpointRow, event.checkpoint_id))


def _fitness_summary(fitness: np.ndarray) -> dict[str, Any]:
    values = np.asarray(fitness, dtype=np.float64)
    finite = values[np.isfinite(values)]
    nonfinite_count = int(values.size - finite.size)
    if finite.size == 0:
        stats: dict[str, float | None] = dict.fromkeys(("mean", "max", "min", "std"))
    else:
        stats = {
            "mean": float(finite.mean()),
            "max": float(finite.max()),
            "min": float(finite.min()),
            "std": float(finite.std()),
        }
    return {f"fitness_{key}": value for key, value in stats.items()} | {
        "nonfinite_count": nonfinite_count
    }


def _checkpoint(row: CheckpointRow) -> Checkpoint:
    assignment = row.rule_assignment
    return Checkpoint(
        run_id=row.run_id,
        generation=row.generation,
        state=row.state,
        assignment=None if assignment is None else arrays.decode_indices(assignment.rule_index),
        assignment_version=None if assignment is None else assignment.version,
    )


def _merge_event(event: MergeEvent) -> MergeEventRecord:
    return MergeEventRecord(
        id=event.id,
        run_id=event.run_id,
        generation=event.generation,
        rules_before=event.rules_before,
        rules_after=event.rules_after,
        rule_table_before=arrays.decode_array(event.rule_table_before),
        rule_table_after=arrays.decode_array(event.rule_table_after),
        inertia=event.inertia,
        cluster_sizes=arrays.decode_indices(event.cluster_sizes),
        recorded_at=event.recorded_at,
    )


_REWARD_TERMS = ("score", "alive", "progress", "electricity", "joints_at_limit", "feet_collision")


def _evaluation_row(batch_id: int, episode: EvaluationEpisode) -> dict[str, Any]:
    fl, fr, bl, br = episode.ankles
    return {
        "batch_id": batch_id,
        "morphology": episode.morphology,
        "episode": episode.episode,
        "ankle_fl": fl,
        "ankle_fr": fr,
        "ankle_bl": bl,
        "ankle_br": br,
        **{term: float(getattr(episode, term)) for term in _REWARD_TERMS},
        "steps": int(episode.steps),
        "task": episode.task,
    }


def _describe_protocol(definition: dict[str, Any]) -> str:
    bodies = definition.get("bodies", ())
    return (
        f"{len(bodies)} bodies × {definition.get('episodes')} episodes × "
        f"{definition.get('max_steps')} steps"
    )


def _evaluation_episode(row: sa.Row) -> EvaluationEpisode:
    return EvaluationEpisode(
        morphology=row.morphology,
        ankles=(row.ankle_fl, row.ankle_fr, row.ankle_bl, row.ankle_br),
        episode=row.episode,
        **{
            term: math.nan if getattr(row, term) is None else getattr(row, term)
            for term in _REWARD_TERMS
        },
        steps=row.steps,
        task=row.task,
    )
