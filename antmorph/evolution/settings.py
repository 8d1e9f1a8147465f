"""Run settings by their flat names, from text (`antmorph run --set NAME=VALUE`, a study's
`--set`) or typed (`--config FILE.toml`, ``Client.train(popsize=8)``). Generic over the fields
and type hints of ``RunConfig`` and its ``ESSettings``, so a setting added there can be set
without touching this code. The settings themselves, and what values they allow, are
:mod:`antmorph.evolution.config`'s.
"""

from __future__ import annotations

import difflib
import math
import types
import typing
from typing import Any

from antmorph.errors import ConfigError
from antmorph.evolution.config import ES_SETTINGS, STORED_ORDER, RunConfig
from antmorph.evolution.es import ESSettings
from antmorph.text import parse_float, parse_int, shown

_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")
_NONE = ("none", "null")


def setting_names() -> list[str]:
    """Every setting of a run by its flat name, in stored order: what `--set` and `--config`
    accept."""
    return list(STORED_ORDER)


def setting_text(value: Any) -> str:
    """A setting's value as `--set` takes it (what :func:`parse_setting` reads back): ``0.05``,
    ``64,32``, ``true``, ``none``; a mapping as ``key value, ...``."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ",".join(map(setting_text, value)) or "none"
    if isinstance(value, dict):
        return ", ".join(f"{k} {setting_text(v)}" for k, v in value.items())
    return str(value)


def parse_setting(name: str, text: str) -> Any:
    """The value of ``name`` from command-line text: ``768``, ``0.05``, ``true``, ``64,32``,
    ``none``. An unknown name, an empty value or a value of the wrong type is a one-line
    ValueError that lists the settings, or says what the setting takes (numbers in ASCII digits:
    ``８`` is refused, not read as 8)."""
    hint = _setting_type(name)
    if not text.strip():
        raise ConfigError(f"{name}= is empty: {name} takes {_describe(hint)}")
    try:
        value = _parse(text.strip(), hint)
    except ValueError:
        ascii_only = " in ASCII digits (0-9)" if _foreign_digits(text) else ""
        raise ConfigError(
            f"{name}={shown(text)}: {name} takes {_describe(hint)}{ascii_only}"
        ) from None
    _check_setting(name, value)
    return value


def coerce_setting(name: str, value: Any) -> Any:
    """The value of ``name`` from a TOML file: typed already (``[64, 32]``, ``0.05``), or text
    parsed as on the command line (``"none"``)."""
    if isinstance(value, str):
        return parse_setting(name, value)
    hint = _setting_type(name)
    try:
        value = _coerce(value, hint)
    except ValueError:
        raise ConfigError(f"{name} = {shown(value)}: {name} takes {_describe(hint)}") from None
    _check_setting(name, value)
    return value


def _setting_type(name: str) -> Any:
    hints = typing.get_type_hints(ESSettings if name in ES_SETTINGS else RunConfig)
    if name not in hints or name not in setting_names():
        close = difflib.get_close_matches(name, setting_names(), n=1)
        maybe = f" (did you mean {close[0]}?)" if close else ""
        raise ConfigError(
            f"unknown setting {shown(name)}{maybe}; settings: {', '.join(setting_names())}"
        )
    return hints[name]


def _check_setting(name: str, value: Any) -> None:
    """What the type cannot say: merges are given in order, never silently reordered."""
    if name == "merge_at" and list(value) != sorted(set(value)):
        suggestion = ",".join(map(str, sorted(set(value)))) or "none"
        raise ConfigError(
            f"merge generations must increase without repeats, got "
            f"{','.join(map(str, value))}; did you mean {suggestion}?"
        )


def _foreign_digits(text: str) -> bool:
    """Whether ``text`` holds a digit of another script (``８``), which Python's int() reads."""
    return any(c.isdigit() and not c.isascii() for c in text)


def _optional(hint: Any) -> tuple[Any, bool]:
    """(the type, whether None is allowed) of ``X``, ``X | None`` or ``Optional[X]``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0], len(args) < len(typing.get_args(hint))
    return hint, False


def _parse(text: str, hint: Any) -> Any:
    inner, nullable = _optional(hint)
    if nullable and text.lower() in _NONE:
        return None
    if typing.get_origin(inner) is tuple:
        if text.lower() in _NONE:
            return ()
        element = typing.get_args(inner)[0]
        return tuple(_parse(part.strip(), element) for part in text.split(","))
    if inner is bool:
        if text.lower() not in _TRUE + _FALSE:
            raise ValueError(text)
        return text.lower() in _TRUE
    if inner is int:
        return parse_int(text)
    if inner is float:
        return parse_float(text)
    return _coerce(text, inner)


def _coerce(value: Any, hint: Any) -> Any:
    inner, nullable = _optional(hint)
    origin = typing.get_origin(inner)
    if value is None and nullable:
        return None
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(value)
        return tuple(_coerce(v, typing.get_args(inner)[0]) for v in value)
    if origin is typing.Literal:
        if value not in typing.get_args(inner):
            raise ValueError(value)
        return value
    if inner is bool:
        if not isinstance(value, bool):
            raise ValueError(value)
        return value
    if inner is int:
        if isinstance(value, (bool, float)):
            raise ValueError(value)
        return parse_int(value) if isinstance(value, str) else int(value)
    if inner is float:
        if isinstance(value, str):
            return parse_float(value)
        if isinstance(value, bool) or not math.isfinite(number := float(value)):
            raise ValueError(value)
        return number
    if inner is str:
        if not isinstance(value, str):
            raise ValueError(value)
        return value
    raise ValueError(value)  # a type this parser does not know: refuse rather than guess


def _describe(hint: Any) -> str:
    """What a setting takes, in words: 'an integer or none', 'integers like 64,32'."""
    inner, nullable = _optional(hint)
    if typing.get_origin(inner) is tuple:
        words = "integers like 64,32 (or none)" if typing.get_args(inner)[0] is int else "a list"
    elif typing.get_origin(inner) is typing.Literal:
        words = "one of " + ", ".join(map(str, typing.get_args(inner)))
    else:
        words = {int: "an integer", float: "a number", bool: "true or false", str: "text"}.get(
            inner, str(inner)
        )
    return f"{words} or none" if nullable else words
