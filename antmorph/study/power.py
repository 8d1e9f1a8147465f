"""How many seeds a study needs: power from a pilot.

A finished pilot (a smaller study, or any database of evaluated runs) gives each model's
between-seed spread. For each of the report's comparisons (the paper's family: every reduced rule
set against αABCD, αABCD against the static network; :func:`antmorph.report.build.
paper_comparisons`), :func:`power_from_pilot` gives the seeds a side (pairs, where the runs pair
by seed) for 80 % power of the two-sided t test at the observed difference and at a stated
smallest difference of interest, at the family's strictest level: α / m, Holm's first step
(Bonferroni), so that the comparison survives the adjustment the report applies. ``study plan
NAME --pilot DB`` prints it with the core-hours those seeds cost at NAME's scale.

What it assumes: the pilot's spread holds at the new scale (a longer budget usually changes it;
rerun the plan on a pilot of the new scale when there is one), and the t test's power stands for
the exact rank tests' (about 95 % of its efficiency on normal data).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from antmorph.errors import ConfigError, option
from antmorph.report.build import build_report
from antmorph.report.statistics import ALPHA, POWER, seeds_for_power


@dataclass(frozen=True)
class PowerRow:
    """One comparison of the pilot and the seeds it would need."""

    a: str
    b: str
    metric: str
    paired: bool
    pilot_seeds: int
    difference: float  # observed: the mean (per-seed) difference
    spread_a: float  # sd of a's runs, or of the per-seed differences when paired
    spread_b: float | None  # sd of b's runs; None when paired
    alpha: float  # the level each comparison is tested at: ALPHA / family size
    seeds_observed: int | None  # for POWER at the observed difference (None: beyond reach)
    seeds_smallest: int | None  # for POWER at the smallest difference of interest, if given

    def to_json(self) -> dict:
        return asdict(self)


def power_from_pilot(
    store, protocol, *, smallest: float | None = None, power: float = POWER, primary=()
) -> list[PowerRow]:
    """Every paper comparison of the pilot's evaluated runs under ``protocol`` (a name or an
    EvaluationProtocol) with the seeds it needs, or only the declared ``primary`` ones
    (:mod:`antmorph.report.primary`; the level then 0.05 over their number); ValueError when
    the pilot has no such comparison with 3 runs a side to read a spread from."""
    with store.reading():
        report = build_report(store, [s.run for s in store.list_runs()], protocol, primary=primary)
    chosen = report.primary if primary else report.comparisons
    tested = [c for c in chosen if c.enough_runs]
    if not tested:
        raise ConfigError(
            f"the pilot {store.location} has no comparison with 3 evaluated runs a side under "
            f"protocol {report.protocol.name}: nothing to read a spread from"
        )
    alpha = ALPHA / len(tested)
    rows = []
    for c in tested:
        a, b = np.array(c.a_values), np.array(c.b_values)
        if c.paired:
            spread_a, spread_b = float(np.std(a - b, ddof=1)), None
        else:
            spread_a, spread_b = float(np.std(a, ddof=1)), float(np.std(b, ddof=1))
        at = {"alpha": alpha, "power": power}
        rows.append(
            PowerRow(
                c.a,
                c.b,
                c.metric,
                c.paired,
                c.pairs if c.paired else min(a.size, b.size),
                c.difference,
                spread_a,
                spread_b,
                alpha,
                seeds_for_power(c.difference, spread_a, spread_b, **at),
                None if smallest is None else seeds_for_power(smallest, spread_a, spread_b, **at),
            )
        )
    return rows


def seeds_needed(rows: list[PowerRow]) -> PowerRow:
    """The comparison that needs the most seeds for its power (``study create --seeds auto``);
    ValueError when none reaches it within the seeds a study may have."""
    reachable = [(row.seeds_observed, row) for row in rows if row.seeds_observed is not None]
    if not reachable:
        raise ConfigError(
            f"{option('seeds')} auto: no comparison of the pilot reaches 80% power within 1,000 "
            f"seeds (its differences are lost in their spread); give {option('seeds')}"
        )
    return max(reachable, key=lambda pair: pair[0])[1]
