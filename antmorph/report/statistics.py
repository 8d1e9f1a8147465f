"""Is model A more robust than model B, and how sure are we?

Per metric, the unit of evidence is the run: each run of a model gives one score (its mean over
the protocol's episodes), and runs differ by seed only. The intervals and tests are chosen to
hold at the few seeds a study can afford (3 to 10 a side), where a percentile bootstrap covers
its 95 % only 89–90 % of the time:

- **independent models**: the difference of means with **Welch's** 95 % interval (no equal
  variances assumed); the location shift as the **Hodges–Lehmann** estimate (the median of all
  run-pair differences) with the interval from inverting the exact Mann–Whitney test, at the
  confidence the sample sizes can reach (96.8 % at 5 vs 5; 90 % is the most 3 vs 3 can give);
  a two-sided exact **Mann–Whitney U** test; Cliff's delta, δ = P(a > b) − P(a < b) over all
  run pairs (= 2U/(n_a n_b) − 1), the effect size that matches the test;
- **paired models** (runs that share their lineage seed by seed: a branch and its parent model,
  CMA-ES and OpenES branches of one parent, models whose runs share the same seed's first
  generations; :mod:`antmorph.report.pairing`): the per-seed differences, with the **paired t**
  interval of their mean, the Hodges–Lehmann estimate of their centre (the median of the Walsh
  averages) with the exact signed-rank interval, the exact **Wilcoxon signed-rank** test and the
  exact **sign test**. Treating such runs as independent wastes the pairing (their scores
  correlate across seeds) and misstates the evidence;
- **a family of comparisons** (every comparison one report or `compare` makes, or a study's
  declared primary ones) gets **Holm**-adjusted p-values (the family-wise error) and
  **Benjamini–Hochberg** q-values (the false discovery rate) beside the raw p (:func:`adjust`);
- the same test over the per-body means (each body's score averaged over a model's runs): a
  description of these runs across bodies, not of the models, since the bodies of one policy are
  not independent samples. A paired Wilcoxon signed-rank p over the same bodies is given beside it.

With fewer than :data:`MIN_RUNS` runs a side no test is reported: with 2 runs against 2 the
smallest two-sided Mann–Whitney p is 0.33. With 3 a side the smallest is 0.1; 5 a side (the
paper's seeds) can reach 0.008, and 5 pairs 0.0625 (signed-rank): Holm over a family of 18 asks
for 0.0028, so a 5-seed study's conclusions rest on its few primary comparisons.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy import stats

from antmorph.text import plural

MIN_RUNS = 3
CONFIDENCE = 0.95
ALPHA = 0.05


@dataclass(frozen=True)
class Interval:
    """An estimate with its interval, the method that made it and the confidence it holds (the
    exact rank intervals reach only the levels their sample sizes allow)."""

    method: str
    estimate: float
    low: float | None
    high: float | None
    confidence: float | None


@dataclass(frozen=True)
class Comparison:
    """Model ``a`` against model ``b`` on one metric.

    ``difference``/``ci_low``/``ci_high``: the mean difference with its 95 % interval
    (``interval_method``: Welch's, or the paired t where ``paired``); ``shift``: the
    Hodges–Lehmann estimate and its exact interval; ``p_value``: the raw two-sided p of
    ``test_method``; ``p_holm``/``q_bh``: adjusted within ``family`` (:func:`adjust`), ``None``
    until a family is declared."""

    metric: str
    a: str
    b: str
    a_values: tuple[float, ...]
    b_values: tuple[float, ...]
    difference: float  # mean(a) − mean(b), or the mean of the per-seed differences when paired
    ci_low: float | None
    ci_high: float | None
    u_statistic: float | None  # Mann–Whitney U, or the signed-rank statistic when paired
    p_value: float | None
    cliffs_delta: float | None
    wins: float  # run pairs (or seeds, when paired) where a > b (ties count half)
    pairs: int
    enough_runs: bool
    sentence: str
    paired: bool = False
    pairing: str | None = None  # why the runs are compared seed by seed
    interval_method: str | None = None
    test_method: str | None = None
    shift: Interval | None = None
    sign_test_p: float | None = None
    family: str | None = None
    family_size: int | None = None
    p_holm: float | None = None
    q_bh: float | None = None

    def to_json(self) -> dict:
        return asdict(self)

    def to_row(self) -> dict:
        """One flat row (a DataFrame's): the shift's fields as ``shift_estimate``, … ."""
        row = self.to_json()
        shift = row.pop("shift") or {}
        for part in ("estimate", "low", "high", "confidence", "method"):
            row[f"shift_{part}"] = shift.get(part)
        return row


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
    ci = u = p = delta = shift = None
    if enough:
        result = stats.mannwhitneyu(x, y, alternative="two-sided")
        u, p = float(result.statistic), float(result.pvalue)
        delta = 2.0 * u / pairs - 1.0
        welch = welch_interval(x, y)
        ci = welch.low, welch.high
        shift = hodges_lehmann(x, y)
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
        interval_method=WELCH if enough else None,
        test_method=MANN_WHITNEY if enough else None,
        shift=shift,
    )


def compare_paired(
    metric: str, a: str, b: str, a_values, b_values, pairing: str, what: str | None = None
) -> Comparison:
    """Runs of ``a`` against runs of ``b`` matched one to one (``a_values[i]`` and
    ``b_values[i]`` share a lineage: the same seed's runs), ``pairing`` saying why."""
    x = np.asarray(a_values, dtype=float)
    y = np.asarray(b_values, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired values need equal lengths, got {x.size} and {y.size}")
    what = what or metric
    d = x - y
    difference = float(d.mean()) if d.size else float("nan")
    wins = float(np.sum(d > 0) + 0.5 * np.sum(d == 0))
    enough = d.size >= MIN_RUNS
    ci = statistic = p = delta = shift = sign_p = None
    if enough:
        t = paired_t_interval(d)
        ci = t.low, t.high
        shift = walsh_hodges_lehmann(d)
        statistic, p = signed_rank_test(d)
        sign_p = sign_test(d)
        delta = float((np.sum(d > 0) - np.sum(d < 0)) / d.size)
    sentence = _paired_sentence(what, a, b, d, difference, wins, p, pairing)
    return Comparison(
        metric,
        a,
        b,
        tuple(x.tolist()),
        tuple(y.tolist()),
        difference,
        None if ci is None else ci[0],
        None if ci is None else ci[1],
        statistic,
        p,
        delta,
        wins,
        int(d.size),
        enough,
        sentence,
        paired=True,
        pairing=pairing,
        interval_method=PAIRED_T if enough else None,
        test_method=SIGNED_RANK if enough else None,
        shift=shift,
        sign_test_p=sign_p,
    )


WELCH = "Welch t interval of the difference of means"
PAIRED_T = "paired t interval of the mean per-seed difference"
MANN_WHITNEY = "two-sided exact Mann–Whitney U test"
SIGNED_RANK = "two-sided exact Wilcoxon signed-rank test over per-seed differences"
HL_TWO_SAMPLE = "Hodges–Lehmann shift, interval by inverting the exact Mann–Whitney test"
HL_PAIRED = "Hodges–Lehmann centre of per-seed differences, exact signed-rank interval"


def welch_interval(x, y, confidence: float = CONFIDENCE) -> Interval:
    """The difference of means with Welch's interval (scipy.stats.ttest_ind, unequal
    variances); two constant samples give the point itself."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    estimate = float(x.mean() - y.mean())
    if np.ptp(x) == 0 and np.ptp(y) == 0:
        return Interval(WELCH, estimate, estimate, estimate, confidence)
    interval = stats.ttest_ind(x, y, equal_var=False).confidence_interval(confidence)
    return Interval(WELCH, estimate, float(interval.low), float(interval.high), confidence)


def paired_t_interval(d, confidence: float = CONFIDENCE) -> Interval:
    """The mean of per-seed differences with the t interval (scipy.stats.ttest_1samp)."""
    d = np.asarray(d, dtype=float)
    estimate = float(d.mean())
    if np.ptp(d) == 0:
        return Interval(PAIRED_T, estimate, estimate, estimate, confidence)
    interval = stats.ttest_1samp(d, 0.0).confidence_interval(confidence)
    return Interval(PAIRED_T, estimate, float(interval.low), float(interval.high), confidence)


def mann_whitney_null(m: int, n: int) -> np.ndarray:
    """P(U = u) for u = 0 … m·n under the null, exactly: the number of arrangements of m and n
    values with U = u is the coefficient of q^u in the Gaussian binomial [m+n choose m]_q,
    counted by the recursion f(m, n) = q^n f(m−1, n) + f(m, n−1)."""
    table: list[list[np.ndarray]] = [[np.ones(1)] * (n + 1) for _ in range(m + 1)]  # i or j 0
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            counts = np.zeros(i * j + 1)
            shifted = table[i - 1][j]
            counts[j : j + shifted.size] += shifted
            counts[: table[i][j - 1].size] += table[i][j - 1]
            table[i][j] = counts
    counts = table[m][n]
    return counts / counts.sum()


def signed_rank_null(n: int) -> np.ndarray:
    """P(T+ = t) for t = 0 … n(n+1)/2 under the null, exactly (each rank's sign a fair coin)."""
    counts = np.ones(1)
    for rank in range(1, n + 1):
        grown = np.zeros(counts.size + rank)
        grown[: counts.size] += counts
        grown[rank:] += counts
        counts = grown
    return counts / counts.sum()


def _rank_interval(values: np.ndarray, null: np.ndarray, confidence: float, method: str):
    """The order-statistic interval [v_(k), v_(N+1−k)] of ``values`` (sorted differences or
    Walsh averages) with the largest k whose null tail P(S ≤ k−1) is at most (1 − confidence)/2;
    where no k reaches it (too few runs), the widest, [min, max], at the confidence it holds."""
    values = np.sort(values)
    estimate = float(np.median(values))
    tails = np.cumsum(null)  # tails[s] = P(S <= s)
    k = int(np.searchsorted(tails, (1.0 - confidence) / 2.0 + 1e-12, side="right"))
    k = max(k, 1)  # the widest interval when no k reaches the confidence
    if k > values.size // 2:
        k = values.size // 2
    achieved = float(1.0 - 2.0 * tails[k - 1]) if k >= 1 else 0.0
    return Interval(method, estimate, float(values[k - 1]), float(values[-k]), achieved)


def hodges_lehmann(x, y, confidence: float = CONFIDENCE) -> Interval:
    """The Hodges–Lehmann shift of ``x`` over ``y`` (the median of the m·n differences) and the
    interval from inverting the exact Mann–Whitney test (Hollander & Wolfe, §4.3): it holds for
    a shift of any continuous distribution, at the confidence the sizes can reach."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    differences = (x[:, None] - y[None, :]).ravel()
    return _rank_interval(differences, mann_whitney_null(x.size, y.size), confidence, HL_TWO_SAMPLE)


def walsh_hodges_lehmann(d, confidence: float = CONFIDENCE) -> Interval:
    """The Hodges–Lehmann centre of per-seed differences (the median of the Walsh averages
    (d_i + d_j)/2, i ≤ j) and the exact signed-rank interval (Hollander & Wolfe, §3.3)."""
    d = np.asarray(d, dtype=float)
    i, j = np.triu_indices(d.size)
    walsh = (d[i] + d[j]) / 2.0
    return _rank_interval(walsh, signed_rank_null(d.size), confidence, HL_PAIRED)


def signed_rank_test(d) -> tuple[float | None, float | None]:
    """(statistic, two-sided p) of the exact Wilcoxon signed-rank test (scipy.stats.wilcoxon;
    zero differences dropped, as Wilcoxon's test does); ``(None, 1.0)`` when every difference
    is zero."""
    d = np.asarray(d, dtype=float)
    if not np.any(d != 0):
        return None, 1.0
    method = "exact" if len(set(np.abs(d[d != 0]).tolist())) == int(np.sum(d != 0)) else "auto"
    result = stats.wilcoxon(d, zero_method="wilcox", method=method)
    return float(result.statistic), float(result.pvalue)


def sign_test(d) -> float:
    """The two-sided exact sign test over nonzero per-seed differences (scipy.stats.binomtest)."""
    d = np.asarray(d, dtype=float)
    nonzero = int(np.sum(d != 0))
    if nonzero == 0:
        return 1.0
    return float(stats.binomtest(int(np.sum(d > 0)), nonzero, 0.5).pvalue)


POWER = 0.8
MAX_SEEDS = 1000


def t_test_power(effect: float, sd_a: float, sd_b: float | None, n: int, alpha: float) -> float:
    """The power of the two-sided t test at ``n`` seeds a side (``sd_b`` None: paired, ``sd_a``
    the spread of the per-seed differences) against a true difference ``effect``: the noncentral
    t's mass beyond the critical values (Welch–Satterthwaite degrees of freedom unpaired)."""
    df: float
    if sd_b is None:
        scale, df = sd_a / math.sqrt(n), n - 1
    else:
        va, vb = sd_a**2 / n, sd_b**2 / n
        scale = math.sqrt(va + vb)
        df = (va + vb) ** 2 / (va**2 / (n - 1) + vb**2 / (n - 1)) if va + vb > 0 else n - 1
    if scale == 0:
        return 1.0 if effect != 0 else alpha
    critical = stats.t.ppf(1 - alpha / 2, df)
    shift = abs(effect) / scale
    return float(stats.nct.sf(critical, df, shift) + stats.nct.cdf(-critical, df, shift))


def seeds_for_power(
    effect: float, sd_a: float, sd_b: float | None = None, *, alpha: float = ALPHA,
    power: float = POWER,
) -> int | None:  # fmt: skip
    """The fewest seeds a side (pairs, when ``sd_b`` is None) for which the two-sided t test at
    level ``alpha`` finds a true difference ``effect`` with probability ``power``; ``None``
    beyond :data:`MAX_SEEDS` (no effect, or one lost in the spread). The rank tests the report
    uses have about 95 % of the t test's efficiency on normal data, and more on heavy tails."""
    if effect == 0 or not math.isfinite(effect):
        return None
    for n in range(MIN_RUNS - 1 if sd_b is None else 2, MAX_SEEDS + 1):
        if n >= 2 and t_test_power(effect, sd_a, sd_b, n, alpha) >= power:
            return max(n, MIN_RUNS)
    return None


def holm(p_values) -> list[float]:
    """Holm's step-down adjustment (family-wise error): sorted ascending, the i-th smallest p
    (from 0) becomes max over j ≤ i of min(1, (m − j) p_(j)). (scipy has no Holm; it has BH.)"""
    p = np.asarray(p_values, dtype=float)
    m = p.size
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(m)
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[index]))
        adjusted[index] = running
    return adjusted.tolist()


def benjamini_hochberg(p_values) -> list[float]:
    """Benjamini–Hochberg q-values (false discovery rate), scipy.stats.false_discovery_control."""
    p = np.asarray(p_values, dtype=float)
    return stats.false_discovery_control(p, method="bh").tolist() if p.size else []


def adjust(comparisons, family: str) -> list[Comparison]:
    """The comparisons as one declared family: each with its Holm-adjusted p and BH q-value over
    the family's tests (those without a test stay unadjusted), and its sentence saying so."""
    tested = [i for i, c in enumerate(comparisons) if c.p_value is not None]
    p = [comparisons[i].p_value for i in tested]
    holms, qs = holm(p), benjamini_hochberg(p)
    adjusted = list(comparisons)
    for i, p_holm, q in zip(tested, holms, qs):
        c = comparisons[i]
        sentence = (
            f"{c.sentence}; adjusted over the {family} family of {len(tested)}: Holm p = "
            f"{_p(p_holm)}, BH q = {_p(q)}"
            + (" (holds at 5 % family-wise)" if p_holm < ALPHA else "")
        )
        adjusted[i] = replace(
            c, family=family, family_size=len(tested), p_holm=p_holm, q_bh=q, sentence=sentence
        )
    return adjusted


@dataclass(frozen=True)
class WalkerComparison:
    """How many runs of ``a`` and of ``b`` walk, with Fisher's exact test of the two shares:
    a bimodal row (walkers and standers) is read by its count, which its mean hides."""

    a: str
    b: str
    a_walkers: int
    a_runs: int
    b_walkers: int
    b_runs: int
    p_value: float
    sentence: str

    def to_json(self) -> dict:
        return asdict(self)


def compare_walkers(
    a: str, b: str, a_walkers: int, a_runs: int, b_walkers: int, b_runs: int, threshold: float
) -> WalkerComparison:
    """Fisher's exact two-sided test on the 2×2 table walkers/others × a/b
    (scipy.stats.fisher_exact); ``threshold``: the walking rule's metres per 1,000 steps."""
    table = [[a_walkers, a_runs - a_walkers], [b_walkers, b_runs - b_walkers]]
    p = float(stats.fisher_exact(table).pvalue) if a_runs and b_runs else 1.0
    sentence = (
        f"{a_walkers} of {plural(a_runs, 'run')} of {a} and {b_walkers} of {b_runs} of {b} walk "
        f"(at least {threshold:g} m per 1,000 steps on the standard body); Fisher's exact "
        f"p = {_p(p)}"
    )
    return WalkerComparison(a, b, a_walkers, a_runs, b_walkers, b_runs, p, sentence)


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


def _paired_sentence(what, a, b, d, difference, wins, p, pairing) -> str:
    if d.size < MIN_RUNS:
        return (
            f"{a} vs {b}, {plural(d.size, 'seed')} paired ({pairing}): too few to support a "
            f"claim (a test needs at least {MIN_RUNS}); the mean difference is {difference:+,.1f}"
        )
    reading = "a difference at the 5% level" if p < ALPHA else "no difference shown at the 5% level"
    floor = 2.0 / 2**d.size  # every seed's difference of one sign, exactly
    if p >= ALPHA and p <= floor * (1 + 1e-9):
        reading += f" (the smallest p that {d.size} pairs can give: more seeds needed)"
    return (
        f"{a}'s {what} is higher than {b}'s on {_count(wins)} of {d.size} seeds, paired "
        f"({pairing}); exact Wilcoxon signed-rank p = {_p(p)}: {reading}"
    )


def _count(wins: float) -> str:
    return f"{wins:.0f}" if wins == int(wins) else f"{wins:.1f}"


def _p(p: float) -> str:
    return f"{p:.2g}" if p < 0.01 else f"{p:.3f}"
