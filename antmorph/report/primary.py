"""Primary comparisons: the few a study declares before it runs, read apart from the rest.

A 5-seed study cannot pass Holm over every comparison a report makes (5 vs 5 runs cannot go
below p = 0.0079; Holm over 18 asks for 0.0028). So a study names its primary comparisons when
it is created (``study create --primary "abcd>static:novel,384rules>abcd:novel"``, stored with
its plan), and its report adjusts those as one family, and the paper's other comparisons as a
second, exploratory one. ``antmorph report --primary …`` declares them for any report.

A side is a preset (``abcd``, ``static``: the rows of its runs that are not branches),
``Nrules``: a merging model's row with N rules at its end (an Evolve & Merge run after its last
merge, or a branch from a merge that left N), or, in a sweep, a grid point as the study names
its model (``abcd-sigma_init=0.05-popsize=64``: the preset's runs with those settings; a point
whose value holds a comma, a list setting's, cannot be named in the comma-separated list).
``A>B`` is the order A − B is taken in and the direction expected; the tests stay two-sided.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from antmorph.errors import ConfigError, option
from antmorph.evolution.settings import setting_names, setting_text
from antmorph.report.scores import METRIC_WORDS, METRICS

_SIDE = r"[A-Za-z0-9][\w.=+-]*"
_ONE = re.compile(rf"\s*({_SIDE})\s*>\s*({_SIDE})\s*:\s*(\w+)\s*")
_RULES = re.compile(r"(\d+)rules")


@dataclass(frozen=True)
class Primary:
    """``a`` against ``b`` on ``metric`` (a − b), declared in advance."""

    a: str
    b: str
    metric: str

    def __str__(self) -> str:
        return f"{self.a}>{self.b}:{self.metric}"

    @property
    def sides(self) -> tuple[str, str]:
        return self.a, self.b

    def to_json(self) -> list[str]:
        return [self.a, self.b, self.metric]


def parse_primaries(text: str) -> tuple[Primary, ...]:
    """``A>B:METRIC[,…]`` as the option takes it; a ValueError that names the bad part."""
    found = []
    for part in text.split(","):
        match = _ONE.fullmatch(part)
        if match is None:
            raise ConfigError(
                f"{option('primary')}: {part.strip()!r} is not A>B:METRIC (e.g. abcd>static:novel, "
                "384rules>abcd:worst_novel)"
            )
        a, b, metric = match.groups()
        if metric not in METRICS:
            raise ConfigError(
                f"{option('primary')}: unknown metric {metric!r}; choose from {', '.join(METRICS)}"
            )
        if a == b:
            raise ConfigError(f"{option('primary')}: {part.strip()!r} compares {a} with itself")
        found.append(Primary(a, b, metric))
    if len(set(found)) != len(found):
        raise ConfigError(f"{option('primary')} names one comparison twice")
    return tuple(found)


def from_json(stored: object) -> tuple[Primary, ...]:
    """A study's stored declaration (``[[a, b, metric], …]``, as :meth:`Primary.to_json` wrote
    it; none: ``None``). It was checked when the study was created, so anything else is a
    damaged record, which names itself rather than failing later as a TypeError."""
    items = [] if stored is None else stored
    if not isinstance(items, list) or not all(
        isinstance(item, list)
        and len(item) == 3
        and all(isinstance(side, str) for side in item)
        and item[2] in METRICS
        for item in items
    ):
        from antmorph.store.errors import DamagedRecordError

        raise DamagedRecordError(
            f"a study's stored primary comparisons are not [a, b, metric] lists: {stored!r}"
        )
    return tuple(Primary(*item) for item in items)


def check_sides(
    primaries: Sequence[Primary],
    models: Sequence[str],
    rule_counts: set[int],
    points: Sequence[str] = (),
):
    """Each side a model of the study, or ``Nrules`` a count its merging models reach; in a
    sweep (``points``: its models at each grid point, as the study names them) a grid point,
    since a model or a rule count is a row per point there."""
    for primary in primaries:
        for side in (primary.a, primary.b):
            if points:
                if side not in points:
                    raise ConfigError(
                        f"{option('primary')}: {side!r} is no grid point of the study: with "
                        f"{option('grid')}, each side is a model at a grid point, one of "
                        f"{', '.join(points[:4])}" + (", …" if len(points) > 4 else "")
                    )
                continue
            rules = _RULES.fullmatch(side)
            if rules is not None and int(rules.group(1)) in rule_counts:
                continue
            if rules is None and side in models:
                continue
            reach = ", ".join(f"{n}rules" for n in sorted(rule_counts, reverse=True))
            raise ConfigError(
                f"{option('primary')}: {side!r} is no model of the study "
                f"(models: {', '.join(models)}" + (f"; rule counts: {reach}" if reach else "") + ")"
            )


def matches(row, side: str) -> bool:
    """Whether a Table 1 row is the side a primary comparison names."""
    rules = _RULES.fullmatch(side)
    config = row.identity.config
    preset, settings = grid_side(side)
    if settings:
        shown = {s.run.preset for s in row.used} or {r.preset for r in row.trained}
        return (
            row.identity.branch is None
            and shown == {preset}
            and all(setting_text(config.get(k)) == v for k, v in settings.items())
        )
    if rules is not None:
        merging = row.identity.branch is not None or bool(config.get("merge_at"))
        width = 5 if config.get("model") in ("hebbian", "modulated", "recurrent") else None
        return merging and width is not None and row.parameters == int(rules.group(1)) * width
    presets = {s.run.preset for s in row.used} or {r.preset for r in row.trained}
    return row.identity.branch is None and presets == {side}


def grid_side(side: str) -> tuple[str, dict[str, str]]:
    """A side as (preset, setting → value as `--set` takes it): ``abcd-sigma_init=0.05`` is
    ``("abcd", {"sigma_init": "0.05"})``, a preset alone ``(side, {})``. A setting starts where
    ``-NAME=`` names one, so presets and values with hyphens in them (``noisy-0.05``, ``1e-3``)
    stay whole."""
    names = "|".join(sorted(map(re.escape, setting_names()), key=len, reverse=True))
    parts = re.split(rf"-(?=(?:{names})=)", side)
    settings = dict(part.split("=", 1) for part in parts[1:])
    return parts[0], settings


def primary_comparisons(rows, primaries: Sequence[Primary], keys) -> tuple[list, list[str]]:
    """The declared comparisons as one family ("primary"), each seed by seed where the runs
    pair; and a line for each that names a row this report does not have."""
    from antmorph.report.pairing import compare_rows
    from antmorph.report.statistics import adjust

    comparisons, missing = [], []
    for primary in primaries:
        sides = [[row for row in rows if row.used and matches(row, side)] for side in primary.sides]
        if not all(sides):
            absent = primary.a if not sides[0] else primary.b
            missing.append(f"primary {primary}: no evaluated row of {absent} in this report")
            continue
        if any(len(found) > 1 for found in sides):
            side, found = next((s, f) for s, f in zip(primary.sides, sides) if len(f) > 1)
            labels = "; ".join(row.label for row in found)
            missing.append(f"primary {primary}: {side} is more than one row ({labels})")
            continue
        (a,), (b,) = sides
        comparisons.append(
            compare_rows(a, b, primary.metric, keys, what=METRIC_WORDS[primary.metric])
        )
    return adjust(comparisons, "primary"), missing
