"""Every schema change since schema 1, each frozen at its own revision.

``MIGRATIONS[v]`` takes a database from schema ``v`` to ``v + 1`` inside the one upgrade
transaction (:func:`antmorph.store.schema.upgrade_database`). Each step is a module of its own
(``schema2`` makes schema 2, ...) that declares the tables it creates, rebuilds or refers to as
they were at its revision, in a :class:`sqlalchemy.MetaData` of its own, as an Alembic revision
declares its tables: never :mod:`antmorph.store.models`, which describe only the newest schema.
So a schema 7 that adds a column to a model changes what a fresh file gets and what its own step
adds, and no older step: a schema 1 file still goes through schema 5's ``runs`` on its way.

A new schema: bump ``SCHEMA_VERSION`` (``antmorph/store/schema.py``), change the model, and add
``schemaN.py`` here with its frozen tables and ``upgrade(connection)``, plus a file made by the
release before in ``tests/data/`` (tests/test_store_upgrade.py upgrades every one of them).
"""

from __future__ import annotations

from collections.abc import Callable

import sqlalchemy as sa

from antmorph.store.migrations import schema2, schema3, schema4, schema5, schema6

MIGRATIONS: dict[int, Callable[[sa.Connection], None]] = {
    1: schema2.upgrade,
    2: schema3.upgrade,
    3: schema4.upgrade,
    4: schema5.upgrade,
    5: schema6.upgrade,
}
"""``MIGRATIONS[v]`` takes a database from schema ``v`` to ``v + 1``."""
