"""What antmorph refuses, told apart from what went wrong inside it.

Every error antmorph raises on purpose (a value it cannot use, a database it will not touch, a
run that cannot go on) is an :class:`AntmorphError`: the command line prints it as one
``error:`` line, and anything else (a ``ValueError`` from numpy about a shape, a ``KeyError``)
is a bug and keeps its traceback. :class:`ConfigError` is also a ``ValueError``, so code that
caught the ``ValueError`` antmorph raised before keeps working.

A message names what the caller gave as the caller spells it: ``option("merge_at")`` in a
message reads ``merge_at`` from Python and ``--merge-at`` on the command line, which renders
the error with :func:`spelled` and its own names (exec/factory's ``option=`` is the same idea
for one message).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping

_MARK = "\x1f"  # the unit separator: never in text a user types (text.printable escapes it)
_OPTION = re.compile(f"{_MARK}([a-z][a-z0-9_]*){_MARK}")

Spelling = Callable[[str], str]
"""How a caller names a parameter: ``"merge_at"`` → ``"merge_at"`` or ``"--merge-at"``."""


def option(name: str) -> str:
    """``name`` (a parameter as Python spells it) in a message, for the caller to spell."""
    return f"{_MARK}{name}{_MARK}"


def python_spelling(name: str) -> str:
    return name


def command_line_spelling(renamed: Mapping[str, str] | None = None) -> Spelling:
    """``merge_at`` → ``--merge-at``; ``renamed`` for a command's options spelled otherwise
    (``{"settings": "--set"}``)."""
    table = dict(renamed or {})
    return lambda name: table.get(name, "--" + name.replace("_", "-"))


def spelled(text: str, spelling: Spelling = python_spelling) -> str:
    """``text`` with every :func:`option` in it spelled by ``spelling``."""
    return _OPTION.sub(lambda match: spelling(match[1]), text)


class AntmorphError(Exception):
    """Something antmorph refuses or cannot do, said in one line a user can act on."""

    def __str__(self) -> str:
        return spelled(super().__str__())

    def message(self, spelling: Spelling = python_spelling) -> str:
        """The message with the parameters it names spelled by ``spelling``."""
        return spelled(super().__str__(), spelling)


class ConfigError(AntmorphError, ValueError):
    """A value the caller gave (a setting, an option, a name, a file's content) that antmorph
    cannot use; nothing was written."""
