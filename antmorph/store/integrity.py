"""Checksums of stored blobs: written with them, checked whenever they are read.

``PRAGMA integrity_check`` sees only SQLite's own structure: a flipped bit inside a checkpoint
passes it, and a branch would then continue from another ES mean without a word. So every blob
column ``x`` has an ``x_crc32`` column, the CRC-32 (``zlib.crc32``) of the exact bytes, written in
the transaction that writes the blob. Reading a blob whose checksum does not match raises
:class:`CorruptBlobError` naming the run, the generation and the column; ``antmorph db check``
scans a whole database.

Why CRC-32: it catches every burst of up to 32 flipped bits and all but 2⁻³² of the rest, which
is what storage corruption looks like; it costs about 1 ms on a 1.5 MB checkpoint, where SHA-256
costs 10 ms. It does not protect against deliberate edits (nothing in a file you can write does).
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, NoReturn

from antmorph.store.errors import DamagedRecordError
from antmorph.text import command

BLOBS: dict[str, tuple[str, ...]] = {
    "generations": ("fitness",),
    "checkpoints": ("state",),
    "rule_assignments": ("rule_index",),
    "merge_events": ("cluster_sizes", "rule_table_before", "rule_table_after"),
}
"""Every checksummed blob column, by table; the checksum column is ``<column>_crc32``."""


def checksum(blob: bytes) -> int:
    """The CRC-32 of a blob, as an unsigned 32-bit integer."""
    return zlib.crc32(blob)


def checksum_column(column: str) -> str:
    return f"{column}_crc32"


def matches(blob: bytes | None, stored: int | None) -> bool:
    return blob is not None and stored is not None and checksum(blob) == stored


@dataclass(frozen=True)
class BlobProblem:
    """One blob whose bytes do not match its checksum (or that has none)."""

    table: str
    column: str
    run_id: int
    run_name: str | None
    where: str  # "generation 5", "version 1 (generation 4)"
    missing: bool

    def message(self, location: str, *, hint: bool = True) -> str:
        run = f"run {self.run_name!r} (id {self.run_id})" if self.run_name else f"run {self.run_id}"
        what = "has no checksum" if self.missing else "does not match its checksum"
        blob = f"{self.table}.{self.column}"
        line = f"corrupt data in {location}: {blob} of {run}, {self.where}, {what}"
        return f"{line}; `{command('db', 'check')}` lists every damaged blob" if hint else line


def scan_rows(rows: Iterable[Any], table: str, names: dict[int, str]) -> Iterator[BlobProblem]:
    """Problems among rows of ``table`` carrying ``run_id``, a position and each blob with its
    checksum (as :meth:`antmorph.store.admin.AdminRepository.check` selects them)."""
    for row in rows:
        for column in BLOBS[table]:
            blob, stored = getattr(row, column), getattr(row, checksum_column(column))
            if not matches(blob, stored):
                yield BlobProblem(
                    table,
                    column,
                    row.run_id,
                    names.get(row.run_id),
                    position(table, row),
                    missing=stored is None,
                )


def position(table: str, row: Any) -> str:
    """Where in its run a row is, as messages say it (a selected row or a mapped one: anything
    with the table's columns as attributes)."""
    if table == "rule_assignments":
        made = "run start" if row.generation is None else f"generation {row.generation}"
        return f"assignment version {row.version} ({made})"
    return f"generation {row.generation}"


class UnreadableJSON:
    """What a JSON column reads as when its stored value is not what antmorph wrote there: text
    that does not parse (a hand edit, a tool that wrote half of it), or, in a column that holds
    an object (a run's config, a provenance record), another JSON value (``[]``, ``null``,
    ``"x"``: :func:`object_or_unreadable`). The row still loads, so a listing can show the
    other runs, and the reader that needs the value names the run (:class:`DamagedRecordError`).
    Anything else that touches it gets that error too, one line, never a traceback from deep
    inside a report."""

    __slots__ = ("reason", "text", "what")

    def __init__(self, text: str | bytes, reason: str, what: str = "not valid JSON") -> None:
        self.text, self.reason, self.what = text, reason, what

    def refuse(self, *_args: object, **_kwargs: object) -> NoReturn:
        raise DamagedRecordError(
            f"a stored JSON value is {self.what} ({self.reason}); `{command('db', 'check')}` "
            "names its row"
        )

    __getitem__ = __iter__ = __len__ = __contains__ = refuse

    def __getattr__(self, name: str) -> NoReturn:  # .get, .items, .keys …
        if name.startswith("__"):
            raise AttributeError(name)
        self.refuse()

    def __repr__(self) -> str:
        return f"UnreadableJSON({self.what!r}, {self.reason!r})"


def read_json(text: str | bytes) -> Any:
    """The engine's JSON reader (``json_deserializer``): :class:`UnreadableJSON` for text that
    does not parse, instead of an error that names no row."""
    try:
        return json.loads(text)
    except ValueError as error:
        return UnreadableJSON(text, str(error))


def object_problem(value: Any) -> str | None:
    """Why a value read from a column that holds a JSON object is not one ("it holds an
    array"); ``None`` for an object (or JSON that does not parse: :func:`read_json` says why)."""
    if isinstance(value, (dict, UnreadableJSON)):
        return None
    kinds = ((bool, "a boolean"), (str, "a string"), ((int, float), "a number"), (list, "an array"))
    kind = next((name for types, name in kinds if isinstance(value, types)), "null")
    return f"it holds {kind}"


def object_or_unreadable(value: Any) -> Any:
    """A JSON object column's value as readers get it: the object, or :class:`UnreadableJSON`
    saying what it holds instead (``[]``, ``null``, ``"x"`` would otherwise fail far from the
    row, ``'list' object has no attribute 'get'``, naming no run)."""
    reason = object_problem(value)
    if reason is None:
        return value
    return UnreadableJSON(json.dumps(value), reason, "not a JSON object")
