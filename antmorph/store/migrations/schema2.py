"""Schema 1 → 2 (antmorph 0.1 → 0.2): named evaluation protocols; each batch keeps its protocol
and episode length, each episode its task."""

from __future__ import annotations

import sqlalchemy as sa

METADATA = sa.MetaData()

EVALUATION_PROTOCOLS = sa.Table(
    "evaluation_protocols",
    METADATA,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("name", sa.String(128), nullable=False, unique=True),
    sa.Column("definition", sa.JSON, nullable=False),
    sa.Column("created_at", sa.Double, nullable=False),
)
"""As schema 2 made it (schema 5 rebuilds it with ``AUTOINCREMENT``)."""

STATEMENTS = (
    "ALTER TABLE evaluation_batches ADD COLUMN protocol_id INTEGER "
    "REFERENCES evaluation_protocols (id)",
    "ALTER TABLE evaluation_batches ADD COLUMN max_steps INTEGER",
    "ALTER TABLE evaluations ADD COLUMN task VARCHAR(16)",
    "UPDATE evaluations SET task = CASE WHEN ankle_fl = 0.4 AND ankle_fr = 0.4 "
    "AND ankle_bl = 0.4 AND ankle_br = 0.4 THEN 'walk' ELSE 'distance' END",
)


def upgrade(connection: sa.Connection) -> None:
    """Old batches did not record their episode length, so they keep NULL there (shown apart,
    never counted in a protocol); the task of an old episode follows from its body, as
    antmorph 0.1 chose it."""
    EVALUATION_PROTOCOLS.create(connection)
    for statement in STATEMENTS:
        connection.exec_driver_sql(statement)
