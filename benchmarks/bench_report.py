"""What the report's statistics cost (issue 32): `antmorph report` and `compare` of a database of
the paper's comparison shape (αABCD, a merging model with a branch from each of its merges, and
the static network, SEEDS seeds each, evaluated), timed with this release's statistics (Welch
and Hodges–Lehmann intervals, exact rank tests, pairing by lineage, Holm and BH) and with the
0.6.0 method in their place (a 95 % percentile bootstrap of 9,999 resamples per comparison,
unpaired Mann–Whitney), interleaved in this process.

    python benchmarks/bench_report.py [--seeds 5] [--repeats 5]

Prints the median time of each and ``RESULT report_new_over_old=…`` (their ratio; issue 32 asks
for at most 2).
"""

from __future__ import annotations

import argparse
import json
import statistics as stats_module
import tempfile
import time
from pathlib import Path

import numpy as np
from click.testing import CliRunner
from scipy import stats

from antmorph.cli.main import main as cli
from antmorph.report import statistics

RUN = ["--generations", "3", "--popsize", "4", "--episode-steps", "30", "--set", "n_rules=16"]
RUN += ["--set", "hidden=4,4", "--executor", "serial", "--quiet"]
EVALUATION = ["--protocol", "bench", "--morphologies", "standard,FL-0.35,BR-0.36", "--episodes"]
EVALUATION += ["1", "--episode-steps", "20", "--executor", "serial", "--quiet"]


def invoke(*args: object) -> str:
    result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    if result.exit_code != 0:
        raise SystemExit(f"antmorph {' '.join(map(str, args))} failed: {result.stderr}")
    return result.stdout


def build(db: Path, seeds: int) -> None:
    names = []
    for seed in range(seeds):
        for preset, merges in (("demo", "1,2"), ("abcd", "none"), ("small-static", "none")):
            name = f"{preset}-{seed}"
            # αABCD keeps one rule per connection (the paper's comparisons need it plain)
            options = RUN if preset == "demo" else RUN[:6] + RUN[8:]
            invoke("run", "--preset", preset, *options, "--merge-at", merges, "--seed", seed,
                   "--name", name, "--db", db)  # fmt: skip
            names.append(name)
    for event in range(1, 2 * seeds + 1, 2):  # each demo run's first merge
        invoke("branch", "--from-merge", event, "--executor", "serial", "--quiet", "--db", db)
    for run in range(1, 4 * seeds + 1):
        invoke("evaluate", run, *EVALUATION, "--db", db)


def old_compare(metric, a, b, a_values, b_values, what=None):
    """0.6.0's comparison: unpaired, with a percentile bootstrap interval."""
    x, y = np.asarray(a_values, dtype=float), np.asarray(b_values, dtype=float)
    result = stats.mannwhitneyu(x, y, alternative="two-sided")
    if np.ptp(np.concatenate([x, y])) > 0:
        stats.bootstrap(
            (x, y),
            lambda p, q, axis: np.mean(p, axis=axis) - np.mean(q, axis=axis),
            vectorized=True,
            n_resamples=9999,
            method="percentile",
            rng=np.random.default_rng(0),
        )
    return statistics.Comparison(
        metric, a, b, tuple(x), tuple(y), float(x.mean() - y.mean()), None, None,
        float(result.statistic), float(result.pvalue), None, 0.0, x.size * y.size, True, "",
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    new_compare, new_paired = statistics.compare, statistics.compare_paired
    with tempfile.TemporaryDirectory() as scratch:
        db = Path(scratch) / "bench.db"
        build(db, args.seeds)
        lines = invoke("report", "--protocol", "bench", "--db", db).splitlines()
        compared = len(
            json.loads(invoke("report", "--protocol", "bench", "--json", "--db", db))["comparisons"]
        )
        times: dict[str, list[float]] = {"new": [], "old": []}
        for repeat in range(args.repeats + 1):  # the first round warms the imports
            for way in ("new", "old") if repeat % 2 else ("old", "new"):
                if way == "old":
                    statistics.compare = old_compare
                    statistics.compare_paired = lambda m, a, b, x, y, _why, what=None: old_compare(
                        m, a, b, x, y
                    )
                else:
                    statistics.compare, statistics.compare_paired = new_compare, new_paired
                began = time.perf_counter()
                invoke("report", "--protocol", "bench", "--json", "--db", db)
                elapsed = time.perf_counter() - began
                if repeat:
                    times[way].append(elapsed)
        statistics.compare, statistics.compare_paired = new_compare, new_paired
    new, old = (stats_module.median(times[w]) for w in ("new", "old"))
    print(
        f"report of {4 * args.seeds} runs ({len(lines)} lines, {compared} paper comparisons): "
        f"new {new:.3f} s, old {old:.3f} s"
    )
    print(f"RESULT report_new_over_old={new / old:.3f}")


if __name__ == "__main__":
    main()
