"""``antmorph dashboard``: serve a read-only web view of the database (antmorph.dashboard)."""

from __future__ import annotations

import click

from antmorph.cli.options import Integer, db_option, read_only

HOST_HELP = (
    "Address to listen on. Anything but 127.0.0.1, localhost or ::1 serves to the network "
    "and needs a token (one is made and printed unless --token gives it)."
)


@click.command()
@db_option
@click.option("--host", default="127.0.0.1", show_default=True, help=HOST_HELP)
@click.option(
    "--port",
    type=Integer(0, 65535),
    default=8765,
    show_default=True,
    help="Port to listen on (0: any free one, printed).",
)
@click.option(
    "--token",
    metavar="TOKEN",
    default=None,
    envvar="ANTMORPH_DASHBOARD_TOKEN",
    help="Require this token on every request (also $ANTMORPH_DASHBOARD_TOKEN).",
)
def dashboard(db, host, port, token):
    """Watch runs, studies and Table 1 live in a web browser (read-only).

    Opens the database read-only (a SQLite file mode=ro, PostgreSQL in read-only
    transactions, as antmorph.open does) and serves its runs (filtered, sorted, live), each
    run's curves (new points within seconds of each generation), merges, lineage, settings,
    provenance and evaluations, the studies with their progress and ETA, Table 1 with
    `compare`'s statistics, and several models' curves with CSV, PNG and SVG export. It never
    writes to the database. Ctrl-C stops it. docs/dashboard.md says more.
    """
    _require_the_extra()
    from antmorph.api.client import open as open_database
    from antmorph.dashboard.app import needs_token
    from antmorph.dashboard.server import new_token, serve
    from antmorph.text import without_password

    if token is not None and (len(token) < 8 or not token.isprintable() or " " in token):
        raise click.BadParameter(
            "a token is 8 or more printable characters, no spaces", param_hint="--token"
        )
    if needs_token(host) and token is None:
        token = new_token()
    from antmorph.cli.options import open_store

    open_store(read_only(db)).close()  # the one-line refusals: no file, not antmorph's, ...
    with open_database(db) as probe:  # a server that refuses, a damaged run: before serving
        probe.runs()
    shown = "the default database" if db is None else without_password(str(db))

    def say(address: str) -> None:
        click.echo(f"antmorph dashboard of {shown} (read-only): {address}")
        click.echo("Ctrl-C stops it.")

    serve(db, host, port, token, db, say)


def _require_the_extra() -> None:
    """The web stack is the ``dashboard`` extra: without it, one line that says how to add it."""
    import importlib

    missing = []
    for module in ("starlette", "uvicorn", "jinja2"):
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise click.ClickException(
            f"the dashboard needs {', '.join(missing)}: pip install 'antmorph[dashboard]'"
        )
