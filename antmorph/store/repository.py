"""The run store: the operations the run loop, the CLI and the reports call.

Each method is one transaction. Writes take SQLite's write lock up front (``BEGIN IMMEDIATE``);
reads are deferred transactions, which in WAL mode see one consistent snapshot and never block
the writer (on PostgreSQL: REPEATABLE READ, READ ONLY). Under :meth:`RunStore.reading` every read
shares one such transaction, so a command that reads several things sees them as of one moment.
A generation, its checkpoint, its merge and the heartbeat commit together or not at all, so the
last checkpoint is always the last committed generation. Every blob is checked against its
CRC-32 when it is read (:mod:`antmorph.store.integrity`), and a run is written only by the
process that holds it (:mod:`antmorph.store.liveness`).
"""

from __future__ import annotations

import fnmatch
import math
import os
import sqlite3
import threading
import time
from collections.abc import Collection, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy.engine import URL
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from antmorph.store import arrays, integrity, liveness, validity
from antmorph.store.engine import (
    BUSY_TIMEOUT_S,
    database_url,
    describe,
    is_read_only,
    open_sqlite_read_only,
    reader_options,
    sqlite_file,
)
from antmorph.store.errors import (
    CorruptBlobError,
    DamagedRecordError,
    DuplicateRunNameError,
    InvalidRunNameError,
    ReadOnlyDatabaseError,
    RunDeletedError,
    RunFinishedError,
    RunInProgressError,
    RunTakenOverError,
    StoreError,
)
from antmorph.store.liveness import Holder, Liveness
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
    RunSession,
    RunTag,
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
    ProvenanceRecord,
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
"""A RUNNING run held by a process on another host is taken as dead once its heartbeat is this
old (the run loop beats at least once per generation; a generation at pop 500 takes well under a
minute). On the holder's own host, liveness is checked directly and the heartbeat is not needed."""

MAX_TAG_LENGTH = 64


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
        self.read_only = is_read_only(self._engine)
        self._writes = sessionmaker(self._engine, expire_on_commit=False)
        self._reads = sessionmaker(
            self._engine.execution_options(**reader_options(self.url)), expire_on_commit=False
        )
        self._local = threading.local()  # the snapshot session of reading(), per thread
        self._held: dict[int, str] = {}  # run id -> name, of the runs this store writes as holder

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
    def reading(self) -> Iterator[RunStore]:
        """Every read of the store in this block shares one read transaction: one snapshot.

        A command that reads a run's row, its generations and its checkpoint sees them as of one
        moment, however a run writes meanwhile (SQLite: one deferred transaction in WAL mode;
        PostgreSQL: REPEATABLE READ, READ ONLY). Reentrant; writes inside it are refused.
        """
        if getattr(self._local, "snapshot", None) is not None:
            yield self
            return
        session = self._reads()
        self._local.snapshot = session
        try:
            yield self
        finally:
            self._local.snapshot = None
            try:
                session.rollback()
            finally:
                session.close()

    @contextmanager
    def _transaction(self, *, write: bool = True) -> Iterator[Session]:
        """The one place that commits, rolls back and translates database errors."""
        snapshot = getattr(self._local, "snapshot", None)
        if snapshot is not None:
            if write:
                raise RuntimeError("RunStore: a write inside reading()")
            try:
                yield snapshot
            except SQLAlchemyError as error:
                raise self._database_error(error) from error
            return
        if write and self.read_only:
            raise ReadOnlyDatabaseError.here(self.location)
        session = (self._writes if write else self._reads)()
        try:
            yield session
            session.commit()
        except SQLAlchemyError as error:
            session.rollback()
            raise self._database_error(error) from error
        except BaseException:
            session.rollback()
            raise
        finally:
            session.close()

    def _database_error(self, error: SQLAlchemyError) -> StoreError:
        reason = str(getattr(error, "orig", None) or error).strip().splitlines()
        return StoreError(f"database error in {self.location}: {reason[0] if reason else error}")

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
        network). A branch names its merge event; its parent is that event's run. Its first
        provenance record (``start``, or ``branch``) is written with it.
        """
        now = time.time()
        _check_name(name)
        holder = liveness.this_process()
        provenance = collect_provenance() if provenance is None else provenance
        with self._transaction() as session:
            self._require_free_name(session, name)
            parent_run_id, first_generation = None, 0
            if branched_from_merge_id is not None:
                event = MergeEvent.find_or_raise(session, branched_from_merge_id, self.location)
                parent_run_id, first_generation = event.run_id, event.generation + 1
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
                provenance=provenance,
                parent_run_id=parent_run_id,
                branched_from_merge_id=branched_from_merge_id,
                **_holder_columns(holder),
            )
            session.add(run)
            session.flush()
            kind = "start" if branched_from_merge_id is None else "branch"
            _add_session(session, run.id, kind, first_generation, provenance, now)
            if initial_assignment is not None:
                rule_index = arrays.encode_indices(initial_assignment)
                session.add(
                    RuleAssignment(
                        run_id=run.id,
                        version=0,
                        rule_index=rule_index,
                        rule_index_crc32=integrity.checksum(rule_index),
                    )
                )
            self._held[run.id] = name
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
            run = self._held_run(session, run_id)
            assignment = RuleAssignment.latest(session, run_id)
            if merge is not None:
                rule_index = arrays.encode_indices(merge.assignment)
                assignment = RuleAssignment(
                    run_id=run_id,
                    version=assignment.version + 1 if assignment else 0,
                    generation=index,
                    rule_index=rule_index,
                    rule_index_crc32=integrity.checksum(rule_index),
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
                    fitness_crc32=integrity.checksum(fitness),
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
                state_crc32=integrity.checksum(checkpoint),
            )
            session.add(saved)
            run.heartbeat_at = now
            if merge is None:
                return None
            session.flush()
            blobs = {
                "cluster_sizes": arrays.encode_indices(merge.cluster_sizes),
                "rule_table_before": arrays.encode_array(merge.rule_table_before),
                "rule_table_after": arrays.encode_array(merge.rule_table_after),
            }
            event = MergeEvent(
                run_id=run_id,
                generation=index,
                rules_before=len(merge.rule_table_before),
                rules_after=len(merge.rule_table_after),
                inertia=float(merge.inertia),
                checkpoint_id=saved.id,
                assignment_id=assignment.id,
                recorded_at=now,
                **blobs,
                **{integrity.checksum_column(k): integrity.checksum(v) for k, v in blobs.items()},
            )
            session.add(event)
            session.flush()
            return event.id

    def latest_checkpoint(self, run_id: int) -> Checkpoint | None:
        """Where the run would resume: its last checkpoint, or for a branch that has none yet,
        the post-merge checkpoint it branched from; ``None`` for a run with nothing done."""
        with self._transaction(write=False) as session:
            return self._resume_point(session, Run.find_or_raise(session, run_id, self.location))

    def record_resume(self, run_id: int, provenance: dict[str, Any] | None = None) -> int:
        """Keep the provenance of this process's resume of a run (which it holds, after
        :meth:`resume_run`); returns the first generation it will compute."""
        provenance = collect_provenance() if provenance is None else provenance
        with self._transaction() as session:
            run = Run.find_or_raise(session, run_id, self.location, for_update=True)
            self._require_holder(run)
            checkpoint = CheckpointRow.latest(session, run.id)
            if checkpoint is not None:
                first = checkpoint.generation + 1
            elif run.branched_from_merge_id is not None:
                first = session.get(MergeEvent, run.branched_from_merge_id).generation + 1
            else:
                first = 0
            _add_session(session, run.id, "resume", first, provenance, time.time())
            return first

    def provenance_history(self, run_id: int) -> list[ProvenanceRecord]:
        """What the run was made with and resumed under: one record per start, branch and
        resume, oldest first. A run made before schema 5 has one, from its stored provenance."""
        with self._transaction(write=False) as session:
            run = Run.find_or_raise(session, run_id, self.location)
            records = [
                ProvenanceRecord(row.kind, row.recorded_at, row.generation, row.provenance)
                for row in RunSession.of_run(session, run_id)
            ]
        for record in records:
            if isinstance(record.provenance, integrity.UnreadableJSON):
                raise self._damaged(run, f"provenance of its {record.kind}", record.provenance)
        return records

    def kept_checkpoints(self, run_id: int) -> dict[int, Checkpoint]:
        """Every checkpoint the run keeps (its snapshots and its rolling latest), by generation;
        a branch's post-merge starting point is not among them (see :meth:`latest_checkpoint`)."""
        with self._transaction(write=False) as session:
            Run.find_or_raise(session, run_id, self.location)
            rows = session.scalars(
                sa.select(CheckpointRow)
                .where(CheckpointRow.run_id == run_id)
                .order_by(CheckpointRow.generation)
            )
            return {row.generation: self._checkpoint(session, row) for row in rows}

    def resume_run(self, run_id: int, *, force: bool = False) -> Checkpoint | None:
        """Make this process the run's holder, RUNNING again; return the checkpoint to continue
        from.

        A RUNNING run is taken over at once when its holder is gone from this host (SIGKILL,
        OOM, reboot): no flag, no waiting. A holder alive on this host is refused, ``force`` or
        not. A holder on another host cannot be checked: the heartbeat decides (stale after
        ``stale_after_s``), and ``force`` says the user knows that process is dead; if it is not,
        its next write finds it no longer holds the run and it stops. Anything recorded beyond
        the checkpoint is deleted (there is none unless a writer broke the one-transaction rule).
        A FINISHED run is refused (:class:`RunFinishedError`), and left as it was.
        """
        now = time.time()
        with self._transaction() as session:
            run = Run.find_or_raise(session, run_id, self.location, for_update=True)
            if run.status == RunStatus.FINISHED.value:
                raise RunFinishedError(
                    f"run {run.id} ({run.name}) is FINISHED; nothing to resume (branch or "
                    "evaluate it)"
                )
            if run.status == RunStatus.RUNNING.value:
                self._refuse_if_held(run, now, force=force)
            checkpoint = self._resume_point(session, run)
            last = checkpoint.generation if checkpoint is not None else -1
            for model in (MergeEvent, CheckpointRow, RuleAssignment, Generation):
                model.delete_after(session, run_id, last)
            run.status = RunStatus.RUNNING.value
            run.started_at = run.heartbeat_at = now
            run.ended_at = None
            for column, value in _holder_columns(liveness.this_process()).items():
                setattr(run, column, value)
            self._held[run.id] = run.name
            return checkpoint

    def set_status(self, run_id: int, status: RunStatus) -> RunInfo:
        """End a run: FINISHED, FAILED or INTERRUPTED (use :meth:`resume_run` to restart one);
        returns the run as this, its holder's last commit, leaves it (under its current name)."""
        status = RunStatus(status)
        if status is RunStatus.RUNNING:
            raise ValueError("a run becomes RUNNING through create_run or resume_run")
        with self._transaction() as session:
            run = self._held_run(session, run_id)
            run.status = status.value
            run.ended_at = time.time()
            return self._run_info(run, run.ended_at)

    def heartbeat(self, run_id: int) -> None:
        """Say the run's process is alive (``record_generation`` does this too)."""
        with self._transaction() as session:
            run = self._held_run(session, run_id)
            run.heartbeat_at = time.time()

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

    def evaluated(
        self, run_id: int, generation: int, max_steps: int
    ) -> set[tuple[tuple[float, ...], str, int]]:
        """(ankles, task, episode) already stored for this ES mean and episode length."""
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
                if protocol is not None and protocol_row is None:
                    raise StoreError(f"no evaluation protocol {protocol!r} in {self.location}")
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
            done: set[tuple[tuple[float, ...], str, int]] = set()
            if max_steps is not None:
                done = Evaluation.keys_of(session, run_id, int(generation), int(max_steps))
            rows = [
                _evaluation_row(batch_id, episode)
                for episode in episodes
                if (tuple(episode.ankles), episode.task, episode.episode) not in done
            ]
            if rows:
                session.execute(sa.insert(Evaluation), rows)
            return batch_id

    # -- lookups and reports --------------------------------------------------------------------

    def get_run(self, ref: int | str, *, readable: bool = True) -> RunInfo:
        """A run by id or name; :class:`DamagedRecordError` naming it if its stored config or
        provenance does not parse (``readable=False``: no matter, for ``antmorph rm``, whose
        RunInfo then holds :class:`~antmorph.store.integrity.UnreadableJSON` there)."""
        with self._transaction(write=False) as session:
            run = Run.find_or_raise(session, ref, self.location)
            if readable:
                self._require_readable(run)
            return self._run_info(run, time.time())

    def list_runs(self, *, damaged: list[str] | None = None) -> list[RunSummary]:
        """Every run with its last generation and best mean fitness, in id order.

        A run whose stored config or provenance does not parse raises
        :class:`DamagedRecordError` naming it; with a ``damaged`` list, it is left out and
        that one-line message appended instead (``antmorph runs`` lists the others)."""
        now = time.time()
        summaries = []
        with self._transaction(write=False) as session:
            for run, last, best in session.execute(Run.select_with_progress()):
                try:
                    self._require_readable(run)
                except DamagedRecordError as error:
                    if damaged is None:
                        raise
                    damaged.append(str(error))
                    continue
                summaries.append(RunSummary(self._run_info(run, now), last, best))
        return summaries

    def stale_runs(self) -> list[RunInfo]:
        """RUNNING runs whose process died (its holder is gone from this host, or on another
        host its heartbeat is older than ``stale_after_s``): resumable at once."""
        query = sa.select(Run).where(Run.status == RunStatus.RUNNING.value).order_by(Run.id)
        now = time.time()
        with self._transaction(write=False) as session:
            infos = [self._run_info(run, now) for run in session.scalars(query)]
        return [info for info in infos if info.is_stale]

    def generations(self, run_id: int) -> GenerationCurves:
        """All generation curves of a run, from one query; every fitness blob is checked."""
        with self._transaction(write=False) as session:
            run = Run.find_or_raise(session, run_id, self.location)
            rows = Generation.curves(session, run_id)
            for row in rows:
                self._verified(session, "generations", row, "fitness", run_id=run_id)
            odd = validity.fitness_problem([len(row.fitness) for row in rows])
            if odd is not None:
                raise DamagedRecordError(
                    f"run {run.id} ({run.name}): generations.fitness of generation "
                    f"{rows[odd].generation} holds {len(rows[odd].fitness) / 8:g} values where "
                    f"generation {rows[0].generation} holds {len(rows[0].fitness) / 8:g}, in "
                    f"{self.location}; {_check_hint()}"
                )
        columns = dict(zip(rows[0]._fields, zip(*rows))) if rows else {}

        def column(name: str, dtype: type) -> np.ndarray:
            values = columns.get(name, ())
            if dtype is float:
                values = [math.nan if value is None else value for value in values]
            return np.array(values, dtype=dtype)

        blobs = columns.get("fitness", ())
        fitness = np.frombuffer(b"".join(blobs), dtype=arrays.FLOAT64_LE)
        fitness = fitness.reshape(len(blobs), -1) if blobs else np.empty((0, 0))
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
            return [
                self._merge_event(session, event) for event in MergeEvent.of_run(session, run_id)
            ]

    def get_merge_event(self, event_id: int) -> BranchPoint:
        """A merge event with its post-merge checkpoint and assignment: what a branch needs."""
        with self._transaction(write=False) as session:
            event = MergeEvent.find_or_raise(session, event_id, self.location)
            checkpoint = session.get(CheckpointRow, event.checkpoint_id)
            return BranchPoint(
                self._merge_event(session, event), self._checkpoint(session, checkpoint)
            )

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

    # -- managing runs --------------------------------------------------------------------------

    def branches(self, ref: int | str) -> list[RunInfo]:
        """Every run branched from this one, directly or from its branches, in id order."""
        now = time.time()
        with self._transaction(write=False) as session:
            run = Run.find_or_raise(session, ref, self.location)
            return [self._run_info(r, now) for r in Run.descendants(session, run.id)]

    def delete_runs(
        self, refs: Sequence[int | str], *, confirmed: Collection[int] | None = None
    ) -> list[RunInfo]:
        """Delete runs, their branches (whose history starts in them) and everything stored for
        them, in one transaction; returns what was deleted. A running run is refused (its
        holder is alive on this host, or on another its heartbeat is fresh), and nothing is
        deleted then. Other runs are not touched. ``confirmed``: the ids the user agreed to
        delete; a branch started since is refused, not deleted unasked."""
        now = time.time()
        with self._transaction() as session:
            doomed: dict[int, Run] = {}
            for ref in refs:
                run = Run.find_or_raise(session, ref, self.location, for_update=True)
                for member in (run, *Run.descendants(session, run.id)):
                    doomed[member.id] = member
            unasked = sorted(set(doomed) - set(confirmed)) if confirmed is not None else []
            if unasked:
                listed = ", ".join(f"{i} {doomed[i].name!r}" for i in unasked)
                raise RunInProgressError(
                    f"branched since you were asked: {listed}; nothing deleted (run the "
                    "command again to be asked about every branch)"
                )
            for run in doomed.values():
                if run.status == RunStatus.RUNNING.value:
                    self._refuse_if_held(run, now, force=False, verb="delete")
            deleted = [self._run_info(run, now) for run in sorted(doomed.values(), key=_id)]
            ids = list(doomed)
            batches = sa.select(EvaluationBatch.id).where(EvaluationBatch.run_id.in_(ids))
            session.execute(sa.delete(Evaluation).where(Evaluation.batch_id.in_(batches)))
            session.execute(
                sa.update(Run).where(Run.id.in_(ids)).values(
                    parent_run_id=None, branched_from_merge_id=None
                )
            )
            for model in (EvaluationBatch, MergeEvent, CheckpointRow, RuleAssignment, Generation,
                          RunTag):  # fmt: skip
                session.execute(sa.delete(model).where(model.run_id.in_(ids)))
            session.execute(sa.delete(Run).where(Run.id.in_(ids)))
            session.expunge_all()
            return deleted

    def rename_run(self, ref: int | str, name: str) -> RunInfo:
        """Give a run a new (unique, not all-digit) name."""
        _check_name(name)
        with self._transaction() as session:
            run = Run.find_or_raise(session, ref, self.location, for_update=True)
            if run.name != name:
                self._require_free_name(session, name)
                run.name = name
            return self._run_info(run, time.time())

    def tag_run(
        self, ref: int | str, add: Sequence[str] = (), remove: Sequence[str] = ()
    ) -> RunInfo:
        """Add and remove labels on a run; returns it with its tags."""
        for tag in add:
            _check_tag(tag)
        with self._transaction() as session:
            run = Run.find_or_raise(session, ref, self.location, for_update=True)
            have = {tag.tag: tag for tag in run.tags}
            for tag in remove:
                if tag in have:
                    run.tags.remove(have.pop(tag))
            for tag in add:
                if tag not in have:
                    have[tag] = RunTag(tag=tag)
                    run.tags.append(have[tag])
            session.flush()
            return self._run_info(run, time.time())

    def note_run(self, ref: int | str, note: str | None) -> RunInfo:
        """Set (or with ``None`` or "" clear) a run's free-text note."""
        with self._transaction() as session:
            run = Run.find_or_raise(session, ref, self.location, for_update=True)
            run.note = note or None
            return self._run_info(run, time.time())

    def find_runs(
        self,
        *,
        states: Sequence[str] = (),
        presets: Sequence[str] = (),
        tags: Sequence[str] = (),
        name: str | None = None,
        damaged: list[str] | None = None,
    ) -> list[RunSummary]:
        """:meth:`list_runs` narrowed: any of ``states`` (STALE included) and ``presets``, every
        one of ``tags``, and names matching the shell pattern ``name`` (``*``, ``?``, ``[…]``).
        ``damaged`` as for :meth:`list_runs`."""
        wanted = {state.upper() for state in states}
        return [
            summary
            for summary in self.list_runs(damaged=damaged)
            if (not wanted or summary.run.state in wanted)
            and (not presets or summary.run.preset in presets)
            and set(tags) <= set(summary.run.tags)
            and (name is None or fnmatch.fnmatchcase(summary.run.name, name))
        ]

    # -- database maintenance -------------------------------------------------------------------

    def check(self) -> list[str]:
        """Every problem in the database, one line each; empty when it is sound.

        Each blob against its checksum (one blob in memory at a time); what readers rely on
        beyond that (:mod:`antmorph.store.validity`: JSON that parses, a config that is a
        RunConfig, blob shapes that fit it); and on SQLite the file's own structure (``PRAGMA
        integrity_check``) and its foreign keys.
        """
        problems: list[str] = []
        with self.reading(), self._transaction(write=False) as session:
            names = dict(session.execute(sa.select(Run.id, Run.name)).all())
            problems.extend(validity.json_problems(session, self.location, names))
            for run in session.execute(sa.select(*validity.RUN_COLUMNS).order_by(Run.id)):
                problems.extend(validity.run_problems(session, self.location, run))
            tables = {model.__tablename__: model for model in
                      (Generation, CheckpointRow, RuleAssignment, MergeEvent)}  # fmt: skip
            for table, columns in integrity.BLOBS.items():
                model = tables[table]
                keys = list(model.__table__.primary_key.columns)
                position = [c for c in ("generation", "version") if c in model.__table__.c]
                for key in session.execute(sa.select(*keys).order_by(*keys)).all():
                    blobs = [model.__table__.c[name] for name in columns] + [
                        model.__table__.c[integrity.checksum_column(name)] for name in columns
                    ]
                    query = sa.select(
                        model.__table__.c.run_id,
                        *(model.__table__.c[name] for name in position),
                        *blobs,
                    ).where(*(column == value for column, value in zip(keys, key)))
                    rows = session.execute(query).all()
                    for problem in integrity.scan_rows(rows, table, names):
                        problems.append(problem.message(self.location, hint=False))
            if self._engine.dialect.name == "sqlite":
                connection = session.connection()
                for (result,) in connection.exec_driver_sql("PRAGMA integrity_check"):
                    if result != "ok":
                        problems.append(f"{self.location}: SQLite integrity check: {result}")
                for row in connection.exec_driver_sql("PRAGMA foreign_key_check"):
                    problems.append(
                        f"{self.location}: table {row[0]} row {row[1]} refers to a missing "
                        f"row of {row[2]}"
                    )
        return problems

    def backup(self, destination: str | os.PathLike[str]) -> int:
        """A consistent single-file copy of a SQLite database, while runs write; returns its
        size in bytes. SQLite's online backup copies one snapshot; the copy is then switched out
        of WAL mode, so it is one self-contained file, and checked before it is kept.

        The source is opened as any reader is (:func:`_backup_source`), never ``immutable``: a
        writer that starts during the copy would otherwise fold its WAL into pages being copied.
        The copy is one backup step, inside one read transaction: the writers' checkpoints
        cannot move past it, and their new commits are simply not in the copy."""
        path = sqlite_file(self.url)
        if path is None:
            raise StoreError(
                f"antmorph db backup copies SQLite files; back up {self.location} with the "
                "server's tools (pg_dump)"
            )
        target = os.path.abspath(os.fspath(destination))
        if os.path.exists(target):
            raise StoreError(f"{target} exists; antmorph db backup never overwrites a file")
        partial = f"{target}.partial"
        source = self._backup_source(path)
        try:
            copy = sqlite3.connect(partial)
            try:
                source.backup(copy, pages=-1)  # one step: one snapshot, never restarted
                copy.execute("PRAGMA journal_mode=DELETE")
                verdict = copy.execute("PRAGMA integrity_check").fetchone()[0]
                orphans = copy.execute("PRAGMA foreign_key_check").fetchall()
            finally:
                copy.close()
            if verdict != "ok":
                raise StoreError(f"the copy of {self.location} failed its check: {verdict}")
            if orphans:
                raise StoreError(
                    f"the copy of {self.location} failed its check: table {orphans[0][0]} row "
                    f"{orphans[0][1]} refers to a missing row of {orphans[0][2]}"
                )
            os.replace(partial, target)
        except sqlite3.Error as error:
            raise StoreError(f"cannot back up {self.location} to {target}: {error}") from error
        finally:
            source.close()
            for leftover in (partial, f"{partial}-journal"):
                if os.path.exists(leftover):
                    os.remove(leftover)
        return os.path.getsize(target)

    def _backup_source(self, path) -> sqlite3.Connection:
        """A connection that reads the file as every reader does, with WAL locks: it sees one
        committed state however writers commit and checkpoint meanwhile. In a directory this
        process cannot write, no ``-shm`` (the locks) can be made: it is the read-only
        connection every read there uses, which is a snapshot only while nobody writes."""
        if self.read_only:
            return open_sqlite_read_only(path)
        return sqlite3.connect(path, timeout=BUSY_TIMEOUT_S)

    # -- helpers --------------------------------------------------------------------------------

    def _liveness(self, run: Run) -> Liveness:
        return liveness.liveness(_holder(run))

    def _is_stale(self, run: Run, now: float) -> bool:
        """A RUNNING run whose process died: its holder is gone from this host, or (holder on
        another host, or none recorded) its heartbeat is older than ``stale_after_s``."""
        if run.status != RunStatus.RUNNING.value:
            return False
        state = self._liveness(run)
        if state is not Liveness.UNKNOWN:
            return state is Liveness.GONE
        return now - run.heartbeat_at > self.stale_after_s

    def _refuse_if_held(self, run: Run, now: float, *, force: bool, verb: str = "resume") -> None:
        """Raise :class:`RunInProgressError` unless the RUNNING run's process is known dead."""
        holder, age = _holder(run), now - run.heartbeat_at
        state = self._liveness(run)
        if state is Liveness.GONE:
            return
        if state is Liveness.ALIVE:
            raise RunInProgressError(
                f"run {run.name!r} is running: process {holder.pid} on this host holds it "
                f"(heartbeat {age:.0f} s ago); stop it first (Ctrl-C, or kill {holder.pid}), "
                f"then {verb} it"
            )
        if force or age > self.stale_after_s:
            return
        who = holder.describe() if holder is not None else "a process antmorph did not record"
        raise RunInProgressError(
            f"run {run.name!r} is held by {who}, which cannot be checked from "
            f"{liveness.this_process().host}, and its heartbeat is {age:.0f} s old (stale after "
            f"{self.stale_after_s:.0f} s); {verb} it once that process has stopped"
            + (", or with --force if you know it is dead" if verb == "resume" else "")
        )

    def _held_run(self, session: Session, run_id: int) -> Run:
        """The run this process writes, locked, once it is sure it still holds it. A run deleted
        under it (``rm`` refuses a live holder: by hand, then) is :class:`RunDeletedError`, one
        taken over :class:`RunTakenOverError`; either way the holder stops, storing nothing."""
        if run_id not in self._held:  # not a run this store made or resumed: look it up
            run = Run.find_or_raise(session, run_id, self.location, for_update=True)
        elif (run := Run.find(session, run_id, for_update=True)) is None:
            raise RunDeletedError(
                f"run {run_id} ({self._held[run_id]}) was deleted while it trained; nothing "
                "more is stored"
            )
        self._require_holder(run)
        self._held[run.id] = run.name  # renamed meanwhile: the holder's lines use the new name
        return run

    def _require_holder(self, run: Run) -> None:
        """Refuse a write from a process that no longer holds the run (it was resumed elsewhere
        with ``--force``): it stops instead of writing a generation twice."""
        holder = _holder(run)
        if holder is not None and not liveness.is_this_process(holder):
            raise RunTakenOverError(
                f"run {run.name!r} in {self.location} is now held by {holder.describe()}; "
                f"this process ({os.getpid()}) stopped writing it"
            )

    def _require_free_name(self, session: Session, name: str) -> None:
        if Run.find_by_name(session, name) is not None:
            raise DuplicateRunNameError(f"a run named {name!r} already exists in {self.location}")

    def _verified(
        self, session: Session, table: str, row: Any, column: str, run_id: int | None = None
    ) -> bytes:
        """The blob ``row.<column>`` once it matches its checksum; else :class:`CorruptBlobError`
        naming the run, where in it, and the column."""
        blob = getattr(row, column)
        stored = getattr(row, integrity.checksum_column(column))
        if integrity.matches(blob, stored):
            return blob
        run_id = row.run_id if run_id is None else run_id
        run = session.get(Run, run_id)
        problem = integrity.BlobProblem(
            table, column, run_id, None if run is None else run.name,
            integrity.position(table, row), missing=stored is None,
        )  # fmt: skip
        raise CorruptBlobError(problem.message(self.location))

    def _checkpoint(self, session: Session, row: CheckpointRow) -> Checkpoint:
        state = self._verified(session, "checkpoints", row, "state")
        assignment = row.rule_assignment
        rule_index = (
            None
            if assignment is None
            else self._verified(session, "rule_assignments", assignment, "rule_index")
        )
        return Checkpoint(
            run_id=row.run_id,
            generation=row.generation,
            state=state,
            assignment=None if rule_index is None else arrays.decode_indices(rule_index),
            assignment_version=None if assignment is None else assignment.version,
        )

    def _merge_event(self, session: Session, event: MergeEvent) -> MergeEventRecord:
        def blob(column: str) -> bytes:
            return self._verified(session, "merge_events", event, column)

        try:
            return self._decoded_merge_event(event, blob)
        except (ValueError, TypeError, EOFError) as error:  # numpy's words for a bad npy record
            run = session.get(Run, event.run_id)
            raise DamagedRecordError(
                f"run {event.run_id} ({None if run is None else run.name}): the merge event of "
                f"generation {event.generation} does not decode ({error}), in {self.location}; "
                f"{_check_hint()}"
            ) from error

    @staticmethod
    def _decoded_merge_event(event: MergeEvent, blob) -> MergeEventRecord:
        return MergeEventRecord(
            id=event.id,
            run_id=event.run_id,
            generation=event.generation,
            rules_before=event.rules_before,
            rules_after=event.rules_after,
            rule_table_before=arrays.decode_array(blob("rule_table_before")),
            rule_table_after=arrays.decode_array(blob("rule_table_after")),
            inertia=event.inertia,
            cluster_sizes=arrays.decode_indices(blob("cluster_sizes")),
            recorded_at=event.recorded_at,
        )

    def _require_readable(self, run: Run) -> None:
        """Refuse, naming the run, a run whose stored config or provenance does not parse."""
        for column in ("config", "provenance"):
            value = getattr(run, column)
            if isinstance(value, integrity.UnreadableJSON):
                raise self._damaged(run, column, value)

    def _damaged(self, run: Run, what: str, value: integrity.UnreadableJSON) -> StoreError:
        return DamagedRecordError(
            f"run {run.id} ({run.name}): stored {what} is not valid JSON ({value.reason}), in "
            f"{self.location}; {_check_hint()}"
        )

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
            holder=None if run.holder_pid is None else f"{run.holder_pid}@{run.holder_host}",
            tags=tuple(sorted(tag.tag for tag in run.tags)),
            note=run.note,
        )

    def _resume_point(self, session: Session, run: Run) -> Checkpoint | None:
        own = CheckpointRow.latest(session, run.id)
        if own is not None:
            return self._checkpoint(session, own)
        if run.branched_from_merge_id is None:
            return None
        event = session.get(MergeEvent, run.branched_from_merge_id)
        if event is None:  # only a database edited by hand gets here (a foreign key keeps it)
            raise StoreError(
                f"run {run.name!r} in {self.location} branched from merge event "
                f"{run.branched_from_merge_id}, which is gone: it has no state to resume from"
            )
        return self._checkpoint(session, session.get(CheckpointRow, event.checkpoint_id))


def _add_session(
    session: Session, run_id: int, kind: str, generation: int, provenance: dict[str, Any],
    now: float,
) -> None:
    session.add(RunSession(
        run_id=run_id, kind=kind, generation=int(generation), recorded_at=now,
        provenance=provenance,
    ))  # fmt: skip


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


def _id(run: Run) -> int:
    return run.id


def _holder(run: Run) -> Holder | None:
    if run.holder_pid is None or run.holder_host is None:
        return None
    return Holder(run.holder_host, run.holder_pid, run.holder_start)


def _holder_columns(holder: Holder) -> dict[str, Any]:
    return {"holder_host": holder.host, "holder_pid": holder.pid, "holder_start": holder.start}


def _check_hint() -> str:
    """The hint of a damaged record, naming the database as the user did (antmorph.text)."""
    from antmorph.text import command

    return f"`{command('db', 'check')}` lists every damaged record"


def _check_name(name: str) -> None:
    """Names are what people type and read back: not empty, no surrounding spaces or control
    characters (antmorph.text.name_problem), not all digits (those read as run ids)."""
    from antmorph.text import name_problem, shown

    if len(name) > 256:
        raise InvalidRunNameError(f"a run name has at most 256 characters, got {len(name):,}")
    problem = name_problem(name)
    if problem is not None:
        raise InvalidRunNameError(problem)
    if name.isdigit():
        raise InvalidRunNameError(
            f"a run name cannot be all digits ({shown(name)} would read as a run id); "
            f"try {shown('run-' + name)}"
        )


def _check_tag(tag: str) -> None:
    from antmorph.text import name_problem, shown

    if not tag or name_problem(tag, "a tag") is not None or len(tag) > MAX_TAG_LENGTH:
        raise InvalidRunNameError(
            f"a tag is 1 to {MAX_TAG_LENGTH} characters without surrounding spaces or control "
            f"characters, got {shown(tag)}"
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
    from antmorph.text import plural

    counts = ((len(definition.get("bodies", ())), "body"),
              (definition.get("episodes"), "episode"), (definition.get("max_steps"), "step"))
    return " × ".join(plural(n, noun) if isinstance(n, int) else f"{n} {noun}s"
                      for n, noun in counts)  # fmt: skip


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
