"""Options shared by several commands: the database, the executor, the seed, merges, progress
output and settings, each checked here so that a mistake is one line before anything starts."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from antmorph.errors import AntmorphError, ConfigError, command_line_spelling, spelled
from antmorph.evolution.seeding import MAX_SEED
from antmorph.exec.factory import EXECUTORS, WORKERS_PER_CORE_LIMIT
from antmorph.text import (
    name_problem,
    parse_float,
    parse_int,
    printable,
    printable_json,
    shown,
    use_database,
)

Warn = Callable[[str], None]

SPELLING = command_line_spelling({"settings": "--set"})
"""How the commands name a parameter a library message names (:func:`antmorph.errors.option`):
``merge_at`` is ``--merge-at``, a setting's ``settings`` is ``--set``."""


def said(error: Exception) -> str:
    """An error's message as the command line says it (the parameters it names as options)."""
    return error.message(SPELLING) if isinstance(error, AntmorphError) else str(error)


def plain_warning(message: str) -> None:
    click.echo(f"warning: {printable(spelled(message, SPELLING))}", err=True)


# -- numbers and names as typed -------------------------------------------------------------------


class Integer(click.ParamType):
    """An integer in ASCII digits within [low, high]. click's INT takes whatever Python's int()
    takes (``８``, ``1_000``); a value out of range says which end it passed, and how far the
    range goes, rather than a rule it does not break."""

    name = "integer"

    def __init__(self, low: int, high: int, why: str = "") -> None:
        self.low, self.high, self.why = low, high, why

    def convert(self, value, param, ctx):
        if isinstance(value, int) and not isinstance(value, bool):
            number = value
        else:
            try:
                number = parse_int(str(value))
            except ValueError as error:
                self.fail(said(error), param, ctx)
        if number < self.low:
            self.fail(f"{shown(number)} is too small: at least {_readable(self.low)}", param, ctx)
        if number > self.high:
            self.fail(
                f"{shown(number)} is too large: at most {_readable(self.high)}{self.why}",
                param,
                ctx,
            )
        return number


def _readable(number: int) -> str:
    """1,000,000 with separators; a 19-digit bound as its digits, which a user can paste."""
    return f"{number:,}" if abs(number) < 10**12 else str(number)


class Number(click.ParamType):
    """A finite number in ASCII digits within [low, high] (click's FLOAT takes ``３.０``)."""

    name = "number"

    def __init__(self, low: float, high: float) -> None:
        self.low, self.high = low, high

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            number = value
        else:
            try:
                number = parse_float(str(value))
            except ValueError as error:
                self.fail(said(error), param, ctx)
        if not self.low <= number <= self.high:
            self.fail(f"{number:g} is not in {self.low:g} … {self.high:g}", param, ctx)
        return number


def count(low: int = 1, high: int | None = None) -> Integer:
    """A count option's type: ASCII digits, at least ``low``, at most a run's largest count."""
    from antmorph.text import MAX_COUNT

    return Integer(low, MAX_COUNT if high is None else high)


def _run_name(_ctx, _param, value: str | None) -> str | None:
    """``--name`` checked as the store checks it, before any database is opened or created:
    an empty name is refused, never taken to mean the default one."""
    from antmorph.store.runs import check_name  # the store's rule, one place

    if value is not None:
        try:
            check_name(value)
        except ValueError as error:
            raise click.BadParameter(said(error)) from None
    return value


def name_option(help: str):
    return click.option("--name", callback=_run_name, help=help)


def _protocol_name(_ctx, _param, value: str | None) -> str | None:
    """An empty ``--protocol`` is refused: it would silently mean the paper's protocol."""
    if value is not None:
        problem = name_problem(value, "a protocol name")
        if problem is not None:
            raise click.BadParameter(problem)
    return value


def protocol_option(default: str | None, help: str):
    return click.option(
        "--protocol",
        default=default,
        show_default=default is not None,
        callback=_protocol_name,
        help=help,
    )


# -- the database ---------------------------------------------------------------------------------


def _remember_database(_ctx, _param, value: str | None) -> str | None:
    """Hints name the database they were printed for (antmorph.text.command)."""
    use_database(value)
    return value


db_option = click.option(
    "--db",
    envvar="ANTMORPH_DB",
    default=None,
    metavar="PATH|URL",
    callback=_remember_database,
    help="Database file or SQLAlchemy URL [default: $ANTMORPH_DB or ./antmorph.db].",
)


def json_option(help: str):
    """``--json`` (the parameter ``as_json``): a command prints what it shows or did as one JSON
    value for scripts, with the exit status it has without it. ``help`` says what the value is."""
    return click.option("--json", "as_json", is_flag=True, help=help)


def echo_json(value) -> None:
    """What the database commands (rm, rename, tag, note, db …) print with ``--json``: one
    indented value, names as stored (not ASCII-escaped) but for the control and format
    characters a terminal would act on (:func:`antmorph.text.printable_json`)."""
    click.echo(printable_json(json.dumps(value, indent=1, ensure_ascii=False)))


def read_only(db: str | None) -> str | None:
    """``--db`` as the commands that only read it open it (verify, diff, export), for
    :func:`open_store`, so that its bytes stay. A SQLite file that is not in WAL mode (a ``db
    backup`` copy) or whose ``-wal`` holds commits (a killed run's) is opened ``mode=ro``: a
    read-write connection would switch the first to WAL, and the last one to close folds the
    log of the second into the file. An idle WAL file is opened as every reader opens it: its
    bytes stay, and the last connection to close removes the ``-wal`` and ``-shm`` it made,
    which a ``mode=ro`` one would leave behind. Either way SQLite's read locks are taken, so a
    writer in another process works on beside it. Anything else as given, for ``open_store``."""
    from antmorph.store.engine import HEADER_SIZE, database_url, read_header, sqlite_file

    try:
        url = database_url(db)
        path = sqlite_file(url)
        if path is None:  # not a SQLite file: open_store opens it as given
            return db
        header = read_header(path)  # never open()/close(): see read_header
    except Exception:  # not a file path, no such file, unreadable: open_store says which
        return db
    wal_mode = len(header) == HEADER_SIZE and header[WAL_MODE_BYTE] == WAL_MODE
    try:
        pending = os.path.getsize(f"{path}-wal") > 0
    except OSError:
        pending = False
    if wal_mode and not pending:
        return db
    return url.update_query_dict({"mode": "ro"}).render_as_string(hide_password=False)


WAL_MODE_BYTE, WAL_MODE = 18, 2
"""The file header's "write version" byte is 2 in WAL mode (sqlite.org/fileformat.html)."""


def open_store(db: str | None, *, create: bool = False):
    """The store ``--db`` names, or a one-line StoreError: an empty name, a directory, a pipe or
    a device, a missing directory (never created behind the user's back), an unknown kind of
    URL, a missing driver, a server that refuses the connection, a disk that fills while the
    schema is written."""
    from sqlalchemy.exc import DBAPIError, NoSuchModuleError

    from antmorph.store import RunStore, StoreError
    from antmorph.store.engine import describe, sqlite_file

    url = _url(db)
    path = sqlite_file(url)
    if path is not None:
        _check_database_file(path, create=create)
    try:
        return RunStore(url, create=create)
    except NoSuchModuleError:
        raise StoreError(
            f"unknown kind of database {url.drivername!r} in {describe(url)}: give a file path, "
            "sqlite:///PATH or postgresql://USER@HOST/DB"
        ) from None
    except ImportError as error:
        raise StoreError(_missing_driver(url, error)) from None
    except DBAPIError as error:
        reason = " ".join(str(error.orig).split())
        if path is not None and reason in ("disk I/O error", "database or disk is full"):
            reason += " (is the disk full, or the file over a size limit?)"
        raise StoreError(f"cannot open {describe(url)}: {reason}") from None


def missing_database(db: str | None) -> bool:
    """Whether ``--db`` names a SQLite file that does not exist yet, in a directory that does
    (anything else it could be wrong with is the one-line StoreError of :func:`open_store`): a
    command that may end with nothing to store (``evaluate --policy``) creates it only once it
    has something to."""
    from antmorph.store.engine import sqlite_file

    path = sqlite_file(_url(db))
    if path is None:
        return False
    _check_database_file(path, create=True)
    return not path.exists()


def _url(db: str | None):
    """``--db`` as a SQLAlchemy URL, or a one-line StoreError that shows no password, even of a
    URL that does not parse (``postgresql://bob:pw@[::1/db``)."""
    from sqlalchemy.exc import ArgumentError

    from antmorph.store import StoreError
    from antmorph.store.engine import database_url
    from antmorph.text import without_password

    if db is not None and not db.strip():
        raise StoreError("--db is empty: give a database file or a SQLAlchemy URL")
    try:
        return database_url(db)
    except (ArgumentError, ValueError) as error:
        # None is $ANTMORPH_DB's (click reads it into --db) or else ./antmorph.db: a path,
        # which always parses
        assert db is not None
        masked = without_password(db)
        reason = str(error)
        if masked != db:  # a reason that quotes the URL quotes it masked
            reason = reason.replace(db, masked)
        raise StoreError(
            f"--db {masked!r} is not a file path or a database URL ({reason})"
        ) from None


def _check_database_file(path: Path, *, create: bool) -> None:
    from antmorph.store import StoreError
    from antmorph.store.repository import check_database_file

    if path.is_dir():
        example = path / "antmorph.db"
        raise StoreError(f"{path} is a directory; give a database file, e.g. {example}")
    check_database_file(path)
    if create and not path.exists():
        parent = path.parent
        if not parent.exists():
            raise StoreError(f"cannot create {path}: the directory {parent} does not exist")
        if not parent.is_dir():
            raise StoreError(f"cannot create {path}: {parent} is not a directory")


def _missing_driver(url, error: ImportError) -> str:
    from antmorph.store.engine import describe

    if url.get_backend_name() == "postgresql":
        if url.get_driver_name() in ("psycopg", "psycopg_async"):
            return (
                f"{describe(url)} needs the PostgreSQL driver psycopg 3: "
                "pip install 'antmorph[postgres]'"
            )
        return (
            f"{describe(url)} names the driver {url.get_driver_name()}, which is not installed "
            f"({error}); use postgresql://… with pip install 'antmorph[postgres]'"
        )
    return f"{describe(url)} needs a driver that is not installed ({error})"


# -- the executor ---------------------------------------------------------------------------------

executor_options = [
    click.option(
        "--workers",
        type=Integer(1, 1_000_000),
        default=None,
        help="Rollout workers [default: one per core; more than one per core warns, more than "
        f"{WORKERS_PER_CORE_LIMIT} per core is refused].",
    ),
    click.option(
        "--executor",
        "executor_kind",
        type=click.Choice(EXECUTORS),
        default="pool",
        show_default=True,
        help="Where rollouts run: worker processes, this process, or Ray.",
    ),
    click.option(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="Ray cluster to join (e.g. ray://head:10001) [default: a local Ray instance].",
    ),
]


def with_executor_options(command):
    for option in reversed(executor_options):
        command = option(command)
    return command


def make_executor(
    kind: str, workers: int | None, ray_address: str | None, *, warn: Warn = plain_warning
):
    """The executor the options ask for (:func:`antmorph.exec.factory.make_executor`), its
    warnings the command's (results do not depend on the choice)."""
    from antmorph.exec import factory

    return factory.make_executor(kind, workers, ray_address, warn=warn)


def check_workers(workers: int | None, *, warn: Warn = plain_warning) -> int | None:
    """``--workers`` checked before anything starts (``exec.factory.check_workers``)."""
    from antmorph.exec import factory

    return factory.check_workers(workers, warn=warn)


# -- run settings ---------------------------------------------------------------------------------


SEED = Integer(0, MAX_SEED, " = 2**63 - 1 (seeds are stored as 64-bit integers)")

seed_option = click.option(
    "--seed",
    type=SEED,
    default=None,
    help="Root seed of every random stream, 0 … 2**63 - 1 [default: 0].",
)


class MergeAt(click.ParamType):
    """``600,800``: generations after which rules are halved, increasing; ``none`` for none."""

    name = "GENERATIONS"

    def convert(self, value, param, ctx):
        from antmorph.evolution.settings import parse_setting

        if isinstance(value, tuple):
            return value
        if not value.strip():
            self.fail("an empty value; give generations such as 600,800, or none for no merges")
        try:
            return parse_setting("merge_at", value)
        except ValueError as error:
            self.fail(said(error).replace("merge_at=", "").replace("merge_at", "--merge-at"))


MERGE_AT = MergeAt()


def _settings(_ctx, _param, values: tuple[str, ...]) -> dict[str, Any]:
    from antmorph.evolution.settings import parse_setting

    settings: dict[str, Any] = {}
    for item in values:
        name, equals, text = item.partition("=")
        if not equals:
            raise click.BadParameter(f"expected NAME=VALUE, e.g. sigma_init=0.05; got {item!r}")
        if name.strip() in FILE_KEYS:
            raise click.BadParameter(f"{name.strip()} is not a setting of the model: use --{name}")
        try:
            settings[name.strip()] = parse_setting(name.strip(), text)
        except ValueError as error:
            raise click.BadParameter(said(error)) from None
    return settings


settings_options = [
    click.option(
        "--set",
        "settings",
        multiple=True,
        metavar="NAME=VALUE",
        callback=_settings,
        help="Any setting of the run's configuration (repeatable), e.g. --set sigma_init=0.05 "
        "--set n_rules=768 --set hidden=64,32 --set merge_at=none; an unknown name lists them.",
    ),
    click.option(
        "--config",
        "config_file",
        type=click.Path(exists=True, dir_okay=False, path_type=Path),
        help="A TOML file of settings (and optionally preset, seed, name); the preset gives the "
        "rest, and options and --set override the file.",
    ),
]


branch_settings_option = click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="NAME=VALUE",
    callback=_settings,
    help="A setting the branch changes (repeatable), e.g. --set optimizer=cma to continue the "
    "merged rule set with CMA-ES; not the network's (model, hidden, n_rules).",
)


def with_settings_options(command):
    for option in reversed(settings_options):
        command = option(command)
    return command


FILE_KEYS = ("preset", "seed", "name")
"""What a --config file may hold besides the RunConfig settings."""


def read_config_file(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(settings, {preset, seed, name}) from a TOML file of top-level keys, every value checked
    as --set checks it."""
    from antmorph.evolution.settings import coerce_setting, setting_names

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # Python 3.10
        try:
            import tomli as tomllib
        except ModuleNotFoundError:
            raise ConfigError("--config needs Python 3.11 or `pip install tomli`") from None
    try:
        with path.open("rb") as file:
            data = tomllib.load(file)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path} is not valid TOML: {error}") from None
    extra = {key: data.pop(key) for key in FILE_KEYS if key in data}
    for key, kind in (("preset", str), ("name", str), ("seed", int)):
        if key in extra and (not isinstance(extra[key], kind) or isinstance(extra[key], bool)):
            raise ConfigError(f"{path}: {key} must be {'an integer' if kind is int else 'text'}")
    if "seed" in extra and not 0 <= extra["seed"] <= MAX_SEED:
        raise ConfigError(f"{path}: seed must be 0 … 2**63 - 1, got {shown(extra['seed'])}")
    if "name" in extra:
        from antmorph.store.runs import check_name

        try:
            check_name(extra["name"])
        except ValueError as error:
            raise ConfigError(f"{path}: name: {said(error)}") from None
    settings = {}
    for key, value in data.items():
        if isinstance(value, dict):
            raise ConfigError(
                f"{path}: [{key}] is a table; settings are top-level keys: "
                f"{', '.join([*FILE_KEYS, *setting_names()])}"
            )
        try:
            settings[key] = coerce_setting(key, value)
        except ValueError as error:
            raise ConfigError(f"{path}: {said(error)}") from None
    return settings, extra


def run_config(
    preset: str | None,
    config_file: Path | None,
    explicit: dict[str, Any],
    settings: dict[str, Any],
    *,
    warn: Warn = plain_warning,
):
    """(config, preset name, file extras) with preset < config file < options and --set.

    An option and a --set of the same setting must agree; a preset cut short by --generations
    loses its later merges with a warning, while merges asked for outside the run are an error.
    """
    from antmorph.api.commands import training_config

    from_file, extra = read_config_file(config_file) if config_file else ({}, {})
    for name, value in explicit.items():
        if name in settings and settings[name] != value:
            raise ConfigError(
                f"{name} is given twice: --{name.replace('_', '-')} and --set {name}=…"
            )
    if preset is None:  # an empty --preset is an unknown preset, not the default one
        preset = extra.get("preset", "demo")
    changes = {**from_file, **explicit, **settings}
    return training_config(preset, changes, warn=warn), preset, extra


# -- progress output ------------------------------------------------------------------------------

progress_options = [
    click.option(
        "--log-format",
        type=click.Choice(["auto", "bar", "text", "json"]),
        default="auto",
        show_default=True,
        help="Progress: a live bar (auto when stderr is a terminal), one plain line per "
        "generation (auto otherwise: nohup, a log file), or JSON lines with the same fields.",
    ),
    click.option(
        "--quiet", "-q", is_flag=True, help="No progress: only warnings, errors, the last line."
    ),
]


def with_progress_options(command):
    for option in reversed(progress_options):
        command = option(command)
    return command


def is_terminal(stream) -> bool:
    try:
        return stream.isatty() and os.environ.get("TERM") != "dumb"
    except (AttributeError, ValueError):
        return False


def parse_bodies(value: str, option: str):
    """Bodies from a comma list: 'standard', 'novel' (all 30), 'harsh' (the 14 harsher ones),
    FL-0.35, thigh-FL-0.30, lame-FL, ... (``morphology.bodies``), or 0.4/0.4/0.38/0.4."""
    from antmorph.env.morphology import bodies

    chosen = bodies(filter(None, (part.strip() for part in value.split(","))))
    if not chosen:
        raise ConfigError(f"{option} names no body")
    return chosen
