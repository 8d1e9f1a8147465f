"""Schema 5 → 6 (antmorph 0.5): each evaluation episode keeps the parameters of its body beyond
the ankles (thighs, masses, gears; antmorph.env.morphology), so that bodies with the same ankles
(the standard body and a lame one) are told apart."""

from __future__ import annotations

import sqlalchemy as sa

from antmorph.store.migrations.rebuild import rebuild_sqlite_table

METADATA = sa.MetaData()

# Referred to by a foreign key only, never created here.
sa.Table("evaluation_batches", METADATA, sa.Column("id", sa.Integer, primary_key=True))

EVALUATIONS = sa.Table(
    "evaluations",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("batch_id", sa.Integer, sa.ForeignKey("evaluation_batches.id"), nullable=False),
    sa.Column("morphology", sa.String(64), nullable=False),
    sa.Column("episode", sa.Integer, nullable=False),
    sa.Column("ankle_fl", sa.Double, nullable=False),
    sa.Column("ankle_fr", sa.Double, nullable=False),
    sa.Column("ankle_bl", sa.Double, nullable=False),
    sa.Column("ankle_br", sa.Double, nullable=False),
    sa.Column("score", sa.Double),
    sa.Column("alive", sa.Double),
    sa.Column("progress", sa.Double),
    sa.Column("electricity", sa.Double),
    sa.Column("joints_at_limit", sa.Double),
    sa.Column("feet_collision", sa.Double),
    sa.Column("steps", sa.Integer, nullable=False),
    sa.Column("task", sa.String(16)),
    sa.Column("body_parameters", sa.Text),
    sa.UniqueConstraint("batch_id", "morphology", "episode"),
)


def upgrade(connection: sa.Connection) -> None:
    """Every episode stored before ran on a body given by its ankles alone: NULL. SQLite
    rebuilds the table (rows and ids kept), so that the upgraded file's CREATE statement is the
    one a new file gets; PostgreSQL adds the column."""
    if connection.dialect.name == "sqlite":
        rebuild_sqlite_table(connection, EVALUATIONS, added=("body_parameters",))
    else:
        connection.exec_driver_sql("ALTER TABLE evaluations ADD COLUMN body_parameters TEXT")
