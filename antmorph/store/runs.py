"""The run repository: runs, their generations, checkpoints, merges, sessions and holders.

:class:`RunRepository` is what the run loop writes and what every report reads. Each method is
one :meth:`~antmorph.store.database.Database.transaction` of its :attr:`~RunRepository.db`.

The run loop:

- :meth:`~RunRepository.create_run` (a RUNNING run held by this process, with its first
  provenance record and rule assignment), :meth:`~RunRepository.record_generation` (a
  generation, its checkpoint, its merge and the heartbeat, committed together: the last
  checkpoint is always the last committed generation), :meth:`~RunRepository.heartbeat`,
  :meth:`~RunRepository.set_status`;
- :meth:`~RunRepository.resume_run` (take a run over from a dead holder, back to its last
  checkpoint) and :meth:`~RunRepository.record_resume`.

Reads: :meth:`~RunRepository.get_run`, :meth:`~RunRepository.list_runs`,
:meth:`~RunRepository.stale_runs`, :meth:`~RunRepository.generations`,
:meth:`~RunRepository.merge_events`, :meth:`~RunRepository.get_merge_event`,
:meth:`~RunRepository.latest_checkpoint`, :meth:`~RunRepository.kept_checkpoints`,
:meth:`~RunRepository.provenance_history`, :meth:`~RunRepository.lineage`,
:meth:`~RunRepository.branches`.

A run is written only by the process that holds it (:mod:`antmorph.store.liveness`): a holder
whose run was taken over or deleted stops, storing nothing. Every blob is checked against its
CRC-32 when it is read (:mod:`antmorph.store.integrity`). The helpers here (run records, blob
checks, holder checks) are shared by the repositories built on this one
(:mod:`antmorph.store.evaluations`, :mod:`antmorph.store.admin`).
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy.orm import Session

from antmorph.errors import option
from antmorph.store import arrays, integrity, liveness, validity
from antmorph.store.database import Database
from antmorph.store.errors import (
    CorruptBlobError,
    DamagedRecordError,
    DuplicateRunNameError,
    InvalidRunNameError,
    RunDeletedError,
    RunFinishedError,
    RunInProgressError,
    RunTakenOverError,
    StoreError,
)
from antmorph.store.liveness import Holder, Liveness
from antmorph.store.models import (
    CheckpointRow,
    GenerationRow,
    MergeEventRow,
    RuleAssignmentRow,
    RunRow,
    RunSessionRow,
)
from antmorph.store.provenance import collect_provenance, config_hash
from antmorph.store.records import (
    PACE_GENERATIONS,
    BranchPoint,
    BranchStart,
    Checkpoint,
    GenerationCurves,
    GenerationRecord,
    Lineage,
    MergeEvent,
    MergeRecord,
    ProvenanceRecord,
    RunInfo,
    RunStatus,
    RunSummary,
    seconds_per_generation,
)

DEFAULT_STALE_AFTER_S = 300.0
"""A RUNNING run held by a process on another host is taken as dead once its heartbeat is this
old (the run loop beats at least once per generation; a generation at pop 500 takes well under a
minute). On the holder's own host, liveness is checked directly and the heartbeat is not needed."""


class RunRepository:
    """The runs of one :class:`~antmorph.store.database.Database` (module docstring).

    ``stale_after_s``: how old a heartbeat makes a RUNNING run held on another host dead. The
    repository remembers the runs it created or resumed (it writes them as their holder).
    """

    def __init__(self, db: Database, *, stale_after_s: float = DEFAULT_STALE_AFTER_S) -> None:
        self.db = db
        self.url = db.url
        self.location = db.location
        self.read_only = db.read_only
        self.stale_after_s = stale_after_s
        self._held: dict[int, str] = {}  # run id -> name, of the runs this store writes as holder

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
        continues: BranchStart | None = None,
        numbered: bool = False,
    ) -> int:
        """A new RUNNING run; returns its id.

        ``numbered``: ``name`` is a default, not one a user typed: where a run has it, the run
        gets the first of ``NAME-2``, ``NAME-3`` … that none has (chosen in the transaction that
        stores it, so two processes starting at once never pick the same).

        ``initial_assignment`` is version 0 of the rule assignment (``None`` for a static
        network). A branch names its merge event; its parent is that event's run. A branch from
        a generation (``continues``) names its parent run, and its first checkpoint (with the
        merge due then, if any) is written with it: the run resumes from its own rows from the
        start, and its ``branch`` session's first generation says where it took over. Its first
        provenance record (``start``, or ``branch``) is written with it.
        """
        if branched_from_merge_id is not None and continues is not None:
            raise ValueError("a branch starts from a merge event or from a generation, not both")
        now = time.time()
        check_name(name)
        holder = liveness.this_process()
        provenance = collect_provenance() if provenance is None else provenance
        with self.db.transaction() as session:
            name = _first_free(session, name) if numbered else name
            self._require_free_name(session, name)
            parent_run_id, first_generation = None, 0
            if branched_from_merge_id is not None:
                event = MergeEventRow.find_or_raise(session, branched_from_merge_id, self.location)
                parent_run_id, first_generation = event.run_id, event.generation + 1
            elif continues is not None:  # the parent, read in this transaction: not deleted since
                parent = RunRow.find_or_raise(session, continues.run_id, self.location)
                parent_run_id, first_generation = parent.id, continues.generation + 1
            run = RunRow(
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
            kind = "start" if parent_run_id is None else "branch"
            _add_session(session, run.id, kind, first_generation, provenance, now)
            if initial_assignment is not None:
                rule_index = arrays.encode_indices(initial_assignment)
                session.add(
                    RuleAssignmentRow(
                        run_id=run.id,
                        version=0,
                        rule_index=rule_index,
                        rule_index_crc32=integrity.checksum(rule_index),
                    )
                )
            if continues is not None:
                _add_checkpoint(
                    session,
                    run.id,
                    continues.generation,
                    continues.state,
                    continues.merge,
                    continues.keep_every,
                    now,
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
        with self.db.transaction() as session:
            run = self._held_run(session, run_id)
            session.add(
                GenerationRow(
                    run_id=run_id,
                    generation=index,
                    **fitness_summary(generation.fitness),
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
            run.heartbeat_at = now
            return _add_checkpoint(session, run_id, index, checkpoint, merge, keep_every, now)

    def latest_checkpoint(self, run_id: int) -> Checkpoint | None:
        """Where the run would resume: its last checkpoint, or for a branch that has none yet,
        the post-merge checkpoint it branched from; ``None`` for a run with nothing done."""
        with self.db.transaction(write=False) as session:
            return self._resume_point(session, RunRow.find_or_raise(session, run_id, self.location))

    def record_resume(self, run_id: int, provenance: dict[str, Any] | None = None) -> int:
        """Keep the provenance of this process's resume of a run (which it holds, after
        :meth:`resume_run`); returns the first generation it will compute."""
        provenance = collect_provenance() if provenance is None else provenance
        with self.db.transaction() as session:
            run = RunRow.find_or_raise(session, run_id, self.location, for_update=True)
            self._require_holder(run)
            checkpoint = CheckpointRow.latest(session, run.id)
            if checkpoint is not None:
                first = checkpoint.generation + 1
            elif run.branched_from_merge_id is not None:
                event = session.get(MergeEventRow, run.branched_from_merge_id)
                assert event is not None  # a foreign key keeps the event a branch came from
                first = event.generation + 1
            else:
                first = 0
            _add_session(session, run.id, "resume", first, provenance, time.time())
            return first

    def provenance_history(self, run_id: int) -> list[ProvenanceRecord]:
        """What the run was made with and resumed under: one record per start, branch and
        resume, oldest first. A run made before schema 5 has one, from its stored provenance."""
        with self.db.transaction(write=False) as session:
            run = RunRow.find_or_raise(session, run_id, self.location)
            records = [
                ProvenanceRecord(row.kind, row.recorded_at, row.generation, row.provenance)
                for row in RunSessionRow.of_run(session, run_id)
            ]
        for record in records:
            if isinstance(record.provenance, integrity.UnreadableJSON):
                raise self._damaged(run, f"provenance of its {record.kind}", record.provenance)
        return records

    def kept_checkpoints(self, run_id: int) -> dict[int, Checkpoint]:
        """Every checkpoint the run keeps (its snapshots and its rolling latest), by generation;
        a branch's post-merge starting point is not among them (see :meth:`latest_checkpoint`)."""
        with self.db.transaction(write=False) as session:
            RunRow.find_or_raise(session, run_id, self.location)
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
        with self.db.transaction() as session:
            run = RunRow.find_or_raise(session, run_id, self.location, for_update=True)
            if run.status == RunStatus.FINISHED.value:
                raise RunFinishedError(
                    f"run {run.id} ({run.name}) is FINISHED; nothing to resume (branch or "
                    "evaluate it)"
                )
            if run.status == RunStatus.RUNNING.value:
                self._refuse_if_held(run, now, force=force)
            checkpoint = self._resume_point(session, run)
            last = checkpoint.generation if checkpoint is not None else -1
            for model in (MergeEventRow, CheckpointRow, RuleAssignmentRow, GenerationRow):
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
        with self.db.transaction() as session:
            run = self._held_run(session, run_id)
            run.status = status.value
            run.ended_at = time.time()
            return self._run_info(run, run.ended_at)

    def heartbeat(self, run_id: int) -> None:
        """Say the run's process is alive (``record_generation`` does this too)."""
        with self.db.transaction() as session:
            run = self._held_run(session, run_id)
            run.heartbeat_at = time.time()

    # -- lookups and reports --------------------------------------------------------------------

    def held_name(self, run_id: int) -> str | None:
        """The name of a run this store holds, as its last commit read it (a run renamed while
        it trains: the new name), for the lines that report on it; None for one it does not."""
        return self._held.get(run_id)

    def get_run(self, ref: int | str, *, readable: bool = True) -> RunInfo:
        """A run by id or name; :class:`DamagedRecordError` naming it if its stored config or
        provenance does not parse (``readable=False``: no matter, for ``antmorph rm``, whose
        RunInfo then holds :class:`~antmorph.store.integrity.UnreadableJSON` there)."""
        with self.db.transaction(write=False) as session:
            run = RunRow.find_or_raise(session, ref, self.location)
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
        with self.db.transaction(write=False) as session:
            for run, last, best in session.execute(RunRow.select_with_progress()):
                try:
                    self._require_readable(run)
                except DamagedRecordError as error:
                    if damaged is None:
                        raise
                    damaged.append(str(error))
                    continue
                info = self._run_info(run, now)
                pace = self._pace(session, run.id) if info.state == "RUNNING" else None
                summaries.append(RunSummary(info, last, best, pace))
        return summaries

    def pace(self, run_id: int) -> float | None:
        """The run's seconds per generation over its last PACE_GENERATIONS (None: none stored
        that took any time), whatever its state."""
        with self.db.transaction(write=False) as session:
            return self._pace(session, run_id)

    @staticmethod
    def _pace(session: Session, run_id: int) -> float | None:
        query = (
            sa.select(GenerationRow.wall_time_s)
            .where(GenerationRow.run_id == run_id)
            .order_by(GenerationRow.generation.desc())
            .limit(PACE_GENERATIONS)
        )
        return seconds_per_generation([t for (t,) in session.execute(query)][::-1])

    def stale_runs(self) -> list[RunInfo]:
        """RUNNING runs whose process died (its holder is gone from this host, or on another
        host its heartbeat is older than ``stale_after_s``): resumable at once."""
        query = (
            sa.select(RunRow).where(RunRow.status == RunStatus.RUNNING.value).order_by(RunRow.id)
        )
        now = time.time()
        with self.db.transaction(write=False) as session:
            infos = [self._run_info(run, now) for run in session.scalars(query)]
        return [info for info in infos if info.is_stale]

    def generations(self, run_id: int) -> GenerationCurves:
        """All generation curves of a run, from one query; every fitness blob is checked."""
        with self.db.transaction(write=False) as session:
            run = RunRow.find_or_raise(session, run_id, self.location)
            rows = GenerationRow.curves(session, run_id)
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
            values: Sequence[Any] = columns.get(name, ())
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

    def merge_events(self, run_id: int) -> list[MergeEvent]:
        """The merges of a run in generation order."""
        with self.db.transaction(write=False) as session:
            RunRow.find_or_raise(session, run_id, self.location)
            return [
                self._merge_event(session, event) for event in MergeEventRow.of_run(session, run_id)
            ]

    def get_merge_event(self, event_id: int) -> BranchPoint:
        """A merge event with its post-merge checkpoint and assignment: what a branch needs."""
        with self.db.transaction(write=False) as session:
            event = MergeEventRow.find_or_raise(session, event_id, self.location)
            checkpoint = session.get(CheckpointRow, event.checkpoint_id)
            assert checkpoint is not None  # a merge's checkpoint is kept for good
            return BranchPoint(
                self._merge_event(session, event), self._checkpoint(session, checkpoint)
            )

    def lineage(self, run_id: int) -> Lineage:
        """The parent chain (parent first) and the direct children of a run."""
        now = time.time()
        with self.db.transaction(write=False) as session:
            run = RunRow.find_or_raise(session, run_id, self.location)
            return Lineage(
                self._run_info(run, now),
                tuple(self._run_info(r, now) for r in RunRow.ancestors(session, run.id)),
                tuple(self._run_info(r, now) for r in RunRow.children(session, run.id)),
                _branched_after(session, run),
            )

    def branches(self, ref: int | str) -> list[RunInfo]:
        """Every run branched from this one, directly or from its branches, in id order."""
        now = time.time()
        with self.db.transaction(write=False) as session:
            run = RunRow.find_or_raise(session, ref, self.location)
            return [self._run_info(r, now) for r in RunRow.descendants(session, run.id)]

    # -- helpers --------------------------------------------------------------------------------

    def _liveness(self, run: RunRow) -> Liveness:
        return liveness.liveness(_holder(run))

    def _is_stale(self, run: RunRow, now: float) -> bool:
        """A RUNNING run whose process died: its holder is gone from this host, or (holder on
        another host, or none recorded) its heartbeat is older than ``stale_after_s``."""
        if run.status != RunStatus.RUNNING.value:
            return False
        state = self._liveness(run)
        if state is not Liveness.UNKNOWN:
            return state is Liveness.GONE
        return now - run.heartbeat_at > self.stale_after_s

    def _refuse_if_held(
        self, run: RunRow, now: float, *, force: bool, verb: str = "resume"
    ) -> None:
        """Raise :class:`RunInProgressError` unless the RUNNING run's process is known dead."""
        holder, age = _holder(run), now - run.heartbeat_at
        state = self._liveness(run)
        if state is Liveness.GONE:
            return
        if state is Liveness.ALIVE:
            assert holder is not None  # only a recorded process is known to be alive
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
            + (f", or with {option('force')} if you know it is dead" if verb == "resume" else "")
        )

    def _held_run(self, session: Session, run_id: int) -> RunRow:
        """The run this process writes, locked, once it is sure it still holds it. A run deleted
        under it (``rm`` refuses a live holder: by hand, then) is :class:`RunDeletedError`, one
        taken over :class:`RunTakenOverError`; either way the holder stops, storing nothing."""
        if run_id not in self._held:  # not a run this store made or resumed: look it up
            run = RunRow.find_or_raise(session, run_id, self.location, for_update=True)
        else:
            found = RunRow.find(session, run_id, for_update=True)
            if found is None:
                raise RunDeletedError(
                    f"run {run_id} ({self._held[run_id]}) was deleted while it trained; nothing "
                    "more is stored"
                )
            run = found
        self._require_holder(run)
        self._held[run.id] = run.name  # renamed meanwhile: the holder's lines use the new name
        return run

    def _require_holder(self, run: RunRow) -> None:
        """Refuse a write from a process that no longer holds the run (it was resumed elsewhere
        with ``--force``): it stops instead of writing a generation twice."""
        holder = _holder(run)
        if holder is not None and not liveness.is_this_process(holder):
            raise RunTakenOverError(
                f"run {run.name!r} in {self.location} is now held by {holder.describe()}; "
                f"this process ({os.getpid()}) stopped writing it"
            )

    def _require_free_name(self, session: Session, name: str) -> None:
        if RunRow.find_by_name(session, name) is not None:
            raise DuplicateRunNameError(f"a run named {name!r} already exists in {self.location}")

    def _verified(
        self, session: Session, table: str, row: Any, column: str, run_id: int | None = None
    ) -> bytes:
        """The blob ``row.<column>`` once it matches its checksum; else :class:`CorruptBlobError`
        naming the run, where in it, and the column."""
        blob: bytes = getattr(row, column)
        stored = getattr(row, integrity.checksum_column(column))
        if integrity.matches(blob, stored):
            return blob
        run_id = row.run_id if run_id is None else run_id
        run = session.get(RunRow, run_id)
        problem = integrity.BlobProblem(
            table,
            column,
            run_id,
            None if run is None else run.name,
            integrity.position(table, row),
            missing=stored is None,
        )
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

    def _merge_event(self, session: Session, event: MergeEventRow) -> MergeEvent:
        def blob(column: str) -> bytes:
            return self._verified(session, "merge_events", event, column)

        try:
            return self._decoded_merge_event(event, blob)
        except (ValueError, TypeError, EOFError) as error:  # numpy's words for a bad npy record
            run = session.get(RunRow, event.run_id)
            raise DamagedRecordError(
                f"run {event.run_id} ({None if run is None else run.name}): the merge event of "
                f"generation {event.generation} does not decode ({error}), in {self.location}; "
                f"{_check_hint()}"
            ) from error

    @staticmethod
    def _decoded_merge_event(event: MergeEventRow, blob: Callable[[str], bytes]) -> MergeEvent:
        return MergeEvent(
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

    def _require_readable(self, run: RunRow) -> None:
        """Refuse, naming the run, a run whose stored config or provenance does not parse or is
        not a JSON object (:class:`~antmorph.store.integrity.UnreadableJSON` either way)."""
        for column in ("config", "provenance"):
            value = getattr(run, column)
            if isinstance(value, integrity.UnreadableJSON):
                raise self._damaged(run, column, value)

    def _damaged(self, run: RunRow, what: str, value: integrity.UnreadableJSON) -> StoreError:
        return DamagedRecordError(
            f"run {run.id} ({run.name}): stored {what} is {value.what} ({value.reason}), in "
            f"{self.location}; {_check_hint()}"
        )

    def _run_info(self, run: RunRow, now: float) -> RunInfo:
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

    def _resume_point(self, session: Session, run: RunRow) -> Checkpoint | None:
        own = CheckpointRow.latest(session, run.id)
        if own is not None:
            return self._checkpoint(session, own)
        if run.branched_from_merge_id is None:
            return None
        event = session.get(MergeEventRow, run.branched_from_merge_id)
        if event is None:  # only a database edited by hand gets here (a foreign key keeps it)
            raise StoreError(
                f"run {run.name!r} in {self.location} branched from merge event "
                f"{run.branched_from_merge_id}, which is gone: it has no state to resume from"
            )
        checkpoint = session.get(CheckpointRow, event.checkpoint_id)
        assert checkpoint is not None  # a merge's checkpoint is kept for good
        return self._checkpoint(session, checkpoint)


def _add_checkpoint(
    session: Session,
    run_id: int,
    index: int,
    state: bytes,
    merge: MergeRecord | None,
    keep_every: int | None,
    now: float,
) -> int | None:
    """The checkpoint after generation ``index`` (after its merge), with the merge's rule
    assignment and event: kept for good at a merge and after every ``keep_every``-th generation,
    else the run's rolling latest. Returns the merge event's id."""
    index = int(index)
    assignment = RuleAssignmentRow.latest(session, run_id)
    if merge is not None:
        rule_index = arrays.encode_indices(merge.assignment)
        assignment = RuleAssignmentRow(
            run_id=run_id,
            version=assignment.version + 1 if assignment else 0,
            generation=index,
            rule_index=rule_index,
            rule_index_crc32=integrity.checksum(rule_index),
        )
        session.add(assignment)
    periodic = keep_every is not None and (index + 1) % keep_every == 0
    kept = "merge" if merge is not None else "periodic" if periodic else None
    saved = CheckpointRow(
        run_id=run_id,
        generation=index,
        rule_assignment=assignment,
        kept=kept,
        recorded_at=now,
        state=state,
        state_crc32=integrity.checksum(state),
    )
    session.add(saved)
    if merge is None:
        return None
    assert assignment is not None  # the merge's, made above
    session.flush()
    blobs = {
        "cluster_sizes": arrays.encode_indices(merge.cluster_sizes),
        "rule_table_before": arrays.encode_array(merge.rule_table_before),
        "rule_table_after": arrays.encode_array(merge.rule_table_after),
    }
    event = MergeEventRow(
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


def _add_session(
    session: Session,
    run_id: int,
    kind: str,
    generation: int,
    provenance: dict[str, Any],
    now: float,
) -> None:
    session.add(
        RunSessionRow(
            run_id=run_id,
            kind=kind,
            generation=int(generation),
            recorded_at=now,
            provenance=provenance,
        )
    )


def _branched_after(session: Session, run: RunRow) -> int | None:
    """The parent's generation a branch continues after: its merge event's, or, for a branch
    from a generation, the one before the first its ``branch`` session computed."""
    if run.branched_from_merge_id is not None:
        event = session.get(MergeEventRow, run.branched_from_merge_id)
        return None if event is None else event.generation
    if run.parent_run_id is None:
        return None
    first = next((s for s in RunSessionRow.of_run(session, run.id) if s.kind == "branch"), None)
    return None if first is None else first.generation - 1


def fitness_summary(fitness: np.ndarray) -> dict[str, Any]:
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


def _holder(run: RunRow) -> Holder | None:
    if run.holder_pid is None or run.holder_host is None:
        return None
    return Holder(run.holder_host, run.holder_pid, run.holder_start)


def _holder_columns(holder: Holder) -> dict[str, Any]:
    return {"holder_host": holder.host, "holder_pid": holder.pid, "holder_start": holder.start}


def _check_hint() -> str:
    """The hint of a damaged record, naming the database as the user did (antmorph.text)."""
    from antmorph.text import command

    return f"`{command('db', 'check')}` lists every damaged record"


def _first_free(session: Session, base: str) -> str:
    """``base``, or the first of ``base-2``, ``base-3`` … that no run has."""
    names = (base if number == 1 else f"{base}-{number}" for number in itertools.count(1))
    return next(name for name in names if RunRow.find_by_name(session, name) is None)


def check_name(name: str) -> None:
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
