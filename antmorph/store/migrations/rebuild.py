"""Rebuilding a SQLite table as a migration's frozen definition says, rows and ids kept."""

from __future__ import annotations

import sqlalchemy as sa

from antmorph.store.errors import StoreError


def rebuild_sqlite_table(
    connection: sa.Connection, table: sa.Table, added: tuple[str, ...] = ()
) -> None:
    """Recreate ``table`` (a migration's frozen definition of it) with the rows and ids it
    holds: SQLite's ALTER TABLE cannot change a primary key. The rows wait in a temporary
    table; the file's foreign keys are off for the upgrade and checked before it commits
    (:func:`antmorph.store.schema.upgrade_database`), the procedure SQLite's documentation
    gives for schema changes. Inserting the old ids into an ``AUTOINCREMENT`` table sets its
    ``sqlite_sequence`` row to the largest of them. Columns in ``added`` are new: the old rows
    get NULL there. A table whose columns are not the ones the revision before had was changed
    outside antmorph: it is refused, with nothing changed."""
    name, held = table.name, f"antmorph_upgrade_{table.name}"
    stored = {row[1] for row in connection.exec_driver_sql(f"PRAGMA table_info({name})")}
    columns = [column.name for column in table.columns if column.name not in added]
    if stored != set(columns):
        extra, missing = sorted(stored - set(columns)), sorted(set(columns) - stored)
        differs = "; ".join(
            f"{what} {', '.join(names)}"
            for what, names in (("has columns it should not:", extra), ("lacks", missing))
            if names
        )
        raise StoreError(
            f"table {name} {differs} (the schema before is its own): it was changed by hand, "
            "and the file is left as it was"
        )
    listed = ", ".join(columns)
    connection.exec_driver_sql(f"CREATE TEMP TABLE {held} AS SELECT {listed} FROM {name}")
    connection.exec_driver_sql(f"DROP TABLE {name}")
    table.create(connection)
    connection.exec_driver_sql(
        f"INSERT INTO {name} ({listed}) SELECT {listed} FROM {held} ORDER BY id"
    )
    connection.exec_driver_sql(f"DROP TABLE {held}")
