"""`antmorph compare` as a library call: is model A more robust than model B, and how sure are
we? ``build_comparison(store, refs, protocol)`` finds the models (a row label of the report, a
model id, a preset with runs of one model, or one run), and compares every pair on every metric
(seed by seed where their runs share a lineage, :mod:`antmorph.report.pairing`; Welch's and the
Hodges–Lehmann intervals, exact rank tests, Cliff's delta, the per-body test; every comparison
of one call is one family, Holm- and BH-adjusted: :mod:`antmorph.report.statistics`). The
command prints what it returns.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING

from antmorph.errors import ConfigError
from antmorph.evolution.presets import PRESETS
from antmorph.report.build import METRIC_WORDS, body_means
from antmorph.report.pairing import LineageKeys, compare_rows
from antmorph.report.scores import METRICS, WALKS_M, build_rows
from antmorph.report.statistics import adjust, compare_bodies, compare_walkers
from antmorph.report.tables import rows_json
from antmorph.store import UnknownRunError
from antmorph.text import command, plural, run_ref, shown

if TYPE_CHECKING:
    from antmorph.evolution.evaluation import EvaluationProtocol


@dataclass(frozen=True)
class Comparison:
    """The models compared (report rows), every pair's metric comparisons and per-body test."""

    protocol: EvaluationProtocol
    rows: list
    comparisons: list
    per_body: list
    walkers: list  # WalkerComparison per pair of models


def build_comparison(store, refs, protocol, *, include_unfinished: bool = False) -> Comparison:
    """Compare the models ``refs`` name (at least two) under ``protocol``; ValueError with one
    line that says what to compare instead when a name matches nothing or a model has no run
    that counts."""
    if len(refs) < 2:
        raise ConfigError("compare needs at least two models, runs or presets")
    with store.reading():
        everything = [s.run for s in store.list_runs()]
        if not everything:
            raise ConfigError(
                f"{store.location} has no runs yet: nothing to compare; start one "
                f"with `{command('run', '--preset', 'demo')}`"
            )
        every_row = build_rows(store, everything, protocol, include_unfinished=include_unfinished)
        rows = [find_model(store, ref, every_row, protocol, include_unfinished) for ref in refs]
        for ref, row in zip(refs, rows):
            if not row.used:  # a comparison of nothing: say why, and what could be compared
                raise ConfigError(_no_runs_under(ref, row, every_row, protocol))
        keys = LineageKeys(store)
        comparisons, bodies, walkers = [], [], []
        for a, b in combinations(rows, 2):
            for metric in METRICS:
                comparisons.append(compare_rows(a, b, metric, keys, what=METRIC_WORDS[metric]))
            bodies.append(compare_bodies(a.label, b.label, body_means(a), body_means(b)))
            walkers.append(
                compare_walkers(
                    a.label, b.label, a.walkers, len(a.used), b.walkers, len(b.used), WALKS_M
                )
            )
    return Comparison(protocol, rows, adjust(comparisons, "compare"), bodies, walkers)


def comparison_json(found: Comparison) -> dict:
    """What `antmorph compare --json` prints."""
    return {
        "protocol": {"name": found.protocol.name, **found.protocol.definition},
        "models": rows_json(found.rows),
        "comparisons": [c.to_json() for c in found.comparisons],
        "per_body": [b.to_json() for b in found.per_body if b is not None],
        "walkers": [w.to_json() for w in found.walkers],
    }


def find_model(store, ref: str, rows, protocol, include_unfinished: bool):
    """A model row from a row label, a model id prefix, a preset or a run (``rows``: every
    model of the database, built once for all the arguments)."""
    for row in rows:
        if ref in (row.label, row.identity.label) or (
            len(ref) >= 6 and row.identity.key.startswith(ref)
        ):
            return row
    of_preset = [row for row in rows if _preset_of(row) == ref]
    if len(of_preset) == 1:
        return of_preset[0]
    if len(of_preset) > 1:
        labels = "; ".join(row.label for row in of_preset)
        raise ConfigError(
            f"preset {ref!r} has runs of {len(of_preset)} different models ({labels}): "
            "name one of them"
        )
    try:
        run = store.get_run(run_ref(ref))
    except UnknownRunError as error:
        if ref in PRESETS:
            raise ConfigError(
                f"preset {ref} has no runs in {store.location}; {_candidates(rows, protocol)}"
            ) from None
        raise UnknownRunError(
            f"{error} (nor a model or preset of that name); {_candidates(rows, protocol)}"
        ) from None
    return build_rows(store, [run], protocol, include_unfinished=include_unfinished)[0]


def _no_runs_under(ref: str, row, rows, protocol) -> str:
    """A model with no run that counts under the protocol, why, and the models that have."""
    reasons = "; ".join(f"{s.run.name}: {r}" for s, r in row.left_out[:3])
    reasons += "; …" if len(row.left_out) > 3 else ""
    return (
        f"{shown(ref)} is model {row.identity.short} ({row.label}), with 0 runs that count under "
        f"protocol {protocol.name} ({reasons or 'no runs'}); {_candidates(rows, protocol)}"
    )


def _candidates(rows, protocol, limit: int = 8) -> str:
    """The models one could compare instead: id (as `compare` takes it), label, runs."""
    counted = [row for row in rows if row.used]
    if not counted:
        return (
            f"no model has runs evaluated under protocol {protocol.name} yet "
            f"(`{command('evaluate', 'RUN', '--protocol', protocol.name)}`)"
        )
    listed = ", ".join(
        f"{row.identity.short} ({row.label}, {plural(len(row.used), 'run')})"
        for row in counted[:limit]
    )
    more = f" and {len(counted) - limit} more" if len(counted) > limit else ""
    return f"models with runs under protocol {protocol.name}: {listed}{more}"


def _preset_of(row) -> str | None:
    members = row.trained or [s.run for s in row.used] or [s.run for s, _ in row.left_out]
    presets = {run.preset for run in members}
    return presets.pop() if len(presets) == 1 and row.identity.branch is None else None
