"""Schema 3 → 4 (antmorph 0.3): studies, their tasks and the tasks' dependencies (antmorph
study); new tables only, nothing already stored changes."""

from __future__ import annotations

import sqlalchemy as sa

METADATA = sa.MetaData()

STUDIES = sa.Table(
    "studies",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("name", sa.String(128), nullable=False, unique=True),
    sa.Column("settings", sa.JSON, nullable=False),
    sa.Column("plan_hash", sa.String(64), nullable=False),
    sa.Column("created_at", sa.Double, nullable=False),
    sa.Column("throughput", sa.JSON),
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
)

STUDY_TASK_DEPENDENCIES = sa.Table(
    "study_task_dependencies",
    METADATA,
    sa.Column("task_id", sa.Integer, sa.ForeignKey("study_tasks.id"), primary_key=True),
    sa.Column("depends_on_id", sa.Integer, sa.ForeignKey("study_tasks.id"), primary_key=True),
    sa.Column("merge_generation", sa.Integer),
)


def upgrade(connection: sa.Connection) -> None:
    for table in (STUDIES, STUDY_TASKS, STUDY_TASK_DEPENDENCIES):
        table.create(connection)
