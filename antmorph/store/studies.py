"""The study repository: create a study from a plan, claim ready tasks, record how they end.

:class:`StudyStore` (one per database, path or URL, or over a :class:`RunStore`'s or any
:class:`~antmorph.store.database.Database`) offers:

- :meth:`~StudyStore.create` (store a plan; the same plan again changes nothing),
  :meth:`~StudyStore.get` (a :class:`StudyInfo` with every :class:`TaskInfo`),
  :meth:`~StudyStore.names`, :meth:`~StudyStore.set_throughput`,
  :meth:`~StudyStore.set_report_dir`, :meth:`~StudyStore.retry_failed`;
- :meth:`~StudyStore.claim` (take the first free task whose dependencies are met),
  :meth:`~StudyStore.heartbeat`, and how a claimed task ends: :meth:`~StudyStore.finish`
  (DONE), :meth:`~StudyStore.release` (back to PENDING), :meth:`~StudyStore.fail` (FAILED);
  a task taken over meanwhile is :class:`TaskLostError`.

A task is in one :class:`TaskState`, stored as its string (PENDING, RUNNING, DONE, FAILED).

Claiming is safe with any number of `study run` processes on any number of machines sharing one
database: a process reads the study's tasks, picks the first free one whose dependencies are met,
and takes it with ``UPDATE … WHERE id = :id AND claim = :seen`` in a write transaction (SQLite:
``BEGIN IMMEDIATE``, one writer at a time; PostgreSQL: the row lock of the UPDATE, after which
the loser's WHERE no longer matches). Exactly one process sees one row changed. A task is free
when PENDING, or RUNNING with a holder known dead (:mod:`antmorph.store.liveness`: gone from this
host, or on another host with a heartbeat older than the grace period). A live holder's task is
never taken.
"""

from __future__ import annotations

import difflib
import enum
import os
import time
from dataclasses import dataclass
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import URL
from sqlalchemy.orm import Session

from antmorph.errors import ConfigError
from antmorph.store import liveness as live
from antmorph.store.database import Database
from antmorph.store.errors import StoreError
from antmorph.store.models import (
    MergeEventRow,
    RunRow,
    StudyRow,
    StudyTaskDependencyRow,
    StudyTaskRow,
)
from antmorph.store.records import Plan
from antmorph.store.runs import DEFAULT_STALE_AFTER_S, RunRepository

Depends = dict[int, list[tuple[int, int | None]]]
"""Task id → (the task it waits for, the merge generation it waits for or None: its end)."""


class TaskState(str, enum.Enum):
    """Where a study task is; the value is what ``study_tasks.state`` stores. A member equals its
    string (``TaskState.DONE == "DONE"``) and prints as it."""

    PENDING = "PENDING"
    RUNNING = "RUNNING"
    DONE = "DONE"
    FAILED = "FAILED"

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)


PENDING, RUNNING, DONE, FAILED = TaskState


class UnknownStudyError(StoreError):
    """No study of that name."""


class TaskLostError(StoreError):
    """This process no longer holds a task (another process took it over as dead)."""


@dataclass(frozen=True)
class TaskInfo:
    id: int
    key: str
    kind: str
    spec: dict[str, Any]
    cost_steps: int
    state: TaskState
    claim: int
    holder: str | None
    attempts: int
    started_at: float | None
    finished_at: float | None
    error: str | None
    depends: tuple[str, ...]
    stale: bool = False  # RUNNING, but its holder is dead: the next claim takes it


@dataclass(frozen=True)
class StudyInfo:
    id: int
    name: str
    settings: dict[str, Any]
    plan_hash: str
    created_at: float
    throughput: dict[str, Any] | None
    tasks: tuple[TaskInfo, ...]

    def counts(self) -> dict[str, int]:
        return {state.value: sum(task.state == state for task in self.tasks) for state in TaskState}

    @property
    def done(self) -> bool:
        return all(task.state == DONE for task in self.tasks)


class StudyStore:
    """The studies of one database, opened as :class:`RunStore` opens it (never created).

    ``target`` is a path or URL (its own :class:`~antmorph.store.database.Database`, closed
    with the StudyStore), or a :class:`~antmorph.store.database.Database` or a store over one
    (a :class:`RunStore`), whose database it shares and leaves open.
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | URL | Database | RunRepository | None,
        *,
        stale_after_s: float = DEFAULT_STALE_AFTER_S,
    ) -> None:
        if isinstance(target, RunRepository):
            target = target.db
        self._owns_db = not isinstance(target, Database)
        self.db: Database = (
            target if isinstance(target, Database) else Database(target, create=False)
        )
        self.url = self.db.url
        self.location = self.db.location
        self.stale_after_s = stale_after_s

    def close(self) -> None:
        if self._owns_db:
            self.db.close()

    def __enter__(self) -> StudyStore:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- the plan -------------------------------------------------------------------------------

    def create(self, plan: Plan) -> tuple[int, bool]:
        """Store the plan; (study id, whether it was new). The same plan again changes nothing;
        another plan under an existing name is a ValueError, with nothing written."""
        with self.db.transaction() as session:
            existing = session.scalars(
                sa.select(StudyRow).where(StudyRow.name == plan.name)
            ).first()
            if existing is not None:
                if existing.plan_hash != plan.hash:
                    raise ConfigError(
                        f"a study named {plan.name!r} exists in {self.location} with another "
                        f"plan ({_differences(existing.settings, plan.settings)}); choose another "
                        "name, or run the existing one"
                    )
                return existing.id, False
            study = StudyRow(
                name=plan.name,
                settings=plan.settings,
                plan_hash=plan.hash,
                created_at=time.time(),
                throughput=None,
            )
            session.add(study)
            session.flush()
            ids = {}
            for position, task in enumerate(plan.tasks):
                row = StudyTaskRow(
                    study_id=study.id,
                    key=task.key,
                    kind=task.kind,
                    position=position,
                    spec=task.spec,
                    cost_steps=task.cost_steps,
                    state=PENDING.value,
                    claim=0,
                    attempts=0,
                )
                session.add(row)
                session.flush()
                ids[task.key] = row.id
            for task in plan.tasks:
                for key, merge_generation in task.depends:
                    session.add(
                        StudyTaskDependencyRow(
                            task_id=ids[task.key],
                            depends_on_id=ids[key],
                            merge_generation=merge_generation,
                        )
                    )
            return study.id, True

    def get(self, name: str) -> StudyInfo:
        with self.db.transaction(write=False) as session:
            study = self._find(session, name)
            return self._info(session, study, time.time())

    def names(self) -> list[str]:
        with self.db.transaction(write=False) as session:
            return list(session.scalars(sa.select(StudyRow.name).order_by(StudyRow.id)))

    def set_throughput(self, name: str, throughput: dict[str, Any]) -> None:
        with self.db.transaction() as session:
            self._find(session, name).throughput = throughput

    def set_report_dir(self, name: str, out: str) -> None:
        """Where the report task writes (a setting outside the plan's hash)."""
        with self.db.transaction() as session:
            study = self._find(session, name)
            study.settings = {**study.settings, "report_dir": out}
            for task in self._tasks(session, study.id):
                if task.kind == "report":
                    task.spec = {**task.spec, "out": out}

    def retry_failed(self, name: str) -> int:
        with self.db.transaction() as session:
            study = self._find(session, name)
            failed = [t for t in self._tasks(session, study.id) if t.state == FAILED]
            for task in failed:
                task.state, task.error = PENDING.value, None
            return len(failed)

    # -- claiming and finishing -----------------------------------------------------------------

    def claim(self, study_id: int) -> TaskInfo | None:
        """Take the first free task whose dependencies are met; None if there is none now."""
        holder = live.this_process()
        while True:
            with self.db.transaction() as session:
                now = time.time()
                tasks = self._tasks(session, study_id)
                depends = self._depends(session, study_id)
                chosen = next(
                    (
                        t
                        for t in tasks
                        if self._free(t, now) and self._ready(session, t, tasks, depends)
                    ),
                    None,
                )
                if chosen is None:
                    return None
                seen = chosen.claim
                changed = _rows_changed(
                    session,
                    sa.update(StudyTaskRow)
                    .where(StudyTaskRow.id == chosen.id, StudyTaskRow.claim == seen)
                    .values(
                        state=RUNNING.value,
                        claim=seen + 1,
                        attempts=StudyTaskRow.attempts + 1,
                        holder_host=holder.host,
                        holder_pid=holder.pid,
                        holder_start=holder.start,
                        heartbeat_at=now,
                        started_at=now,
                        error=None,
                    )
                    .execution_options(synchronize_session=False),
                )
                if changed == 1:
                    row = session.get(StudyTaskRow, chosen.id, populate_existing=True)
                    assert row is not None  # just updated in this transaction
                    return self._task_info(row, depends, now)
            # another process took it between our read and our write: look again

    def heartbeat(self, tasks: list[TaskInfo]) -> None:
        if not tasks:
            return
        with self.db.transaction() as session:
            for task in tasks:
                session.execute(
                    sa.update(StudyTaskRow)
                    .where(StudyTaskRow.id == task.id, StudyTaskRow.claim == task.claim)
                    .values(heartbeat_at=time.time())
                    .execution_options(synchronize_session=False)
                )

    def finish(self, task: TaskInfo) -> None:
        self._end(task, DONE)

    def release(self, task: TaskInfo) -> None:
        """Back to PENDING (Ctrl-C): the next `study run` continues it."""
        self._end(task, PENDING)

    def fail(self, task: TaskInfo, error: str) -> None:
        self._end(task, FAILED, error)

    def _end(self, task: TaskInfo, state: TaskState, error: str | None = None) -> None:
        with self.db.transaction() as session:
            changed = _rows_changed(
                session,
                sa.update(StudyTaskRow)
                .where(StudyTaskRow.id == task.id, StudyTaskRow.claim == task.claim)
                .values(
                    state=state.value,
                    error=error,
                    holder_host=None,
                    holder_pid=None,
                    holder_start=None,
                    finished_at=time.time() if state == DONE else None,
                )
                .execution_options(synchronize_session=False),
            )
            if changed != 1:
                raise TaskLostError(
                    f"task {task.key} was taken over by another process; this one stopped"
                )

    # -- helpers --------------------------------------------------------------------------------

    def _find(self, session: Session, name: str) -> StudyRow:
        from antmorph.text import command, shown

        study = session.scalars(sa.select(StudyRow).where(StudyRow.name == name)).first()
        if study is None:
            names = list(session.scalars(sa.select(StudyRow.name).order_by(StudyRow.id)))
            close = difflib.get_close_matches(name, names, n=1)
            maybe = f"; did you mean {shown(close[0])}?" if close else ""
            hint = command("study", "create", name)
            create = f"; create it with `{hint}`" if len(name) <= 40 else ""
            raise UnknownStudyError(
                f"no study named {shown(name)} in {self.location} (studies: "
                f"{', '.join(names) or 'none'}){maybe}{create}"
            )
        return study

    def _tasks(self, session: Session, study_id: int) -> list[StudyTaskRow]:
        query = sa.select(StudyTaskRow).where(StudyTaskRow.study_id == study_id)
        return list(session.scalars(query.order_by(StudyTaskRow.position)))

    def _depends(self, session: Session, study_id: int) -> Depends:
        query = (
            sa.select(StudyTaskDependencyRow)
            .join(StudyTaskRow, StudyTaskRow.id == StudyTaskDependencyRow.task_id)
            .where(StudyTaskRow.study_id == study_id)
        )
        depends: Depends = {}
        for row in session.scalars(query):
            depends.setdefault(row.task_id, []).append((row.depends_on_id, row.merge_generation))
        return depends

    def _free(self, task: StudyTaskRow, now: float) -> bool:
        return task.state == PENDING or (task.state == RUNNING and self._dead(task, now))

    def _dead(self, task: StudyTaskRow, now: float) -> bool:
        holder = _holder(task)
        state = live.liveness(holder)
        if state is not live.Liveness.UNKNOWN:
            return state is live.Liveness.GONE
        return now - (task.heartbeat_at or 0.0) > self.stale_after_s

    def _ready(
        self, session: Session, task: StudyTaskRow, tasks: list[StudyTaskRow], depends: Depends
    ) -> bool:
        by_id = {t.id: t for t in tasks}
        for depends_on, merge_generation in depends.get(task.id, []):
            other = by_id[depends_on]
            if other.state == DONE:
                continue
            if merge_generation is None or not _merged(session, other, merge_generation):
                return False
        return True

    def _info(self, session: Session, study: StudyRow, now: float) -> StudyInfo:
        depends, rows = self._depends(session, study.id), self._tasks(session, study.id)
        tasks = tuple(self._task_info(t, depends, now, rows) for t in rows)
        return StudyInfo(
            study.id,
            study.name,
            study.settings,
            study.plan_hash,
            study.created_at,
            study.throughput,
            tasks,
        )

    def _task_info(
        self,
        row: StudyTaskRow,
        depends: Depends,
        now: float,
        tasks: list[StudyTaskRow] | None = None,
    ) -> TaskInfo:
        keys = {t.id: t.key for t in tasks} if tasks is not None else {}
        holder = _holder(row)
        return TaskInfo(
            row.id,
            row.key,
            row.kind,
            row.spec,
            row.cost_steps,
            TaskState(row.state),
            row.claim,
            None if holder is None else f"{holder.pid}@{holder.host}",
            row.attempts,
            row.started_at,
            row.finished_at,
            row.error,
            tuple(keys.get(d, str(d)) for d, _ in depends.get(row.id, [])),
            stale=row.state == RUNNING and self._dead(row, now),
        )


def _rows_changed(session: Session, statement: sa.Update) -> int:
    """The rows an UPDATE changed (Session.execute types its result as a plain Result; an
    UPDATE's is a CursorResult, which counts them)."""
    result = session.execute(statement)
    assert isinstance(result, sa.CursorResult)
    return result.rowcount


def _merged(session: Session, task: StudyTaskRow, merge_generation: int) -> bool:
    """Whether the run of ``task`` has committed its merge after ``merge_generation``
    generations (stored at generation index ``merge_generation - 1``)."""
    query = (
        sa.select(MergeEventRow.id)
        .join(RunRow, RunRow.id == MergeEventRow.run_id)
        .where(RunRow.name == task.spec["name"], MergeEventRow.generation == merge_generation - 1)
    )
    return session.execute(query).first() is not None


def _holder(task: StudyTaskRow) -> live.Holder | None:
    if task.holder_pid is None or task.holder_host is None:
        return None
    return live.Holder(task.holder_host, task.holder_pid, task.holder_start)


def _differences(old: dict[str, Any], new: dict[str, Any]) -> str:
    keys = [k for k in new if k != "report_dir" and old.get(k) != new.get(k)]
    return "; ".join(f"{k}: {_short(old.get(k))} → {_short(new.get(k))}" for k in keys[:3]) or (
        "the same settings under another antmorph: the tasks' configs differ"
    )


def _short(value: Any) -> str:
    text = str(value)
    return text if len(text) <= 40 else text[:37] + "..."
