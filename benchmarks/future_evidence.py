"""What the future-directions study's outputs support: the readings docs/future.md makes, from
its committed outputs alone (``docs/future/``), with intervals and tests that hold at 5 seeds.

    python benchmarks/future_evidence.py            # writes docs/future/evidence.{json,md}

Reads ``report-{quick,harsh-quick}.json`` (every run's per-body mean scores),
``compare-*.json`` (each pair ``benchmarks/future_directions.py`` compares, with the statistics
of ``antmorph compare``: Welch intervals and exact Mann–Whitney tests for independent models,
paired t intervals and exact signed-rank tests where both sides descend from one run per seed)
and ``floors-*.json`` (``antmorph evaluate --baseline zero,random`` under each protocol).

- **The page's family.** Every comparison the page prints (7 pairs × 3 scores × 2 protocols,
  42 tests), adjusted together: Holm p and Benjamini–Hochberg q (:func:`holm`,
  :func:`benjamini_hochberg`). ``antmorph compare`` adjusts within one call (its 3 scores);
  the page reads more than one call, so its family is the page's.
- **A narrower family, declared after the first run was seen.** The novel score under ``quick``
  for the six comparisons made at one budget (``cma-vs-em`` sets 60-generation branches against
  their 30-generation parents, so it is left out): the question the page is about, but chosen
  with the data in view, so exploratory.
- **Seeds for power.** For each comparison of the narrow family, the seeds a side (pairs, for
  paired designs) a two-sided t test at 0.05 needs to find the observed difference with 80 %
  power, with the observed spread (:func:`seeds_for_power`): what a confirmatory study needs.
- **A body effect.** Per model and protocol, a two-way (run × body) F test and Friedman's test
  of a body effect over the novel bodies' per-run means (scipy): whether the worst-body score
  names a body or the minimum of noise.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import stats

from antmorph.report.statistics import benjamini_hochberg, holm, seeds_for_power

ROOT = Path(__file__).resolve().parent.parent
PROTOCOLS = ("quick", "harsh-quick")
PAIRS = (
    "cma-vs-openes",
    "cma-vs-em",
    "recurrent-vs-em",
    "recurrent-vs-abcd",
    "modulated-vs-em",
    "modulated-vs-abcd",
    "abcd-vs-static",
)
ONE_BUDGET = tuple(p for p in PAIRS if p != "cma-vs-em")
METRICS = ("original", "novel", "worst_novel")


def load(folder: Path) -> tuple[dict, dict, dict]:
    """The reports, the comparisons and the floors, keyed by protocol (and pair)."""
    reports = {p: json.loads((folder / f"report-{p}.json").read_text()) for p in PROTOCOLS}
    compares = {
        (p, pair): json.loads((folder / f"compare-{p}-{pair}.json").read_text())
        for p in PROTOCOLS
        for pair in PAIRS
    }
    floors = {}
    for p in PROTOCOLS:
        path = folder / f"floors-{p}.json"
        if path.exists():
            rows = json.loads(path.read_text())["rows"]
            floors[p] = {r["label"]: {m: r[m]["mean"] for m in METRICS} for r in rows}
    return reports, compares, floors


def tests(compares: dict) -> list[dict]:
    """Every comparison the page prints, with the page-wide Holm p and BH q."""
    out = []
    for (protocol, pair), doc in compares.items():
        for c in doc["comparisons"]:
            out.append(
                {
                    "protocol": protocol,
                    "pair": pair,
                    "metric": c["metric"],
                    "paired": c["paired"],
                    "difference": c["difference"],
                    "ci": [c["ci_low"], c["ci_high"]],
                    "interval_method": c["interval_method"],
                    "test_method": c["test_method"],
                    "p": c["p_value"],
                    "p_holm_in_compare": c["p_holm"],
                    "a": c["a_values"],
                    "b": c["b_values"],
                }
            )
    ps = [t["p"] for t in out]
    for t, h, q in zip(out, holm(ps), benjamini_hochberg(ps), strict=True):
        t["p_holm_page"], t["q_bh_page"] = h, q
    return out


def narrow_family(all_tests: list[dict]) -> list[dict]:
    """The novel score under quick, one budget: adjusted on its own, with the seeds for power."""
    family = [
        t
        for t in all_tests
        if t["protocol"] == "quick" and t["metric"] == "novel" and t["pair"] in ONE_BUDGET
    ]
    ps = [t["p"] for t in family]
    out = []
    for t, h, q in zip(family, holm(ps), benjamini_hochberg(ps), strict=True):
        a, b = np.asarray(t["a"]), np.asarray(t["b"])
        if t["paired"]:
            d = a - b
            seeds = seeds_for_power(float(d.mean()), float(d.std(ddof=1)))
        else:
            seeds = seeds_for_power(
                float(a.mean() - b.mean()), float(a.std(ddof=1)), float(b.std(ddof=1))
            )
        out.append(
            {
                "pair": t["pair"],
                "paired": t["paired"],
                "difference": t["difference"],
                "p": t["p"],
                "p_holm": h,
                "q_bh": q,
                "seeds_for_power": seeds,
            }
        )
    return out


def body_effects(reports: dict) -> list[dict]:
    """Per model and protocol: the hardest bodies and whether bodies differ at all."""
    out = []
    for protocol, report in reports.items():
        novel = [b["name"] for b in report["protocol"]["bodies"] if b["name"] != "standard"]
        for row in report["rows"]:
            m = np.array([[run["per_body"][b] for b in novel] for run in row["runs"]])
            n, k = m.shape
            grand = m.mean()
            ss_body = n * ((m.mean(0) - grand) ** 2).sum()
            ss_run = k * ((m.mean(1) - grand) ** 2).sum()
            ss_error = ((m - grand) ** 2).sum() - ss_body - ss_run
            f = (ss_body / (k - 1)) / (ss_error / ((n - 1) * (k - 1)))
            order = np.argsort(m.mean(0))
            out.append(
                {
                    "protocol": protocol,
                    "model": row["label"],
                    "hardest": [novel[i] for i in order[:3]],
                    "f": float(f),
                    "f_p": float(stats.f.sf(f, k - 1, (n - 1) * (k - 1))),
                    "friedman_p": float(stats.friedmanchisquare(*m.T).pvalue),
                }
            )
    return out


def harsher(reports: dict) -> dict:
    """How many runs score lower on the harsher bodies than on the paper's novel ones."""
    quick, harsh = reports["quick"]["rows"], reports["harsh-quick"]["rows"]
    pairs = [
        (a, b)
        for rq, rh in zip(quick, harsh, strict=True)
        for a, b in zip(rq["runs"], rh["runs"], strict=True)
    ]
    assert all(a["id"] == b["id"] for a, b in pairs)
    return {
        "runs": len(pairs),
        "novel_lower": sum(b["novel"] < a["novel"] for a, b in pairs),
        "worst_lower": sum(b["worst_novel"] < a["worst_novel"] for a, b in pairs),
        "walkers": sum(a["walks"] for a, _ in pairs),
        "best_walked_m": max(a["walked_m_per_1000_steps"] for a, _ in pairs),
    }


def p_text(p: float) -> str:
    return f"{p:.2g}" if p < 0.01 else f"{p:.3f}".rstrip("0").rstrip(".")


def markdown(evidence: dict) -> str:
    lines = [
        "| protocol | comparison | score | difference (95 % CI) | test | p | Holm p (page) "
        "| BH q (page) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in evidence["tests"]:
        test = "signed-rank (paired)" if t["paired"] else "Mann–Whitney"
        lo, hi = t["ci"]
        lines.append(
            f"| {t['protocol']} | {t['pair']} | {t['metric']} | {t['difference']:+.1f} "
            f"({lo:+.1f}, {hi:+.1f}) | {test} | {p_text(t['p'])} | {p_text(t['p_holm_page'])} "
            f"| {p_text(t['q_bh_page'])} |"
        )
    lines += [
        "",
        "| comparison (novel, quick) | difference | p | Holm p | BH q | seeds for 80 % power |",
        "|---|---|---|---|---|---|",
    ]
    for t in evidence["narrow_family"]:
        seeds = t["seeds_for_power"]
        unit = " pairs" if t["paired"] else " a side"
        lines.append(
            f"| {t['pair']} | {t['difference']:+.1f} | {p_text(t['p'])} | {p_text(t['p_holm'])} "
            f"| {p_text(t['q_bh'])} | {'over 1,000' if seeds is None else f'{seeds}{unit}'} |"
        )
    lines += [
        "",
        "| protocol | model | hardest bodies (by mean) | body F p | Friedman p |",
        "|---|---|---|---|---|",
    ]
    for b in evidence["body_effects"]:
        lines.append(
            f"| {b['protocol']} | {b['model']} | {', '.join(b['hardest'])} | {p_text(b['f_p'])} "
            f"| {p_text(b['friedman_p'])} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folder", type=Path, default=ROOT / "docs" / "future")
    args = parser.parse_args()
    reports, compares, floors = load(args.folder)
    all_tests = tests(compares)
    evidence = {
        "tests": all_tests,
        "narrow_family": narrow_family(all_tests),
        "body_effects": body_effects(reports),
        "harsher": harsher(reports),
        "floors": floors,
    }
    (args.folder / "evidence.json").write_text(json.dumps(evidence, indent=1) + "\n")
    (args.folder / "evidence.md").write_text(markdown(evidence))
    page = [t for t in all_tests if t["p_holm_page"] < 0.05]
    print(
        f"RESULT page_tests={len(all_tests)} holm_survivors={len(page)} "
        f"bh_survivors={sum(t['q_bh_page'] < 0.05 for t in all_tests)}"
    )


if __name__ == "__main__":
    main()
