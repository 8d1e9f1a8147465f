"""Schema 2 → 3 (antmorph 0.2): each run's holder (host, pid, process start) and note, run tags,
and a CRC-32 beside every blob, computed here for every blob already stored."""

from __future__ import annotations

import sqlalchemy as sa

from antmorph.store import integrity

METADATA = sa.MetaData()

# Referred to by a foreign key only, never created here.
sa.Table("runs", METADATA, sa.Column("id", sa.Integer, primary_key=True))

RUN_TAGS = sa.Table(
    "run_tags",
    METADATA,
    sa.Column("run_id", sa.Integer, sa.ForeignKey("runs.id"), primary_key=True),
    sa.Column("tag", sa.String(64), primary_key=True, index=True),
)

RUN_COLUMNS = (
    "holder_host VARCHAR(255)",
    "holder_pid INTEGER",
    "holder_start VARCHAR(128)",
    "note TEXT",
)

BLOBS: dict[str, tuple[str, ...]] = {
    "generations": ("fitness",),
    "checkpoints": ("state",),
    "rule_assignments": ("rule_index",),
    "merge_events": ("cluster_sizes", "rule_table_before", "rule_table_after"),
}
"""The blob columns of schema 2, in the order their ``<column>_crc32`` columns were added."""


def upgrade(connection: sa.Connection) -> None:
    RUN_TAGS.create(connection)
    for column in RUN_COLUMNS:
        connection.exec_driver_sql(f"ALTER TABLE runs ADD COLUMN {column}")
    for table, columns in BLOBS.items():
        for column in columns:
            _add_checksums(connection, table, column)


def _add_checksums(connection: sa.Connection, table: str, column: str) -> None:
    """The CRC-32 column of one blob column, filled one blob at a time: a paper-scale database
    holds gigabytes of them."""
    keys = ("run_id", "generation") if table == "generations" else ("id",)
    where = " AND ".join(f"{key} = :{key}" for key in keys)
    crc = f"{column}_crc32"
    connection.exec_driver_sql(f"ALTER TABLE {table} ADD COLUMN {crc} BIGINT")
    read = sa.text(f"SELECT {column} FROM {table} WHERE {where}")
    write = sa.text(f"UPDATE {table} SET {crc} = :crc WHERE {where}")
    for row in connection.exec_driver_sql(f"SELECT {', '.join(keys)} FROM {table}").all():
        key = dict(zip(keys, row))
        blob = connection.execute(read, key).scalar_one()
        connection.execute(write, {**key, "crc": integrity.checksum(blob)})
