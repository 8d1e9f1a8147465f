"""What people type and read: numbers in ASCII digits, names without control or format
characters, counts with the right noun, long values cut short in messages, what users typed shown
without its escape sequences, and the command to type next.

Python's ``int()`` and ``float()`` take any Unicode digit (``int("８") == 8``) and underscores
(``int("1_0") == 10``); a setting typed that way would be stored as a number nobody typed, so
every number antmorph reads from text goes through :func:`parse_int` or :func:`parse_float`.
"""

from __future__ import annotations

import json
import math
import numbers
import re
import shlex
import unicodedata

from antmorph.errors import ConfigError

ECHO_LIMIT = 40
"""Characters of a value a message repeats; a longer one is cut, with its length."""

_INTEGER = re.compile(r"[+-]?[0-9]+")
_DECIMAL = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")
_CONTROL = ("Cc", "Cf", "Zl", "Zp")
"""Unicode categories no name may hold and no printed user text shows as they are: C0/C1 controls
(newline, tab, escape …), format characters (a right-to-left override, a zero-width space: text
that reads otherwise than it is) and line and paragraph separators."""
_IRREGULAR = {"body": "bodies", "branch": "branches", "process": "processes"}

_database: str | None = None


MAX_COUNT = 1_000_000
"""Most generations, population, episode steps or checkpoint interval a run may ask for: 625 ×
the paper's generations, 2,000 × its population, 1,000 × its episodes. A larger count is a typo
(or a run that could never end), refused before anything starts."""


def shown(value: object) -> str:
    """``repr(value)``, cut to its first :data:`ECHO_LIMIT` characters (and its length) when
    longer: a 100,000-character tag must not become a 100 kB error line."""
    text = value if isinstance(value, str) else str(value)
    if len(text) <= ECHO_LIMIT:
        return repr(value) if isinstance(value, str) else text
    return f"{text[:ECHO_LIMIT]!r}… ({len(text):,} characters)"


def cut_long_words(message: str, limit: int = 200) -> str:
    """``message`` with every word longer than ``limit`` cut as :func:`shown` cuts a value: the
    last guard of an error line against an echo that nothing upstream shortened (click's own
    messages, a path in an OS error)."""
    return re.sub(
        rf"\S{{{limit + 1},}}",
        lambda word: f"{word[0][:ECHO_LIMIT]}… ({len(word[0]):,} characters)",
        message,
    )


def parse_int(text: str) -> int:
    """An integer in ASCII digits (an optional sign, no underscores); a ValueError otherwise."""
    stripped = text.strip()
    if not _INTEGER.fullmatch(stripped):
        raise ValueError(f"{shown(text)} is not an integer (digits 0-9)")
    return int(stripped)


def parse_float(text: str) -> float:
    """A finite number in ASCII (``0.05``, ``-1``, ``1e-3``); a ValueError otherwise."""
    stripped = text.strip()
    if not _DECIMAL.fullmatch(stripped) or not math.isfinite(number := float(stripped)):
        raise ValueError(f"{shown(text)} is not a number (digits 0-9, e.g. 0.05 or 1e-3)")
    return number


def is_id(text: str) -> bool:
    """Whether ``text`` reads as a numeric id: ASCII digits only (``"１"`` does not)."""
    return text.isascii() and text.isdigit()


def run_ref(text: str | int) -> int | str:
    """A run as typed: ASCII digits are an id (names are never all digits), anything else a
    name. Digits of another script (``１``) would be read as an id by int(): refused. From
    Python an integer is an id too (numpy's, as a DataFrame's ``id`` column holds them)."""
    if not isinstance(text, str):
        if isinstance(text, bool) or not isinstance(text, numbers.Integral):
            raise TypeError(f"a run is an id or a name, not {type(text).__name__} {text!r}")
        return int(text)
    if text.isdigit() and not is_id(text):
        raise ConfigError(f"run {shown(text)}: a run id is written in ASCII digits (0-9)")
    return int(text) if is_id(text) else text


def name_problem(name: str, what: str = "a run name") -> str | None:
    """Why ``name`` cannot name something people type and read back, or None: it is empty,
    starts or ends with a space, or holds a newline, tab or another control character, or a
    format character (``\\u202e`` would show ``evil`` as ``live``)."""
    if not name or not name.strip():
        return f"{what} cannot be empty"
    if name != name.strip():
        return f"{what} cannot start or end with a space: {shown(name)}; try {shown(name.strip())}"
    control = next((c for c in name if _is_control(c)), None)
    if control is not None:
        kind = "format" if unicodedata.category(control) == "Cf" else "control"
        return f"{what} cannot hold {kind} characters ({control!r}): {shown(name)}"
    return None


def printable(text: object) -> str:
    """``text`` as a terminal may be sent it: every control and format character (an escape
    sequence's ESC, a bell, a right-to-left override, a newline) written as its escape
    (``\\x1b``, ``\\u202e``, ``\\n``), so that a note, tag or name shows what it holds and never
    clears the screen, retitles the window or reorders a line. Everything antmorph prints of what
    users typed goes through it (``show``, ``runs``, tables, ``error:`` lines)."""
    text = str(text)
    if not any(_is_control(c) for c in text):  # the common case: no copy
        return text
    return "".join(_escaped(c) if _is_control(c) else c for c in text)


def printable_json(document: str) -> str:
    """A JSON document, written with its text as it is (``ensure_ascii=False``), as a terminal
    may be sent it: every control or format character JSON leaves raw (a C1 control such as
    the CSI U+009B, a right-to-left override, DEL) as its ``\\u`` escape. A parser reads the
    same value; a terminal gets nothing it would act on. JSON escapes C0 controls in strings
    itself, so a raw newline is the document's own indentation and stays."""

    def raw(c: str) -> bool:
        return c != "\n" and _is_control(c)

    if not any(map(raw, document)):  # the common case: no copy
        return document
    escape = json.JSONEncoder(ensure_ascii=True).encode
    return "".join(escape(c)[1:-1] if raw(c) else c for c in document)


def _is_control(character: str) -> bool:
    return unicodedata.category(character) in _CONTROL


def _escaped(character: str) -> str:
    """``\\x1b``, ``\\n``, ``\\u202e``: as Python writes the character in a string literal."""
    return repr(character)[1:-1]


def plural(count: int, noun: str) -> str:
    """``1 body``, ``2 bodies``, ``1,600 generations``: the count with its noun agreeing."""
    if count == 1:
        return f"{count:,} {noun}"
    consonant_y = noun.endswith("y") and noun[-2:-1] not in tuple("aeiou")
    many = _IRREGULAR.get(noun) or (f"{noun[:-1]}ies" if consonant_y else f"{noun}s")
    return f"{count:,} {many}"


def use_database(text: str | None) -> None:
    """The database the commands of this process act on, as the user named it (``--db`` or
    ``$ANTMORPH_DB``); None for the default ./antmorph.db. The CLI sets it once per command."""
    global _database
    _database = text


_THIS_PROCESS = object()
"""``command``'s default database: the one :func:`use_database` was told."""


def command(*arguments: object, database: object = _THIS_PROCESS) -> str:
    """``antmorph ARGUMENTS…`` as a shell would take it (``command("study", "plan", name)``),
    with ``--db …`` when the database is not the default, so that a hint acts on the database
    it was printed for, not on ./antmorph.db. A URL's password shows as ``***``: the hint is
    printed into logs, and whoever types it knows the password. ``database``: the database the
    hint is for (None: the default one) where it is not this process's (:func:`use_database`)."""
    words = ["antmorph", *(shlex.quote(str(a)) for a in arguments)]
    if database is _THIS_PROCESS:
        database = _database
    if database is not None:
        words += ["--db", shlex.quote(without_password(str(database)))]
    return " ".join(words)


_USERINFO = re.compile(r"(://[^:/@]*:)(.*)@")
"""``scheme://user:PASSWORD@``: the password up to the last ``@`` (a password holding one,
unescaped, is masked whole; a later ``@`` in the path masks more than the password, never less)."""


def without_password(text: str) -> str:
    """A database as messages may show it: a URL's password as ``***``, whether or not the URL
    parses (``postgresql://bob:pw@[::1/db`` does not, and an error about it must not print it)."""
    if "://" not in text:
        return text
    try:
        from sqlalchemy.engine import make_url

        url = make_url(text)
    except Exception:  # a URL that does not parse: its password found by its shape
        return _USERINFO.sub(r"\1***@", text, count=1)
    return url.render_as_string(hide_password=True) if url.password else text


def duration(seconds: float | None) -> str:
    """3 h 20 min, 4 min 10 s, 12 s: what an ETA or a wall time reads as ("-" for none)."""
    if seconds is None or not math.isfinite(seconds):
        return "-"
    seconds = max(0, int(round(seconds)))
    days, rest = divmod(seconds, 86400)
    hours, rest = divmod(rest, 3600)
    minutes, secs = divmod(rest, 60)
    if days:
        return f"{days} d {hours} h"
    if hours:
        return f"{hours} h {minutes} min"
    if minutes:
        return f"{minutes} min {secs} s"
    return f"{secs} s"
