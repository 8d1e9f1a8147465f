"""Schema 4 → 5 (antmorph 0.4): ids are never given twice, and every start, branch and resume
keeps its provenance (``run_sessions``)."""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa

from antmorph.store.migrations.rebuild import rebuild_sqlite_table

METADATA = sa.MetaData()

NEVER_REUSED: dict[str, Any] = {"sqlite_autoincrement": True}

# Referred to by foreign keys only, never created here.
sa.Table("checkpoints", METADATA, sa.Column("id", sa.Integer, primary_key=True))
sa.Table("rule_assignments", METADATA, sa.Column("id", sa.Integer, primary_key=True))

RUNS = sa.Table(
    "runs",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("name", sa.String(256), nullable=False, unique=True),
    sa.Column("preset", sa.String(128)),
    sa.Column("config", sa.JSON, nullable=False),
    sa.Column("config_hash", sa.String(64), nullable=False, index=True),
    sa.Column("seed", sa.BigInteger, nullable=False),
    sa.Column("status", sa.String(16), nullable=False),
    sa.Column("created_at", sa.Double, nullable=False),
    sa.Column("started_at", sa.Double, nullable=False),
    sa.Column("ended_at", sa.Double),
    sa.Column("heartbeat_at", sa.Double, nullable=False),
    sa.Column("provenance", sa.JSON, nullable=False),
    sa.Column("parent_run_id", sa.Integer, sa.ForeignKey("runs.id"), index=True),
    sa.Column(
        "branched_from_merge_id",
        sa.Integer,
        sa.ForeignKey("merge_events.id", use_alter=True, name="fk_runs_branched_from_merge_id"),
        index=True,
    ),
    sa.Column("holder_host", sa.String(255)),
    sa.Column("holder_pid", sa.Integer),
    sa.Column("holder_start", sa.String(128)),
    sa.Column("note", sa.Text),
    sa.CheckConstraint(
        "status IN ('RUNNING', 'FINISHED', 'FAILED', 'INTERRUPTED')", name="ck_runs_status"
    ),
    **NEVER_REUSED,
)

MERGE_EVENTS = sa.Table(
    "merge_events",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("run_id", sa.Integer, sa.ForeignKey("runs.id"), nullable=False),
    sa.Column("generation", sa.Integer, nullable=False),
    sa.Column("rules_before", sa.Integer, nullable=False),
    sa.Column("rules_after", sa.Integer, nullable=False),
    sa.Column("inertia", sa.Double, nullable=False),
    sa.Column("checkpoint_id", sa.Integer, sa.ForeignKey("checkpoints.id"), nullable=False),
    sa.Column("assignment_id", sa.Integer, sa.ForeignKey("rule_assignments.id"), nullable=False),
    sa.Column("recorded_at", sa.Double, nullable=False),
    sa.Column("cluster_sizes", sa.LargeBinary, nullable=False),
    sa.Column("rule_table_before", sa.LargeBinary, nullable=False),
    sa.Column("rule_table_after", sa.LargeBinary, nullable=False),
    sa.Column("cluster_sizes_crc32", sa.BigInteger),
    sa.Column("rule_table_before_crc32", sa.BigInteger),
    sa.Column("rule_table_after_crc32", sa.BigInteger),
    sa.UniqueConstraint("run_id", "generation"),
    **NEVER_REUSED,
)

EVALUATION_PROTOCOLS = sa.Table(
    "evaluation_protocols",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("name", sa.String(128), nullable=False, unique=True),
    sa.Column("definition", sa.JSON, nullable=False),
    sa.Column("created_at", sa.Double, nullable=False),
    **NEVER_REUSED,
)

EVALUATION_BATCHES = sa.Table(
    "evaluation_batches",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("run_id", sa.Integer, sa.ForeignKey("runs.id"), nullable=False, index=True),
    sa.Column("generation", sa.Integer, nullable=False),
    sa.Column("recorded_at", sa.Double, nullable=False),
    sa.Column("protocol_id", sa.Integer, sa.ForeignKey("evaluation_protocols.id")),
    sa.Column("max_steps", sa.Integer),
    **NEVER_REUSED,
)

STUDIES = sa.Table(
    "studies",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("name", sa.String(128), nullable=False, unique=True),
    sa.Column("settings", sa.JSON, nullable=False),
    sa.Column("plan_hash", sa.String(64), nullable=False),
    sa.Column("created_at", sa.Double, nullable=False),
    sa.Column("throughput", sa.JSON),
    **NEVER_REUSED,
)

STUDY_TASKS = sa.Table(
    "study_tasks",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("study_id", sa.Integer, sa.ForeignKey("studies.id"), nullable=False, index=True),
    sa.Column("key", sa.String(256), nullable=False),
    sa.Column("kind", sa.String(16), nullable=False),
    sa.Column("position", sa.Integer, nullable=False),
    sa.Column("spec", sa.JSON, nullable=False),
    sa.Column("cost_steps", sa.BigInteger, nullable=False),
    sa.Column("state", sa.String(16), nullable=False),
    sa.Column("claim", sa.Integer, nullable=False),
    sa.Column("attempts", sa.Integer, nullable=False),
    sa.Column("holder_host", sa.String(255)),
    sa.Column("holder_pid", sa.Integer),
    sa.Column("holder_start", sa.String(128)),
    sa.Column("heartbeat_at", sa.Double),
    sa.Column("started_at", sa.Double),
    sa.Column("finished_at", sa.Double),
    sa.Column("error", sa.Text),
    sa.UniqueConstraint("study_id", "key"),
    sa.CheckConstraint(
        "kind IN ('run', 'branch', 'evaluate', 'report')", name="ck_study_tasks_kind"
    ),
    sa.CheckConstraint(
        "state IN ('PENDING', 'RUNNING', 'DONE', 'FAILED')", name="ck_study_tasks_state"
    ),
    **NEVER_REUSED,
)

NEVER_REUSED_TABLES = (
    RUNS,
    MERGE_EVENTS,
    EVALUATION_PROTOCOLS,
    EVALUATION_BATCHES,
    STUDIES,
    STUDY_TASKS,
)
"""The tables whose ids users see or type, rebuilt with ``AUTOINCREMENT`` on SQLite."""

RUN_SESSIONS = sa.Table(
    "run_sessions",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column(
        "run_id",
        sa.Integer,
        sa.ForeignKey("runs.id", ondelete="CASCADE"),
        nullable=False,
        index=True,
    ),
    sa.Column("kind", sa.String(16), nullable=False),
    sa.Column("generation", sa.Integer, nullable=False),
    sa.Column("recorded_at", sa.Double, nullable=False),
    sa.Column("provenance", sa.JSON, nullable=False),
    sa.CheckConstraint("kind IN ('start', 'resume', 'branch')", name="ck_run_sessions_kind"),
    **NEVER_REUSED,
)

FIRST_SESSIONS = (
    "INSERT INTO run_sessions (run_id, kind, generation, recorded_at, provenance) "
    "SELECT r.id, CASE WHEN r.branched_from_merge_id IS NULL THEN 'start' ELSE 'branch' END, "
    "COALESCE(m.generation + 1, 0), r.created_at, r.provenance "
    "FROM runs r LEFT JOIN merge_events m ON m.id = r.branched_from_merge_id ORDER BY r.id"
)


def upgrade(connection: sa.Connection) -> None:
    """On SQLite each table of :data:`NEVER_REUSED_TABLES` is rebuilt with ``AUTOINCREMENT``;
    its sequence starts at the largest id present. An id whose row was deleted before the
    upgrade left no trace in the file: if it was the largest, the next new row gets it once
    more (the last time). PostgreSQL's sequences never went back: nothing to rebuild there.
    Each run gets one provenance record from the provenance it stored (``branch`` for a
    branch, else ``start``); resumes before schema 5 were not recorded."""
    if connection.dialect.name == "sqlite":
        for table in NEVER_REUSED_TABLES:
            rebuild_sqlite_table(connection, table)
    RUN_SESSIONS.create(connection)
    connection.exec_driver_sql(FIRST_SESSIONS)
