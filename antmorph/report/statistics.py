"""Is model A more robust than model B, and how sure are we?

Per metric, the unit of evidence is the run: each run of a model gives one score (its mean over
the protocol's episodes), and runs differ by seed only. We report

- the difference of the means across runs with a 95 % percentile bootstrap interval (runs
  resampled within each model; scipy.stats.bootstrap, a fixed generator so reports repeat);
- a two-sided Mann–Whitney U test over the per-run scores (scipy.stats.mannwhitneyu: exact for
  small samples without ties), which assumes only that runs are independent draws;
- Cliff's delta, δ = P(a > b) − P(a < b) over all run pairs (= 2U/(n_a n_b) − 1), the effect
  size that matches the test;
- the same test over the per-body means (each body's score averaged over a model's runs): a
  description of these runs across bodies, not of the models, since the bodies of one policy are
  not independent samples. A paired Wilcoxon signed-rank p over the same bodies is given beside it.

With fewer than :data:`MIN_RUNS` runs a side no test is reported: with 2 runs against 2 the
smallest two-sided Mann–Whitney p is 0.33, and a bootstrap of two values is no interval.
With 3 a side the smallest is 0.1; 5 a side (the paper's seeds) can reach 0.008.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from antmorph.text import plural

MIN_RUNS = 3
CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
ALPHA = 0.05


@dataclass(frozen=True)
class Comparison:
    """Model ``a`` against model ``b`` on one metric."""

    metric: str
    a: str
    b: str
    a_values: tuple[float, ...]
    b_values: tuple[float, ...]
    difference: float  # mean(a) − mean(b)
    ci_low: float | None
    ci_high: float | None
    u_statistic: float | None
    p_value: float | None
    cliffs_delta: float | None
    wins: float  # run pairs where a > b (ties count half)
    pairs: int
    enough_runs: bool
    sentence: str

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class BodyComparison:
    """Per-body means of ``a`` against those of ``b`` (these runs, across bodies)."""

    a: str
    b: str
    bodies: int
    higher: int  # bodies where a's mean is higher
    u_statistic: float
    p_value: float
    wilcoxon_p: float | None
    sentence: str

    def to_json(self) -> dict:
        return asdict(self)


def compare(metric: str, a: str, b: str, a_values, b_values, what: str | None = None) -> Comparison:
    """Runs of ``a`` against runs of ``b`` on one metric (values: one per run)."""
    x = np.asarray(a_values, dtype=float)
    y = np.asarray(b_values, dtype=float)
    what = what or metric
    difference = float(x.mean() - y.mean()) if x.size and y.size else float("nan")
    wins = float(sum((xi > yi) + 0.5 * (xi == yi) for xi in x for yi in y))
    pairs = int(x.size * y.size)
    enough = min(x.size, y.size) >= MIN_RUNS
    ci = u = p = delta = None
    if enough:
        result = stats.mannwhitneyu(x, y, alternative="two-sided")
        u, p = float(result.statistic), float(result.pvalue)
        delta = 2.0 * u / pairs - 1.0
        ci = _bootstrap_difference(x, y)
    return Comparison(
        metric,
        a,
        b,
        tuple(x.tolist()),
        tuple(y.tolist()),
        difference,
        None if ci is None else ci[0],
        None if ci is None else ci[1],
        u,
        p,
        delta,
        wins,
        pairs,
        enough,
        _sentence(what, a, b, x, y, difference, wins, pairs, p, delta),
    )


def compare_bodies(a: str, b: str, a_means: dict[str, float], b_means: dict[str, float]):
    """Per-body means (each averaged over a model's runs) on the bodies both have."""
    bodies = sorted(set(a_means) & set(b_means))
    if len(bodies) < MIN_RUNS:
        return None
    x = np.array([a_means[k] for k in bodies])
    y = np.array([b_means[k] for k in bodies])
    result = stats.mannwhitneyu(x, y, alternative="two-sided")
    differences = x - y
    wilcoxon_p = float(stats.wilcoxon(differences).pvalue) if np.any(differences != 0) else None
    higher = int(np.sum(differences > 0))
    p = float(result.pvalue)
    sentence = (
        f"on {higher} of {plural(len(bodies), 'body')} {a}'s mean is higher than {b}'s "
        f"(Mann–Whitney over per-body means p = {_p(p)}; paired Wilcoxon p = "
        f"{'-' if wilcoxon_p is None else _p(wilcoxon_p)}); this describes these runs "
        "across bodies, not the models"
    )
    return BodyComparison(
        a, b, len(bodies), higher, float(result.statistic), p, wilcoxon_p, sentence
    )


def _bootstrap_difference(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    if np.ptp(np.concatenate([x, y])) == 0:  # every value equal: the interval is that point
        d = float(x.mean() - y.mean())
        return d, d
    result = stats.bootstrap(
        (x, y),
        lambda a, b, axis: np.mean(a, axis=axis) - np.mean(b, axis=axis),
        vectorized=True,
        paired=False,
        confidence_level=CONFIDENCE,
        n_resamples=BOOTSTRAP_RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(0),
    )
    interval = result.confidence_interval
    return float(interval.low), float(interval.high)


def _sentence(what, a, b, x, y, difference, wins, pairs, p, delta) -> str:
    if not x.size or not y.size:
        return f"no {what} to compare: {a} has {plural(x.size, 'run')}, {b} has {y.size}"
    if min(x.size, y.size) < MIN_RUNS:
        return (
            f"{a} ({x.size} run{'s' * (x.size != 1)}) vs {b} ({y.size} run"
            f"{'s' * (y.size != 1)}): too few runs to support a claim (a test needs at least "
            f"{MIN_RUNS} a side); the difference of means is {difference:+,.1f}"
        )
    reading = "a difference at the 5% level" if p < ALPHA else "no difference shown at the 5% level"
    floor = 2.0 / math.comb(x.size + y.size, x.size)  # every a above every b, exactly
    if p >= ALPHA and p <= floor * (1 + 1e-9):
        reading += f" (the smallest p that {x.size} vs {y.size} runs can give: more runs needed)"
    return (
        f"{a}'s {what} is higher than {b}'s in {_count(wins)} of {pairs} run pairs "
        f"(Cliff's δ = {delta:+.2f}), two-sided Mann–Whitney p = {_p(p)}: {reading}"
    )


def _count(wins: float) -> str:
    return f"{wins:.0f}" if wins == int(wins) else f"{wins:.1f}"


def _p(p: float) -> str:
    return f"{p:.2g}" if p < 0.01 else f"{p:.3f}"
