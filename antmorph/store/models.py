"""The tables of the run store, each with the queries that read or change it.

Each table is one ``…Row`` class (``RunRow`` for ``runs``, ``CheckpointRow`` for
``checkpoints``, …): what a query returns inside a transaction. The repositories turn rows into
the plain records of :mod:`antmorph.store.records` (``Checkpoint``, ``MergeEvent``, …), which is
all that leaves the store.

Times are Unix seconds (float, UTC); arrays are blobs encoded by :mod:`antmorph.store.arrays`.
SQLite stores a NaN REAL as NULL, so nullable float columns read NULL as NaN where noted. Every
blob column ``x`` has an ``x_crc32`` beside it, written in the same transaction and checked on
every read (:mod:`antmorph.store.integrity`).

Every id a user sees or types (runs, merge events, evaluation batches and protocols, studies and
their tasks, run sessions) is never given twice, even after its row is deleted: a run id in a log
or a paper never names another run later. SQLite tables get ``AUTOINCREMENT`` (:data:`NEVER_REUSED`;
plain rowids reuse the largest id once its row is gone); PostgreSQL's ``SERIAL`` sequences never
go back.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import sqlalchemy as sa
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, aliased, mapped_column, relationship

from antmorph.store.errors import UnknownMergeEventError, UnknownRunError
from antmorph.store.integrity import object_or_unreadable

if TYPE_CHECKING:
    from typing import TypeAlias, Unpack

    from antmorph.store.records import EpisodeKey

    AnyRow: TypeAlias = sa.Row[Unpack[tuple[Any, ...]]]
    """A row of columns chosen as the query runs (``*cls.__table__.columns``), read by name."""

RUN_STATUSES = ("RUNNING", "FINISHED", "FAILED", "INTERRUPTED")
KEEP_REASONS = ("merge", "periodic")
SESSION_KINDS = ("start", "resume", "branch")
NEVER_REUSED: dict[str, Any] = {"sqlite_autoincrement": True}
"""Table options of a table whose ids users see: SQLite's ``AUTOINCREMENT`` never reuses an id."""


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(value) for value in values)})"


class JSONObject(sa.TypeDecorator[Any]):
    """A JSON column that holds an object (a config, a provenance record, a study's settings):
    any other JSON value in it reads as :class:`~antmorph.store.integrity.UnreadableJSON`, as
    text that does not parse does, so that the reader names the row. ``optional``: SQL NULL
    (Python ``None``) is a value of the column, not damage. The column itself is plain JSON."""

    impl = sa.JSON
    cache_ok = True

    def __init__(self, optional: bool = False) -> None:
        super().__init__()
        self.optional = optional

    def process_result_value(self, value: Any, dialect: sa.Dialect) -> Any:
        if value is None and self.optional:
            return None
        return object_or_unreadable(value)


class Base(DeclarativeBase):
    type_annotation_map = {
        dict[str, Any]: JSONObject(),
        bytes: sa.LargeBinary,
        float: sa.Double,
    }


class MetaRow(Base):
    """One row: the schema version of the file and the antmorph that last wrote the schema.

    Its layout never changes, so any antmorph can tell an old database from a new one.
    """

    __tablename__ = "antmorph_meta"
    __table_args__ = (sa.CheckConstraint("id = 1", name="ck_antmorph_meta_single_row"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    schema_version: Mapped[int]
    library_version: Mapped[str] = mapped_column(sa.String(32))


class RunRow(Base):
    """One evolution run, with where it came from (parent run, merge event) and how it ran."""

    __tablename__ = "runs"
    __table_args__ = (
        sa.CheckConstraint(_in("status", RUN_STATUSES), name="ck_runs_status"),
        NEVER_REUSED,
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(sa.String(256), unique=True)
    preset: Mapped[str | None] = mapped_column(sa.String(128))
    config: Mapped[dict[str, Any]]
    config_hash: Mapped[str] = mapped_column(sa.String(64), index=True)
    seed: Mapped[int] = mapped_column(sa.BigInteger)
    status: Mapped[str] = mapped_column(sa.String(16))
    created_at: Mapped[float]
    started_at: Mapped[float]
    ended_at: Mapped[float | None]
    heartbeat_at: Mapped[float]
    provenance: Mapped[dict[str, Any]]
    parent_run_id: Mapped[int | None] = mapped_column(sa.ForeignKey("runs.id"), index=True)
    branched_from_merge_id: Mapped[int | None] = mapped_column(
        sa.ForeignKey("merge_events.id", use_alter=True, name="fk_runs_branched_from_merge_id"),
        index=True,
    )
    # The process that writes the run (antmorph.store.liveness): host, pid, start identity.
    holder_host: Mapped[str | None] = mapped_column(sa.String(255))
    holder_pid: Mapped[int | None]
    holder_start: Mapped[str | None] = mapped_column(sa.String(128))
    note: Mapped[str | None] = mapped_column(sa.Text)

    tags: Mapped[list[RunTagRow]] = relationship(
        lazy="selectin", order_by="RunTagRow.tag", cascade="all, delete-orphan"
    )

    @classmethod
    def find_by_name(cls, session: Session, name: str) -> RunRow | None:
        return session.scalars(sa.select(cls).where(cls.name == name)).one_or_none()

    @classmethod
    def find(cls, session: Session, ref: int | str, *, for_update: bool = False) -> RunRow | None:
        """By id (an int, or a str of digits: names are never all digits) or by name.

        ``for_update`` locks the row until the transaction ends (PostgreSQL; SQLite's write
        transactions hold the whole database already).
        """
        if isinstance(ref, str) and ref.isascii() and ref.isdigit():  # int() takes "１" too
            ref = int(ref)
        column = cls.name if isinstance(ref, str) else cls.id
        query = sa.select(cls).where(column == ref)
        if for_update:
            query = query.with_for_update()
        return session.scalars(query).one_or_none()

    @classmethod
    def find_or_raise(
        cls, session: Session, ref: int | str, location: str, *, for_update: bool = False
    ) -> RunRow:
        run = cls.find(session, ref, for_update=for_update)
        if run is None:
            raise UnknownRunError(cls._not_found(session, ref, location))
        return run

    @classmethod
    def _not_found(cls, session: Session, ref: int | str, location: str) -> str:
        """'no run with name 'mien' in X; did you mean 'mine'?', or that there are no runs yet
        and how to start one (antmorph.text.command names the database)."""
        import difflib

        from antmorph.text import command, shown

        by_id = isinstance(ref, int) or (ref.isascii() and ref.isdigit())
        message = f"no run with {f'id {ref}' if by_id else f'name {shown(ref)}'} in {location}"
        names = list(session.scalars(sa.select(cls.name).order_by(cls.id)))
        if not names:
            start = command("run", "--preset", "demo")
            return f"{message}: it has no runs yet; start one with `{start}`"
        if by_id:
            return message
        assert isinstance(ref, str)  # not an int: that is by id
        close = [n for n in names if n.startswith(ref)][:3]
        close += [n for n in difflib.get_close_matches(ref, names, n=3) if n not in close]
        if not close:
            return message
        return f"{message}; did you mean {' or '.join(shown(n) for n in close[:3])}?"

    @classmethod
    def descendants(cls, session: Session, run_id: int) -> list[RunRow]:
        """Every run branched from this one, from its branches, and so on: one recursive query."""
        tree = sa.select(cls.id).where(cls.parent_run_id == run_id).cte("tree", recursive=True)
        child = aliased(cls)
        tree = tree.union_all(sa.select(child.id).where(child.parent_run_id == tree.c.id))
        query = sa.select(cls).join(tree, cls.id == tree.c.id).order_by(cls.id)
        return list(session.scalars(query))

    @classmethod
    def select_with_progress(cls) -> sa.Select[RunRow, int | None, float | None]:
        """Runs with their last generation and best mean fitness: one statement, two index
        seeks per run (the primary key and ``ix_generations_run_mean``), never a table scan."""
        last_generation = (
            sa.select(sa.func.max(GenerationRow.generation))
            .where(GenerationRow.run_id == cls.id)
            .scalar_subquery()
        )
        best_mean = (
            sa.select(sa.func.max(GenerationRow.fitness_mean))
            .where(GenerationRow.run_id == cls.id)
            .scalar_subquery()
        )
        return sa.select(cls, last_generation, best_mean).order_by(cls.id)

    @classmethod
    def ancestors(cls, session: Session, run_id: int) -> list[RunRow]:
        """The parent chain, parent first: one recursive query."""
        chain = (
            sa.select(cls.parent_run_id.label("id"), sa.literal(1).label("depth"))
            .where(cls.id == run_id)
            .cte("chain", recursive=True)
        )
        parent = aliased(cls)
        chain = chain.union_all(
            sa.select(parent.parent_run_id, chain.c.depth + 1).where(parent.id == chain.c.id)
        )
        query = sa.select(cls).join(chain, cls.id == chain.c.id).order_by(chain.c.depth)
        return list(session.scalars(query))

    @classmethod
    def children(cls, session: Session, run_id: int) -> list[RunRow]:
        return list(session.scalars(sa.select(cls).where(cls.parent_run_id == run_id)))


class RunTagRow(Base):
    """A label on a run (``antmorph tag``); ``antmorph runs --tag`` selects by it."""

    __tablename__ = "run_tags"

    run_id: Mapped[int] = mapped_column(sa.ForeignKey("runs.id"), primary_key=True)
    tag: Mapped[str] = mapped_column(sa.String(64), primary_key=True, index=True)


class RunSessionRow(Base):
    """One process's stint on a run (schema 5): how it began (``start``, ``resume``, ``branch``),
    when, the first generation it computed and the provenance it ran with. A run made before
    schema 5 has one row from its stored provenance; its earlier resumes were not recorded.
    Deleting a run deletes its sessions (``ON DELETE CASCADE``)."""

    __tablename__ = "run_sessions"
    __table_args__ = (
        sa.CheckConstraint(_in("kind", SESSION_KINDS), name="ck_run_sessions_kind"),
        NEVER_REUSED,
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(sa.ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(sa.String(16))
    generation: Mapped[int]
    recorded_at: Mapped[float]
    provenance: Mapped[dict[str, Any]]

    @classmethod
    def of_run(cls, session: Session, run_id: int) -> list[RunSessionRow]:
        query = sa.select(cls).where(cls.run_id == run_id).order_by(cls.id)
        return list(session.scalars(query))


class GenerationRow(Base):
    """One generation of a run: every individual's fitness and the summary of the curves.

    The summaries are over the finite fitnesses (NULL when there is none); ``nonfinite_count``
    says how many were left out. ``fitness`` is raw little-endian float64, last in the row so that
    summary reads stay on the leaf pages.
    """

    __tablename__ = "generations"
    __table_args__ = (sa.Index("ix_generations_run_mean", "run_id", "fitness_mean"),)

    run_id: Mapped[int] = mapped_column(sa.ForeignKey("runs.id"), primary_key=True)
    generation: Mapped[int] = mapped_column(primary_key=True)
    fitness_mean: Mapped[float | None]
    fitness_max: Mapped[float | None]
    fitness_min: Mapped[float | None]
    fitness_std: Mapped[float | None]
    nonfinite_count: Mapped[int]
    sigma: Mapped[float]
    learning_rate: Mapped[float]
    rule_count: Mapped[int]
    env_steps: Mapped[int] = mapped_column(sa.BigInteger)
    wall_time_s: Mapped[float]
    recorded_at: Mapped[float]
    fitness: Mapped[bytes]
    fitness_crc32: Mapped[int | None] = mapped_column(sa.BigInteger)

    @classmethod
    def curves(cls, session: Session, run_id: int) -> list[AnyRow]:
        """Every generation of a run in order, one query."""
        columns = [column for column in cls.__table__.columns if column.name != "run_id"]
        query = sa.select(*columns).where(cls.run_id == run_id).order_by(cls.generation)
        return list(session.execute(query))

    @classmethod
    def delete_after(cls, session: Session, run_id: int, generation: int) -> None:
        session.execute(sa.delete(cls).where(cls.run_id == run_id, cls.generation > generation))


class RuleAssignmentRow(Base):
    """Which rule each connection uses: version 0 at run start, one more per merge."""

    __tablename__ = "rule_assignments"
    __table_args__ = (sa.UniqueConstraint("run_id", "version"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(sa.ForeignKey("runs.id"))
    version: Mapped[int]
    generation: Mapped[int | None]  # the merge that made it; NULL for the run-start version
    rule_index: Mapped[bytes]  # per connection, the index of its rule (narrowest unsigned int)
    rule_index_crc32: Mapped[int | None] = mapped_column(sa.BigInteger)

    @classmethod
    def latest(cls, session: Session, run_id: int) -> RuleAssignmentRow | None:
        query = sa.select(cls).where(cls.run_id == run_id).order_by(cls.version.desc()).limit(1)
        return session.scalars(query).first()

    @classmethod
    def delete_after(cls, session: Session, run_id: int, generation: int) -> None:
        session.execute(sa.delete(cls).where(cls.run_id == run_id, cls.generation > generation))


class CheckpointRow(Base):
    """The ES state after a generation (merge included), enough to resume exactly.

    Each run keeps a rolling latest (``kept`` NULL, replaced every generation) and the snapshots
    kept at merges and every K generations.
    """

    __tablename__ = "checkpoints"
    __table_args__ = (
        sa.UniqueConstraint("run_id", "generation"),
        sa.CheckConstraint(_in("kept", KEEP_REASONS), name="ck_checkpoints_kept"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(sa.ForeignKey("runs.id"))
    generation: Mapped[int]
    assignment_id: Mapped[int | None] = mapped_column(sa.ForeignKey("rule_assignments.id"))
    kept: Mapped[str | None] = mapped_column(sa.String(16))
    recorded_at: Mapped[float]
    state: Mapped[bytes]
    state_crc32: Mapped[int | None] = mapped_column(sa.BigInteger)

    rule_assignment: Mapped[RuleAssignmentRow | None] = relationship(lazy="joined")

    @classmethod
    def latest(cls, session: Session, run_id: int) -> CheckpointRow | None:
        query = sa.select(cls).where(cls.run_id == run_id).order_by(cls.generation.desc()).limit(1)
        return session.scalars(query).first()

    @classmethod
    def drop_rolling(cls, session: Session, run_id: int) -> None:
        """Remove the previous rolling checkpoint: the new one replaces it."""
        session.execute(sa.delete(cls).where(cls.run_id == run_id, cls.kept.is_(None)))

    @classmethod
    def delete_after(cls, session: Session, run_id: int, generation: int) -> None:
        session.execute(sa.delete(cls).where(cls.run_id == run_id, cls.generation > generation))


class MergeEventRow(Base):
    """A K-Means merge of the rule table; its post-merge checkpoint is a point to branch from."""

    __tablename__ = "merge_events"
    __table_args__ = (sa.UniqueConstraint("run_id", "generation"), NEVER_REUSED)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(sa.ForeignKey("runs.id"))
    generation: Mapped[int]
    rules_before: Mapped[int]
    rules_after: Mapped[int]
    inertia: Mapped[float]
    checkpoint_id: Mapped[int] = mapped_column(sa.ForeignKey("checkpoints.id"))
    assignment_id: Mapped[int] = mapped_column(sa.ForeignKey("rule_assignments.id"))
    recorded_at: Mapped[float]
    cluster_sizes: Mapped[bytes]
    rule_table_before: Mapped[bytes]
    rule_table_after: Mapped[bytes]
    cluster_sizes_crc32: Mapped[int | None] = mapped_column(sa.BigInteger)
    rule_table_before_crc32: Mapped[int | None] = mapped_column(sa.BigInteger)
    rule_table_after_crc32: Mapped[int | None] = mapped_column(sa.BigInteger)

    @classmethod
    def find_or_raise(cls, session: Session, event_id: int, location: str) -> MergeEventRow:
        event = session.get(cls, event_id)
        if event is None:
            raise UnknownMergeEventError(f"no merge event with id {event_id} in {location}")
        return event

    @classmethod
    def of_run(cls, session: Session, run_id: int) -> list[MergeEventRow]:
        query = sa.select(cls).where(cls.run_id == run_id).order_by(cls.generation)
        return list(session.scalars(query))

    @classmethod
    def delete_after(cls, session: Session, run_id: int, generation: int) -> None:
        session.execute(sa.delete(cls).where(cls.run_id == run_id, cls.generation > generation))


class EvaluationProtocolRow(Base):
    """A named evaluation protocol: which bodies, how many episodes each, how long, which task.

    ``definition`` is the protocol as JSON (see :mod:`antmorph.evolution.evaluation`); a name
    means one
    definition for the life of the database, so Table 1 columns never change meaning.
    """

    __tablename__ = "evaluation_protocols"
    __table_args__ = NEVER_REUSED

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(sa.String(128), unique=True)
    definition: Mapped[dict[str, Any]]
    created_at: Mapped[float]

    @classmethod
    def find_by_name(cls, session: Session, name: str) -> EvaluationProtocolRow | None:
        return session.scalars(sa.select(cls).where(cls.name == name)).one_or_none()


class EvaluationBatchRow(Base):
    """One `antmorph evaluate` of a run's ES mean (of one generation): the protocol it asked
    for and the episode length. Episodes are keyed by (run, generation, episode length, body,
    task, episode index), whatever batch stored them: a rerun adds only what is missing.

    ``max_steps`` and ``protocol_id`` are NULL for batches recorded before schema 2, whose
    episode length was not kept: they are shown, never counted in a protocol.
    """

    __tablename__ = "evaluation_batches"
    __table_args__ = NEVER_REUSED

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(sa.ForeignKey("runs.id"), index=True)
    generation: Mapped[int]
    recorded_at: Mapped[float]
    protocol_id: Mapped[int | None] = mapped_column(sa.ForeignKey("evaluation_protocols.id"))
    max_steps: Mapped[int | None]


class EvaluationRow(Base):
    """One evaluation episode: its score, the summed reward terms and its length.

    The float columns are nullable only because SQLite stores NaN as NULL; they read back as NaN.
    """

    __tablename__ = "evaluations"
    __table_args__ = (sa.UniqueConstraint("batch_id", "morphology", "episode"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    batch_id: Mapped[int] = mapped_column(sa.ForeignKey("evaluation_batches.id"))
    morphology: Mapped[str] = mapped_column(sa.String(64))
    episode: Mapped[int]
    ankle_fl: Mapped[float]
    ankle_fr: Mapped[float]
    ankle_bl: Mapped[float]
    ankle_br: Mapped[float]
    score: Mapped[float | None]
    alive: Mapped[float | None]
    progress: Mapped[float | None]
    electricity: Mapped[float | None]
    joints_at_limit: Mapped[float | None]
    feet_collision: Mapped[float | None]
    steps: Mapped[int]
    task: Mapped[str | None] = mapped_column(sa.String(16))  # walk or distance
    # The body's parameters beyond its ankles (JSON text); NULL for an ankles-only body (schema 6)
    body_parameters: Mapped[str | None] = mapped_column(sa.Text)

    @classmethod
    def of_run(cls, session: Session, run_id: int) -> list[AnyRow]:
        """Every episode of every batch of a run, in the order they were recorded: one query."""
        query = (
            sa.select(*cls.__table__.columns)
            .join(EvaluationBatchRow, EvaluationBatchRow.id == cls.batch_id)
            .where(EvaluationBatchRow.run_id == run_id)
            .order_by(cls.id)
        )
        return list(session.execute(query))

    @classmethod
    def keys_of(
        cls, session: Session, run_id: int, generation: int, max_steps: int
    ) -> set[EpisodeKey]:
        """(body, task, episode) of every episode stored for this ES mean and episode length;
        the body is its ankles, then its other parameters' text if it has any
        (``EvaluationEpisode.key``)."""
        query = (
            sa.select(
                cls.ankle_fl,
                cls.ankle_fr,
                cls.ankle_bl,
                cls.ankle_br,
                cls.task,
                cls.episode,
                cls.body_parameters,
            )
            .join(EvaluationBatchRow, EvaluationBatchRow.id == cls.batch_id)
            .where(
                EvaluationBatchRow.run_id == run_id,
                EvaluationBatchRow.generation == generation,
                EvaluationBatchRow.max_steps == max_steps,
            )
        )
        return {
            (tuple(row[:4]) if row[6] is None else (*row[:4], row[6]), row[4], row[5])
            for row in session.execute(query)
        }


# -- studies (schema 4): a stored plan of tasks, claimed by `antmorph study run` processes ------

STUDY_TASK_KINDS = ("run", "branch", "evaluate", "report")
STUDY_TASK_STATES = ("PENDING", "RUNNING", "DONE", "FAILED")


class StudyRow(Base):
    """A named plan (``antmorph study create``): its settings as given, the hash of the task
    list they produced (a second create of the name must produce the same list), and this
    machine's measured throughput once `study plan` has measured it."""

    __tablename__ = "studies"
    __table_args__ = NEVER_REUSED

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(sa.String(128), unique=True)
    settings: Mapped[dict[str, Any]]
    plan_hash: Mapped[str] = mapped_column(sa.String(64))
    created_at: Mapped[float]
    throughput: Mapped[dict[str, Any] | None] = mapped_column(JSONObject(optional=True))

    tasks: Mapped[list[StudyTaskRow]] = relationship(
        lazy="raise", order_by="StudyTaskRow.position", cascade="all, delete-orphan"
    )


class StudyTaskRow(Base):
    """One task of a study: a run, a branch, an evaluation or the report, with its exact spec.

    ``claim`` counts claims: a process takes a task with ``UPDATE … WHERE claim = <seen>``, so of
    two processes that saw the same free task exactly one gets it, on any backend. A RUNNING
    task records its holder like a run (:mod:`antmorph.store.liveness`); one whose holder is
    gone is free again.
    """

    __tablename__ = "study_tasks"
    __table_args__ = (
        sa.UniqueConstraint("study_id", "key"),
        sa.CheckConstraint(_in("kind", STUDY_TASK_KINDS), name="ck_study_tasks_kind"),
        sa.CheckConstraint(_in("state", STUDY_TASK_STATES), name="ck_study_tasks_state"),
        NEVER_REUSED,
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(sa.ForeignKey("studies.id"), index=True)
    key: Mapped[str] = mapped_column(sa.String(256))
    kind: Mapped[str] = mapped_column(sa.String(16))
    position: Mapped[int]
    spec: Mapped[dict[str, Any]]
    cost_steps: Mapped[int] = mapped_column(sa.BigInteger)  # at most this many env steps
    state: Mapped[str] = mapped_column(sa.String(16))
    claim: Mapped[int] = mapped_column(default=0)
    attempts: Mapped[int] = mapped_column(default=0)
    holder_host: Mapped[str | None] = mapped_column(sa.String(255))
    holder_pid: Mapped[int | None]
    holder_start: Mapped[str | None] = mapped_column(sa.String(128))
    heartbeat_at: Mapped[float | None]
    started_at: Mapped[float | None]
    finished_at: Mapped[float | None]
    error: Mapped[str | None] = mapped_column(sa.Text)


class StudyTaskDependencyRow(Base):
    """``task_id`` waits for ``depends_on_id`` to be DONE, or, with ``merge_generation``, only
    for that task's run to have committed its merge after that generation (a branch starts from
    the merge, not from the end of its parent)."""

    __tablename__ = "study_task_dependencies"

    task_id: Mapped[int] = mapped_column(sa.ForeignKey("study_tasks.id"), primary_key=True)
    depends_on_id: Mapped[int] = mapped_column(sa.ForeignKey("study_tasks.id"), primary_key=True)
    merge_generation: Mapped[int | None]
