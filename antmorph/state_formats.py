"""How an optimizer's stored state begins: one definition for the optimizer that writes it and
for the store that measures it.

A checkpoint holds an optimizer's state as bytes (``antmorph/evolution/es.py``,
``cma_es.py``, ...). The store, a floor below the optimizers, checks them without knowing them:
``antmorph db check`` reads a state's header to say whether its length fits and whether what a
resume continues from is finite, and never decodes a covariance matrix to do it. So each format
is a :class:`StateFormat` on the ground floor, found by its first four bytes
(:func:`format_of`); the optimizer packs its header with the same ``header`` the store unpacks.
OpenES's and CMA-ES's are here; another optimizer's is registered with it
(``antmorph.evolution.optimizers.register``).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from antmorph.errors import ConfigError

Fields = tuple[Any, ...]
"""A header's fields, as :meth:`struct.Struct.unpack_from` gives them."""


@dataclass(frozen=True)
class StateFormat:
    """One optimizer's state bytes: a header, then what the header says follows.

    Every header begins with the magic (``4s``), the format's version (``H``) and the number of
    parameters (``q``); what comes after is the format's own.
    """

    words: str  # what a message calls such a state: "an ES state"
    magic: bytes  # its first four bytes
    version: int
    header: struct.Struct
    body: Callable[[Fields], int]  # the bytes after the header, from the header's fields
    resumed: Callable[[bytes, Fields], Mapping[str, Any]]  # what a resume continues from, by name

    def __post_init__(self) -> None:
        if len(self.magic) != 4 or not self.header.format.startswith("<4sHq"):
            raise ValueError(f"a state header begins <4sHq (magic, version, n): {self.words}")

    def fields(self, data: bytes) -> Fields:
        """The header's fields; ValueError for bytes of another format or version."""
        if len(data) < self.header.size:
            raise ConfigError(f"not {self.words}: {len(data)} bytes, its header takes more")
        fields = self.header.unpack_from(data)
        if fields[:2] != (self.magic, self.version):
            raise ConfigError(
                f"not {self.words} of format {self.version}: {fields[0]!r} v{fields[1]}"
            )
        return fields

    def size(self, fields: Fields) -> int:
        """The whole state's bytes, as its header gives them."""
        return self.header.size + self.body(fields)


def _es_resumed(data: bytes, fields: Fields) -> dict[str, Any]:
    _, _, n, _, _, sigma, learning_rate = fields
    values = np.frombuffer(data, "<f8", 3 * n, ES_FORMAT.header.size)
    return {
        "σ": sigma,
        "lr": learning_rate,
        "mean": values[:n],
        "Adam's m": values[n : 2 * n],
        "Adam's v": values[2 * n :],
    }


def _cma_body(fields: Fields) -> int:
    _, _, n, _, _, text, values = fields
    return int(8 * n + text + 8 * values)  # struct's ints, as a checker knows them


def cma_resumed(data: bytes, fields: Fields) -> dict[str, Any]:
    """σ and the mean, which a pycma state (CMA-ES's, the separable one's) begins with."""
    n, sigma = fields[2], fields[4]
    return {"σ": sigma, "mean": np.frombuffer(data, "<f8", n, struct.calcsize(CMA_HEADER))}


ES_FORMAT = StateFormat(
    "an ES state",
    b"AMES",
    1,
    struct.Struct("<4sHqqqdd"),  # magic, format version, n, Adam's t, generation, σ, lr
    lambda fields: 3 * 8 * fields[2],  # the mean, Adam's m and v: float64 each
    _es_resumed,
)
"""OpenES's state (:class:`antmorph.evolution.es.ESState`)."""

CMA_HEADER = "<4sHqqdqq"
"""magic, version, n, generation, σ, bytes of the JSON index, float64 values after it; then n
float64 (the mean), the index, the values (:class:`antmorph.evolution.cma_es.CMAState`)."""

CMA_FORMAT = StateFormat(
    "a CMA-ES state", b"AMCM", 1, struct.Struct(CMA_HEADER), _cma_body, cma_resumed
)
"""CMA-ES's state (:class:`antmorph.evolution.cma_es.CMAState`)."""


def cma_like(words: str, magic: bytes) -> StateFormat:
    """A format laid out as CMA-ES's under another magic: another optimizer built on pycma."""
    return StateFormat(words, magic, 1, struct.Struct(CMA_HEADER), _cma_body, cma_resumed)


FORMATS: dict[bytes, StateFormat] = {f.magic: f for f in (ES_FORMAT, CMA_FORMAT)}
"""Every known state format by its magic."""


def register_format(state_format: StateFormat) -> None:
    """Make a format known to the store's checks; a magic names one format only."""
    known = FORMATS.get(state_format.magic)
    if known is not None and known != state_format:
        raise ValueError(f"state magic {state_format.magic!r} is {known.words}'s already")
    FORMATS[state_format.magic] = state_format


def format_of(data: bytes) -> StateFormat | None:
    """The format a state's first bytes name; ``None`` for bytes of none."""
    return FORMATS.get(bytes(data[:4]))


def longest_header() -> int:
    """The most bytes any known header takes (what a check reads of each state first)."""
    return max(f.header.size for f in FORMATS.values())
