"""Listings that fit a narrow terminal: aligned columns, one line a row, no cell ever cut.

A boxed rich table at 80 columns folds a long name onto three lines and cuts ``INTERRUPTED``
to ``INTERRUPT…``. Below ~120 columns ``runs`` and ``study show`` print this form instead:
plain aligned columns (as ``docker ps`` does) from which whole columns are dropped, least
important first, until the line fits, and whose last column (a name, whatever its length) is
never padded, cut or folded: a name too long for the line runs on, whole, as the terminal
wraps it. What was dropped is said under the listing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rich.console import Console
from rich.text import Text

GAP = "  "
NARROW = 120
"""Below this many columns a listing takes this compact form."""


@dataclass(frozen=True)
class Column:
    """One column: its ``header``; ``keep`` ranks it on a narrow line (the lowest goes first;
    None: never dropped); ``right``: numbers, aligned on the right."""

    header: str
    keep: int | None = None
    right: bool = False


def fit(columns: Sequence[Column], rows: Sequence[Sequence[str | Text]], width: int) -> list[int]:
    """The indices of the columns shown at ``width``: every column, less the lowest ``keep``
    ones until a line of the widest cells fits (the last shown column counts whole)."""
    shown = list(range(len(columns)))
    widths = [max([len(columns[i].header), *(len(_plain(row[i])) for row in rows)]) for i in shown]
    droppable = sorted(
        (i for i in shown if columns[i].keep is not None), key=lambda i: (columns[i].keep, -i)
    )

    def length() -> int:
        return sum(widths[i] for i in shown) + len(GAP) * (len(shown) - 1)

    while length() > width and droppable:
        shown.remove(droppable.pop(0))
    return shown


def lines(
    columns: Sequence[Column],
    rows: Sequence[Sequence[str | Text]],
    shown: Sequence[int],
) -> list[Text]:
    """The header and one line a row of the ``shown`` columns, aligned; the last one unpadded.
    A cell may be a :class:`Text` (a styled state); its plain text sets the width."""
    widths = {
        i: max([len(columns[i].header), *(len(_plain(row[i])) for row in rows)]) for i in shown
    }
    out = []
    for cells, style in ((tuple(c.header for c in columns), "bold"), *((r, "") for r in rows)):
        line = Text(style=style)
        for n, i in enumerate(shown):
            value = cells[i]
            cell = value if isinstance(value, Text) else Text(value)
            pad = " " * (widths[i] - len(cell.plain))
            last = n == len(shown) - 1
            if columns[i].right:
                line.append(pad)
            line.append_text(cell)
            if not columns[i].right and not last:
                line.append(pad)
            if not last:
                line.append(GAP)
        out.append(line)
    return out


def print_lines(console: Console, texts: Sequence[Text]) -> None:
    """Each line as it is: never folded or cut at the console's width (a long name runs on)."""
    for text in texts:
        console.print(text, soft_wrap=True, overflow="ignore", crop=False)


def dropped_note(columns: Sequence[Column], shown: Sequence[int], width: int, more: str) -> str:
    """What a narrow listing left out, and where to see it: ``more``, e.g. ``--json``."""
    left_out = [c.header for i, c in enumerate(columns) if i not in shown]
    if not left_out:
        return ""
    return f"(not shown at {width} columns: {', '.join(left_out)}; {more})"


def _plain(cell: str | Text) -> str:
    return cell.plain if isinstance(cell, Text) else cell
