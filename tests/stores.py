"""The databases the store tests run on: a SQLite file, and a real PostgreSQL server.

PostgreSQL comes from ``$ANTMORPH_TEST_PG_URL``: tests/conftest.py starts a throwaway server on a
unix socket (``.ci/postgres``) and sets it whenever PostgreSQL's binaries are installed; a server
of your own works too (``export ANTMORPH_TEST_PG_URL=postgresql+psycopg://…``). Each test gets a
database of its own, created empty on that server and dropped afterwards. Without either, the
PostgreSQL cases are skipped, saying why.

Import the fixtures into a test module (``from stores import database_url  # noqa: F401``).
"""

from __future__ import annotations

import os
import uuid

import pytest
from sqlalchemy.engine import make_url

PG_ENV = "ANTMORPH_TEST_PG_URL"
PG_URL = os.environ.get(PG_ENV)
NO_PG = f"no PostgreSQL server: install postgresql or set {PG_ENV} (see tests/stores.py)"

needs_postgres = pytest.mark.skipif(PG_URL is None, reason=NO_PG)
BACKENDS = [
    pytest.param("sqlite", id="sqlite"),
    pytest.param("postgresql", id="postgresql", marks=[needs_postgres, pytest.mark.postgres]),
]


def _admin():
    import psycopg

    url = make_url(PG_URL).set(drivername="postgresql", database="postgres")
    return psycopg.connect(url.render_as_string(hide_password=False), autocommit=True)


def empty_postgres_database() -> str:
    """A new, empty database on the test server; its SQLAlchemy URL."""
    name = f"antmorph_{uuid.uuid4().hex[:12]}"
    with _admin() as connection:
        connection.execute(f'CREATE DATABASE "{name}"')
    return make_url(PG_URL).set(database=name).render_as_string(hide_password=False)


def drop_postgres_database(url: str) -> None:
    with _admin() as connection:
        connection.execute(f'DROP DATABASE IF EXISTS "{make_url(url).database}" WITH (FORCE)')


@pytest.fixture(params=BACKENDS)
def database_url(request, tmp_path):
    """Where a test's database lives: a SQLite file path, or a fresh PostgreSQL database URL."""
    if request.param == "sqlite":
        yield str(tmp_path / "antmorph.db")
        return
    url = empty_postgres_database()
    try:
        yield url
    finally:
        drop_postgres_database(url)


@pytest.fixture
def postgres_url():
    """A fresh, empty PostgreSQL database (skipped without a server)."""
    if PG_URL is None:
        pytest.skip(NO_PG)
    url = empty_postgres_database()
    try:
        yield url
    finally:
        drop_postgres_database(url)
