"""`antmorph diff A B`: the settings that differ between two runs or presets, those that decide
results (and so Table 1's rows) first; ``--json`` for scripts.

The comparison is :func:`antmorph.report.diff.diff_configs`; this module parses and prints. It
opens the database as `antmorph verify` does, so that the file stays byte for byte as it was,
and reads one snapshot. With no database at all, two presets are still compared.
"""

from __future__ import annotations

import click
from rich.console import Console
from rich.table import Table
from rich.text import Text

from antmorph.cli.options import (  # read_only: its bytes stay
    db_option,
    echo_json,
    json_option,
    open_store,
    read_only,
)
from antmorph.text import is_id, printable


@click.command()
@click.argument("a", metavar="A")
@click.argument("b", metavar="B")
@db_option
@json_option("One JSON object, for scripts.")
def diff(a, b, db, as_json):
    """The settings that differ between A and B, those that decide results first.

    A and B are runs (id or name) or presets (`antmorph presets`): a name that is no run's is
    the preset's config, and a run's name wins over a preset's; the first lines say which each
    side is. Then, each group a table (setting, A, B): the settings that decide results, i.e.
    the model and its Table 1 row (for a branch also its parent model and merge point); those
    that decide nothing (description, checkpoint_every, the preset label); and for two runs
    their seeds and the software and machine each was started with, with any resume under
    others. The last line says whether A and B are one model. Reads only.

    \b
    Examples:
      antmorph diff mine demo      # what run `mine` changed of the demo preset
      antmorph diff 3 4 --json     # runs 3 and 4, for scripts
      antmorph diff demo demo-hml  # two presets (no database needed)
    """
    from antmorph.report.diff import diff_configs

    store = _open(db, (a, b))
    if store is None:
        found = diff_configs(None, a, b)
    else:
        with store, store.reading():
            found = diff_configs(store, a, b)
    if as_json:
        echo_json(found.to_json())
        return
    _print(found)


def _open(db: str | None, refs: tuple[str, str]):
    """The store, read so that its file stays as it was; None where there is no database and
    every ref names a preset (there is then no run that could be meant)."""
    from antmorph.evolution.presets import PRESETS
    from antmorph.store import MissingDatabaseError

    try:
        return open_store(read_only(db))
    except MissingDatabaseError:
        if all(not is_id(ref) and ref in PRESETS for ref in refs):
            return None
        raise


def _print(found) -> None:
    from antmorph.evolution.settings import setting_text

    out = Console(highlight=False)
    out.print(Text(printable(f"A: {found.a.describe()}")), soft_wrap=True)
    out.print(Text(printable(f"B: {found.b.describe()}")), soft_wrap=True)
    for title, rows in found.groups():
        out.print(Text(title, style="italic"), soft_wrap=True)  # a title would wrap to the table
        table = Table()
        for column in ("setting", "A", "B"):
            table.add_column(column)
        for row in rows:
            table.add_row(
                *(
                    Text(printable(cell))
                    for cell in (row.setting, *map(setting_text, (row.a, row.b)))
                )
            )
        out.print(table)
    for resumed in found.resumed:
        side = found.a if resumed.side == "a" else found.b
        out.print(Text(printable(resumed.describe(side))), soft_wrap=True)
    out.print(Text(printable(found.verdict())), soft_wrap=True)
