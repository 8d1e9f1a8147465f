"""What the medium study's data support, with intervals and tests that hold at 5 seeds: the
evidence docs/medium.md reads, from the study's committed outputs (its database is lost).

    python benchmarks/medium_evidence.py --floors-db /tmp/medium-floors.db

Reads ``docs/medium/report.json`` (every run's seed and per-body mean scores under ``quick``)
and ``docs/medium/walking.json`` (each run's metres per 1,000-step episode on the standard body),
and the floors: with ``--floors-db``, a database where `antmorph evaluate --baseline zero,random
--protocol quick` scored them (their `report --json` is then kept as ``floors.json``), else the
``floors.json`` kept before. Writes ``evidence.json`` (every comparison: methods, estimates,
intervals, raw / Holm / BH p, pairing) and ``evidence.md`` (the tables the page uses) into
``--out``. Every statistic comes from :mod:`antmorph.report.statistics`; what it has no
function for (Kruskal–Wallis, Friedman, the two-way body F, Pearson r) comes from scipy.

- **One declared family.** Every score comparison the page reads: each reduced rule set (6,144
  … 384 rules, and 500 rules from the start) against αABCD and αABCD against the static network
  on the original, novel and worst-novel-body scores (the paper's, 21), and the page's other
  orderings on the original and novel scores (small and noisy static against static, αABCD
  against αABC: 8). Holm p and BH q over the family (:func:`adjust`); the same adjustment over
  the paper's 18 alone (the table the page had) is kept as a sensitivity.
- **Paired where the design pairs.** A branch continues its seed's Evolve & Merge run, and
  that run stores the same generations as its seed's αABCD run up to the first merge: the five
  merged sets are compared with αABCD seed by seed (:func:`compare_paired`). All 15 of those
  tests reuse one αABCD sample. The unpaired versions are kept beside, outside the family, to
  show what the pairing changes. Independent models (static, αABC, 500 rules) stay unpaired.
- **Walkers.** Runs that cover at least ``WALKS_M`` m per 1,000 steps on the standard body, per
  model, with Fisher's exact test of the shares (:func:`compare_walkers`), a family of its own;
  the rule was set after this study was seen, so the counts are given at other thresholds too.
- **The worst body under quick.** A two-way (run × body) F test of a body effect per row over
  the 30 novel bodies' per-run means, and each run's (worst − mean) / sd across its 30 bodies
  against the minimum of 30 draws of pure noise.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from medium_study import PAPER  # the paper's Table 1, keyed as walking.json keys the rows
from scipy import integrate, stats

from antmorph.report.scores import WALKS_M
from antmorph.report.statistics import (
    ALPHA,
    adjust,
    benjamini_hochberg,
    compare,
    compare_paired,
    compare_walkers,
    holm,
    seeds_for_power,
)

ROOT = Path(__file__).resolve().parent.parent
REDUCED = ("6144", "3072", "1536", "768", "384")
STATIC_FAMILY = ("static", "small-static", "noisy-0.05", "noisy-0.1")
HEBBIAN = ("rules-500", "abc", "abcd", "6144", "3072", "1536", "768", "384")
METRICS = ("original", "novel", "worst_novel")
WHAT = {"original": "original score", "novel": "novel score", "worst_novel": "worst-body score"}
NAMES = {
    "static": "static",
    "small-static": "small static",
    "noisy-0.05": "noisy static 0.05",
    "noisy-0.1": "noisy static 0.1",
    "rules-500": "500 rules",
    "abc": "αABC",
    "abcd": "αABCD",
    "6144": "6,144 rules",
    "3072": "3,072 rules",
    "1536": "1,536 rules",
    "768": "768 rules",
    "384": "Evolve & Merge (384)",
}
PAIRING = (
    "each seed's runs share their seed and their generations up to the first merge (a branch "
    "continues its seed's Evolve & Merge run, which stores the same generations as its seed's "
    "αABCD run up to generation 119)"
)
OTHER = [  # the page's orderings beyond the paper's comparisons: (a, b, metrics)
    ("small-static", "static", ("original", "novel")),
    ("noisy-0.05", "static", ("original", "novel")),
    ("noisy-0.1", "static", ("original", "novel")),
    ("abcd", "abc", ("original", "novel")),
]
THRESHOLDS = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
SIMULATIONS = 200_000
FAMILY = "medium page"
FAMILY_SIZE = 29
"""21 paper comparisons + 8 others (checked in main): the power column's α / m is Holm's first
step over it."""


def row_key(row: dict) -> str:
    """A report row's key, as walking.json names it: a branch by its rule count, Evolve & Merge
    by its last (384), other rows by their label without the star."""
    if row.get("branch"):
        return str(row["branch"][2])
    label = row["label"].rstrip("*")
    return "384" if label == "evolve-merge" else label


def load(report_path: Path, walking_path: Path) -> dict[str, dict]:
    """Per model key: its runs' seeds, scores, per-body means and metres walked, by seed."""
    report = json.loads(report_path.read_text())
    walking = json.loads(walking_path.read_text())
    models = {}
    for row in report["rows"]:
        key = row_key(row)
        runs = sorted(row["runs"], key=lambda run: run["seed"])
        novel_bodies = [b["name"] for b in report["protocol"]["bodies"] if b["name"] != "standard"]
        models[key] = {
            "label": row["label"],
            "parameters": row["parameters"],
            "seeds": [run["seed"] for run in runs],
            "original": np.array([run["original"] for run in runs]),
            "novel": np.array([run["novel"] for run in runs]),
            "worst_novel": np.array([run["worst_novel"] for run in runs]),
            "per_body": np.array([[run["per_body"][b] for b in novel_bodies] for run in runs]),
            "walked": np.array(walking[key], dtype=float),  # in the report's run order (by seed)
        }
        if [run["seed"] for run in row["runs"]] != models[key]["seeds"]:
            raise SystemExit(f"{key}: report.json's runs are not in seed order")
    return models


def floors(db: Path | None, kept: Path) -> dict:
    """The baselines' report rows: from ``db`` (kept into ``kept``), else from ``kept``."""
    if db is not None:
        command = [sys.executable, "-m", "antmorph", "report", "--protocol", "quick", "--json"]
        done = subprocess.run([*command, "--db", str(db)], capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"antmorph report --db {db} failed:\n{done.stderr}")
        report = json.loads(done.stdout)
        rows = [row for row in report["rows"] if row["label"].endswith("(baseline)")]
        import antmorph

        client = antmorph.open(db)
        for row in rows:  # what the standard body's score is made of, per episode on average
            episodes = client.evaluations(row["runs"][0]["id"], protocol="quick")
            standard = episodes[episodes["morphology"] == "standard"]
            row["standard_body_terms"] = {
                term: float(standard[term].mean())
                for term in (
                    "score",
                    "alive",
                    "progress",
                    "electricity",
                    "joints_at_limit",
                    "feet_collision",
                    "steps",
                )  # fmt: skip
            }
            row["standard_body_score_sd"] = float(standard["score"].std(ddof=1))
        kept.write_text(json.dumps({"protocol": report["protocol"], "rows": rows}, indent=1) + "\n")
    if not kept.exists():
        return {}
    out = {}
    for row in json.loads(kept.read_text())["rows"]:
        run = row["runs"][0]
        out[row["label"].split()[0]] = {
            "label": row["label"],
            "runs": len(row["runs"]),
            "seed": run["seed"],
            "original": run["original"],
            "novel": run["novel"],
            "worst_novel": run["worst_novel"],
            "worst_body": run["worst_body"],
            "best_novel": max(v for b, v in run["per_body"].items() if b != "standard"),
            "walked": run["walked_m_per_1000_steps"],
            "walks": run["walks"],
            "standard_body_terms": row.get("standard_body_terms"),
            "standard_body_score_sd": row.get("standard_body_score_sd"),
        }
    return out


def comparison_json(c, group: str, key_a: str, key_b: str, seeds: list[int]) -> dict:
    out = c.to_json()
    out.update(group=group, a_key=key_a, b_key=key_b, seeds=seeds)
    x, y = np.array(c.a_values), np.array(c.b_values)
    levels = (0.05, 0.05 / FAMILY_SIZE)
    if c.paired:
        sd = float(np.std(x - y, ddof=1))
        out["sd_of_differences"] = sd
        out["pearson_r"] = float(stats.pearsonr(x, y).statistic)
        power = [seeds_for_power(c.difference, sd, alpha=a) for a in levels]
    else:
        sd_a, sd_b = float(np.std(x, ddof=1)), float(np.std(y, ddof=1))
        power = [seeds_for_power(c.difference, sd_a, sd_b, alpha=a) for a in levels]
    # the t test's seeds (pairs, when paired) for 80 % power against the observed difference,
    # at 5 % and at Holm's first step over the family; None: beyond 1,000
    out["seeds_for_80pct_power"] = {"alpha_0.05": power[0], "alpha_holm_first_step": power[1]}
    return out


def comparisons(models: dict) -> tuple[list, list, list]:
    """(the family's comparisons, their keys and groups, the unpaired references)."""
    found, keys, unpaired = [], [], []
    for reduced in REDUCED:
        a, b = models[reduced], models["abcd"]
        if a["seeds"] != b["seeds"]:
            raise SystemExit(f"{reduced} and abcd have different seeds: cannot pair")
        for metric in METRICS:
            found.append(
                compare_paired(
                    metric,
                    NAMES[reduced],
                    NAMES["abcd"],
                    a[metric],
                    b[metric],
                    PAIRING,
                    what=WHAT[metric],
                )  # fmt: skip
            )
            keys.append(("paper", reduced, "abcd"))
            plain = compare(
                metric, NAMES[reduced], NAMES["abcd"], a[metric], b[metric], WHAT[metric]
            )
            unpaired.append(comparison_json(plain, "unpaired reference", reduced, "abcd", []))
    for a_key, b_key in (("rules-500", "abcd"), ("abcd", "static")):
        for metric in METRICS:
            a, b = models[a_key], models[b_key]
            found.append(
                compare(metric, NAMES[a_key], NAMES[b_key], a[metric], b[metric], WHAT[metric])
            )
            keys.append(("paper", a_key, b_key))
    for a_key, b_key, metrics in OTHER:
        for metric in metrics:
            a, b = models[a_key], models[b_key]
            found.append(
                compare(metric, NAMES[a_key], NAMES[b_key], a[metric], b[metric], WHAT[metric])
            )
            keys.append(("other", a_key, b_key))
    return found, keys, unpaired


def walker_tests(models: dict) -> tuple[dict, list[dict], list[dict]]:
    """Walkers per model; Fisher tests of the shares (a family of their own); the pooled counts
    at other thresholds."""
    per_model = {
        key: {
            "walkers": int(np.sum(m["walked"] >= WALKS_M)),
            "runs": int(m["walked"].size),
            "walked": m["walked"].tolist(),
        }
        for key, m in models.items()
    }
    walked_static = np.concatenate([models[k]["walked"] for k in STATIC_FAMILY])
    walked_hebbian = np.concatenate([models[k]["walked"] for k in HEBBIAN])
    # Independent Hebbian lineages: 500 rules, αABC, and per seed the one lineage that αABCD,
    # Evolve & Merge and its four branches share up to generation 119 (it walks if any run does).
    lineage = np.max(np.stack([models[k]["walked"] for k in ("abcd", *REDUCED)]), axis=0)
    walked_lineages = np.concatenate([models["rules-500"]["walked"], models["abc"]["walked"]])
    walked_lineages = np.concatenate([walked_lineages, lineage])
    groups = [
        ("static family (4 models)", walked_static, "Hebbian runs (8 models)", walked_hebbian),
        (
            "static family (4 models)",
            walked_static,
            "independent Hebbian lineages",
            walked_lineages,
        ),  # fmt: skip
        ("static", models["static"]["walked"], "αABCD", models["abcd"]["walked"]),
    ]
    tests = []
    for a, x, b, y in groups:
        w = compare_walkers(
            a, b, int(np.sum(x >= WALKS_M)), x.size, int(np.sum(y >= WALKS_M)), y.size, WALKS_M
        )
        tests.append(w.to_json())
    p = [t["p_value"] for t in tests]
    for t, p_holm, q in zip(tests, holm(p), benjamini_hochberg(p)):
        t.update(family="walkers", family_size=len(tests), p_holm=p_holm, q_bh=q)
    sensitivity = []
    for threshold in THRESHOLDS:
        counts = [
            int(np.sum(v >= threshold)) for v in (walked_static, walked_hebbian, walked_lineages)
        ]
        by_runs = compare_walkers(
            "static family", "Hebbian runs", counts[0], walked_static.size, counts[1],
            walked_hebbian.size, threshold,
        )  # fmt: skip
        by_lineages = compare_walkers(
            "static family", "Hebbian lineages", counts[0], walked_static.size, counts[2],
            walked_lineages.size, threshold,
        )  # fmt: skip
        sensitivity.append(
            {
                "threshold_m": threshold,
                "static_family": counts[0],
                "hebbian_runs": counts[1],
                "hebbian_lineages": counts[2],
                "fisher_p_runs": by_runs.p_value,
                "fisher_p_lineages": by_lineages.p_value,
            }  # fmt: skip
        )
    gap = {
        "merged_sets_mean_m": float(np.concatenate([models[k]["walked"] for k in REDUCED]).mean()),
        "abcd_range_m": [
            float(models["abcd"]["walked"].min()),
            float(models["abcd"]["walked"].max()),
        ],
        "best_hebbian_m": float(walked_hebbian.max()),
        "worst_static_family_walker_m": float(walked_static[walked_static >= WALKS_M].min()),
    }
    return {"per_model": per_model, "gap": gap}, tests, sensitivity


def expected_minimum(n: int) -> float:
    """E[min of n independent standard normal draws], by integration."""

    def density(x: float) -> float:
        return x * n * stats.norm.pdf(x) * stats.norm.sf(x) ** (n - 1)

    return float(integrate.quad(density, -np.inf, np.inf)[0])


def body_effect(models: dict) -> dict:
    """Per row: the two-way (run × body, one value per cell) F test of a body effect over the 30
    novel bodies, and each run's (worst − mean) / sd of its 30 per-body means, against the same
    statistic for 30 draws of pure noise (simulated, seed 0)."""
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((SIMULATIONS, 30))
    z_noise = (noise.min(axis=1) - noise.mean(axis=1)) / noise.std(axis=1, ddof=1)
    rows = {}
    for key, m in models.items():
        y = m["per_body"]  # runs × bodies
        r, k = y.shape
        grand = y.mean()
        ss_body = r * np.sum((y.mean(axis=0) - grand) ** 2)
        ss_run = k * np.sum((y.mean(axis=1) - grand) ** 2)
        ss_res = np.sum((y - grand) ** 2) - ss_body - ss_run
        df_body, df_res = k - 1, (k - 1) * (r - 1)
        f = (ss_body / df_body) / (ss_res / df_res)
        z = (y.min(axis=1) - y.mean(axis=1)) / y.std(axis=1, ddof=1)
        rows[key] = {
            "F_body": float(f),
            "df": [df_body, df_res],
            "p": float(stats.f.sf(f, df_body, df_res)),
            "worst_z_per_run": z.tolist(),
            "worst_z_mean": float(z.mean()),
        }
    all_z = np.concatenate([np.array(v["worst_z_per_run"]) for v in rows.values()])
    return {
        "rows": rows,
        "expected_min_of_30_normal": expected_minimum(30),
        "noise_z": {
            "mean": float(z_noise.mean()),
            "p05": float(np.quantile(z_noise, 0.05)),
            "p95": float(np.quantile(z_noise, 0.95)),
            "simulations": SIMULATIONS,
        },
        "runs_z_range": [float(all_z.min()), float(all_z.max())],
        "row_mean_z_range": [
            min(v["worst_z_mean"] for v in rows.values()),
            max(v["worst_z_mean"] for v in rows.values()),
        ],
        "runs_within_noise_90pct": int(
            np.sum((all_z >= np.quantile(z_noise, 0.05)) & (all_z <= np.quantile(z_noise, 0.95)))
        ),
        "runs": int(all_z.size),
    }


def merged_sets(models: dict) -> dict:
    """Among the five merged sets: Kruskal–Wallis (as if independent) and Friedman (blocked by
    seed, as they are: one lineage per seed), per metric."""
    out = {}
    for metric in METRICS:
        groups = [models[k][metric] for k in REDUCED]
        kw = stats.kruskal(*groups)
        fr = stats.friedmanchisquare(*groups)
        out[metric] = {
            "kruskal_wallis": {"H": float(kw.statistic), "p": float(kw.pvalue)},
            "friedman": {"chi2": float(fr.statistic), "p": float(fr.pvalue)},
            "means": {k: float(models[k][metric].mean()) for k in REDUCED},
        }
    return out


def one_sample(models: dict) -> dict:
    """The 15 merged-set tests as what they are, one αABCD sample against one lineage per seed:
    per metric, the seeds on which αABCD is above every merged set, and above their mean."""
    out = {}
    for metric in METRICS:
        merged = np.stack([models[k][metric] for k in REDUCED])  # sets × seeds
        abcd = models["abcd"][metric]
        out[metric] = {
            "seeds": len(abcd),
            "abcd_above_every_merged_set": int(np.sum(abcd > merged.max(axis=0))),
            "abcd_above_their_mean": int(np.sum(abcd > merged.mean(axis=0))),
            "merged_sets_below_abcd_per_seed": np.sum(merged < abcd, axis=0).tolist(),
        }
    return out


def against_floors(models: dict, floor: dict) -> dict:
    """Per model: runs above the random policy's original score, and runs at or below its novel
    score and its metres walked (a floor of one run, 310 episodes)."""
    if "random" not in floor:
        return {}
    random = floor["random"]
    return {
        key: {
            "original_above_random": int(np.sum(m["original"] > random["original"])),
            "novel_at_or_below_random": int(np.sum(m["novel"] <= random["novel"])),
            "walked_at_or_below_random": int(np.sum(m["walked"] <= random["walked"])),
            "runs": int(m["original"].size),
        }
        for key, m in models.items()
    }


def joint(family: list[dict], tests: list[dict]) -> list[dict]:
    """Holm and BH over the score family and the walker tests together (a check: would a
    walker verdict survive if every test of the page were one family?)."""
    p = [c["p_value"] for c in family] + [t["p_value"] for t in tests]
    names = [f"{c['a']} vs {c['b']} · {c['metric']}" for c in family]
    names += [f"walkers: {t['a']} vs {t['b']}" for t in tests]
    return [
        {"test": name, "p": raw, "p_holm": h, "q_bh": q}
        for name, raw, h, q in zip(names, p, holm(p), benjamini_hochberg(p), strict=True)
    ]


def text_checks(models: dict, family: list[dict]) -> dict:
    """The old page's sentences the reviewer flagged, against the data."""
    order = sorted(models, key=lambda k: -models[k]["original"].mean())

    def find(a: str, b: str, metric: str) -> dict:
        return next(c for c in family if (c["a_key"], c["b_key"], c["metric"]) == (a, b, metric))

    branches = np.concatenate([models[k]["walked"] for k in ("6144", "3072", "1536", "768")])
    time = json.loads((ROOT / "docs" / "medium" / "time.json").read_text())
    return {
        "original_rank": [(k, float(models[k]["original"].mean())) for k in order],
        "branches_walked_range_m": [float(branches.min()), float(branches.max())],
        "small_static_minus_static_original": find("small-static", "static", "original"),
        "paper_small_static_minus_static_original": 3040 - 3513,
        "abcd_minus_abc_original": find("abcd", "abc", "original"),
        "report_seconds": time["kinds"]["report"],
    }


def shown(path: Path) -> str:
    """A path as the evidence names it: from the repository root where it is inside it."""
    path = path.resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:+,.{digits}f}"


def pfmt(p: float | None) -> str:
    if p is None:
        return "-"
    if p < 0.01:
        return f"{p:.2g}"
    return f"{p:.3g}" if p < 0.1 else f"{p:.3f}"


def mean_sd(v: np.ndarray, digits: int = 1) -> str:
    return f"{v.mean():,.{digits}f} ± {np.std(v, ddof=1):,.{digits}f}"


def paper_cells(key: str) -> tuple[str, str]:
    if key not in PAPER:
        return "-", "-"
    _, original, novel = PAPER[key]
    return f"{original[0]:,} ± {original[1]}", f"{novel[0]:,} ± {novel[1]}"


def comparison_line(c: dict) -> str:
    s = c["shift"]
    hl = f"{s['estimate']:+.1f} [{s['low']:+.1f}, {s['high']:+.1f}]"
    won = f"{c['wins']:g} of {c['pairs']}"
    power = c["seeds_for_80pct_power"]
    seeds = "/".join(
        "> 1,000" if n is None else str(n)
        for n in (power["alpha_0.05"], power["alpha_holm_first_step"])
    )
    sign = f" (sign {pfmt(c['sign_test_p'])})" if c["paired"] else ""
    return (
        f"| {c['a']} vs {c['b']} | {WHAT[c['metric']]} | {fmt(c['difference'])} "
        f"[{fmt(c['ci_low'])}, {fmt(c['ci_high'])}] | {hl} | {won} | "
        f"{pfmt(c['p_value'])}{sign} | {pfmt(c['p_holm'])} | {pfmt(c['q_bh'])} | {seeds} |"
    )


def markdown(evidence: dict, models: dict) -> str:
    family = evidence["family"]
    conf_paired = next(c["shift"]["confidence"] for c in family["comparisons"] if c["paired"])
    conf_two = next(c["shift"]["confidence"] for c in family["comparisons"] if not c["paired"])
    lines = [
        "# The medium study's evidence",
        "",
        "Written by `python benchmarks/medium_evidence.py` from docs/medium/report.json, "
        "walking.json and floors.json; every number is in evidence.json.",
        "",
        "## Table 1, with metres walked, walkers and the floors",
        "",
        "Protocol quick (31 bodies × 10 episodes × 1,000 steps). Mean ± std over the 5 runs "
        f"(seeds 0–4). Walks: at least {WALKS_M:g} m per 1,000 steps on the standard body. The "
        "floors are one run each (310 episodes): a mean, no spread across seeds.",
        "",
        "| model | parameters | orig. | novel | worst novel body | m / 1,000 steps | walkers "
        "| paper: orig. | paper: novel |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    walkers = evidence["walkers"]["per_model"]
    for key, m in models.items():
        w = walkers[key]
        paper = paper_cells(key)
        lines.append(
            f"| {NAMES[key]} | {m['parameters']:,} | {mean_sd(m['original'])} | "
            f"{mean_sd(m['novel'])} | {mean_sd(m['worst_novel'])} | {mean_sd(m['walked'], 2)} | "
            f"{w['walkers']} of {w['runs']} | {paper[0]} | {paper[1]} |"
        )
    for name, f in evidence["floors"].items():
        lines.append(
            f"| {name} torques (floor) | 0 | {f['original']:,.1f} | {f['novel']:.1f} | "
            f"{f['worst_novel']:.1f} | {f['walked']:.2f} | {int(bool(f['walks']))} of 1 | - | - |"
        )
    if evidence["against_floors"]:
        lines += [
            "",
            "Against the random-torque floor, runs per model (of 5): original score above it; "
            "novel score at or below it.",
            "",
            "| model | orig. above random | novel at or below random |",
            "|---|---|---|",
        ]
        for key, f in evidence["against_floors"].items():
            lines.append(
                f"| {NAMES[key]} | {f['original_above_random']} | {f['novel_at_or_below_random']} |"
            )
    lines += [
        "",
        f"## One family of {family['size']} comparisons",
        "",
        "Paired (the merged sets against αABCD, seed by seed): the mean per-seed difference A − B "
        "with the paired t 95 % interval; the Hodges–Lehmann centre of the differences (median "
        f"of the Walsh averages) with its exact signed-rank interval ({conf_paired:.1%}, the most "
        "5 pairs reach); seeds where A is higher; the exact Wilcoxon signed-rank p (exact sign "
        "test beside). Unpaired: the difference of means with Welch's 95 % interval; the "
        "Hodges–Lehmann shift with its exact Mann–Whitney interval "
        f"({conf_two:.1%} at 5 vs 5); run pairs where A is higher; the exact Mann–Whitney p. "
        f"Holm p and BH q over all {family['size']}. Seeds: how many a side (pairs) the t test "
        "needs for 80 % power against the observed difference, at α = 0.05 / at Holm's first "
        f"step (0.05/{family['size']}).",
        "",
        "| A vs B | score | mean difference [95 %] | Hodges–Lehmann [interval] | A higher | p | "
        "Holm p | BH q | seeds for 80 % power |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [comparison_line(c) for c in family["comparisons"]]
    lines += [
        "",
        "## The merged sets against αABCD unpaired, as the old table had them (not in the family)",
        "",
        "| A vs B | score | Welch [95 %] | Mann–Whitney p | paired t [95 %] | signed-rank p | "
        "r across seeds |",
        "|---|---|---|---|---|---|---|",
    ]
    paired = [c for c in family["comparisons"] if c["paired"]]
    for u, c in zip(evidence["unpaired_reference"], paired, strict=True):
        lines.append(
            f"| {u['a']} vs {u['b']} | {WHAT[u['metric']]} | {fmt(u['difference'])} "
            f"[{fmt(u['ci_low'])}, {fmt(u['ci_high'])}] | {pfmt(u['p_value'])} | "
            f"{fmt(c['difference'])} [{fmt(c['ci_low'])}, {fmt(c['ci_high'])}] | "
            f"{pfmt(c['p_value'])} | {c['pearson_r']:+.2f} |"
        )
    lines += [
        "",
        "One αABCD sample and one lineage per seed (Evolve & Merge and its branches), so the 15 "
        "tests are one piece of evidence: the seeds (of 5) on which αABCD is above",
        "",
        "| score | every merged set | the merged sets' mean |",
        "|---|---|---|",
    ]
    for metric, o in evidence["one_abcd_sample"].items():
        lines.append(
            f"| {WHAT[metric]} | {o['abcd_above_every_merged_set']} | "
            f"{o['abcd_above_their_mean']} |"
        )
    lines += ["", "## Among the five merged sets", ""]
    lines += ["| score | Kruskal–Wallis p | Friedman p (blocked by seed) |", "|---|---|---|"]
    for metric, m in evidence["merged_sets"].items():
        lines.append(
            f"| {WHAT[metric]} | {pfmt(m['kruskal_wallis']['p'])} | {pfmt(m['friedman']['p'])} |"
        )
    tests = evidence["walkers"]["tests"]
    lines += [
        "",
        f"## Walker shares (Fisher's exact test; a family of {len(tests)})",
        "",
        "| A | walkers | B | walkers | Fisher p | Holm p | BH q |",
        "|---|---|---|---|---|---|---|",
    ]
    for t in tests:
        lines.append(
            f"| {t['a']} | {t['a_walkers']} of {t['a_runs']} | {t['b']} | {t['b_walkers']} of "
            f"{t['b_runs']} | {pfmt(t['p_value'])} | {pfmt(t['p_holm'])} | {pfmt(t['q_bh'])} |"
        )
    lines += [
        "",
        "Metres per 1,000-step episode on the standard body, per run (mean of its 10 episodes):",
        "",
        "| model | seeds 0–4 | walkers |",
        "|---|---|---|",
    ]
    for key, w in walkers.items():
        metres = ", ".join(f"{m:.2f}" for m in w["walked"])
        lines.append(f"| {NAMES[key]} | {metres} | {w['walkers']} of {w['runs']} |")
    gap = evidence["walkers"]["gap"]
    lines += [
        "",
        f"The five merged sets' 25 runs cover {gap['merged_sets_mean_m']:.2f} m on average, "
        f"αABCD's five {gap['abcd_range_m'][0]:.2f}–{gap['abcd_range_m'][1]:.2f} m.",
        "",
        f"The best Hebbian run covers {gap['best_hebbian_m']:.2f} m, the shortest static-family "
        f"walker {gap['worst_static_family_walker_m']:.2f} m. The rule was set after this study "
        "was seen; the counts at other thresholds:",
        "",
        "| m / 1,000 steps | static family (of 20) | Hebbian runs (of 40) | Fisher p | "
        "Hebbian lineages (of 15) | Fisher p |",
        "|---|---|---|---|---|---|",
    ]
    for t in evidence["walkers"]["threshold_sensitivity"]:
        lines.append(
            f"| {t['threshold_m']:g} | {t['static_family']} | {t['hebbian_runs']} | "
            f"{pfmt(t['fisher_p_runs'])} | {t['hebbian_lineages']} | "
            f"{pfmt(t['fisher_p_lineages'])} |"
        )
    every = evidence["all_tests_as_one_family"]
    lines += [
        "",
        f"Every test above as one family of {len(every)} (a check):",
        "",
        "| test | p | Holm p | BH q |",
        "|---|---|---|---|",
    ]
    for t in sorted(every, key=lambda t: t["p"])[:5]:
        lines.append(f"| {t['test']} | {pfmt(t['p'])} | {pfmt(t['p_holm'])} | {pfmt(t['q_bh'])} |")
    b = evidence["body_effect"]
    lines += [
        "",
        "## Is there a body effect under quick?",
        "",
        f"Two-way F of a body effect per row (runs × 30 novel bodies, one per-body mean per cell, "
        f"df {b['rows']['abcd']['df'][0]} and {b['rows']['abcd']['df'][1]}), and each run's "
        "(worst − mean) / sd over its 30 per-body means. Pure noise (30 independent normal "
        f"draws, {b['noise_z']['simulations']:,} simulated) gives {b['noise_z']['mean']:.2f} on "
        f"average, 90 % of the time between {b['noise_z']['p05']:.2f} and "
        f"{b['noise_z']['p95']:.2f}; the minimum of 30 standard normal draws is "
        f"{b['expected_min_of_30_normal']:.2f} on average. {b['runs_within_noise_90pct']} of the "
        f"{b['runs']} runs fall in that 90 % band.",
        "",
        "| model | F | p | (worst − mean) / sd, mean of 5 runs |",
        "|---|---|---|---|",
    ]
    for key, r in b["rows"].items():
        lines.append(
            f"| {NAMES[key]} | {r['F_body']:.2f} | {pfmt(r['p'])} | {r['worst_z_mean']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    medium = ROOT / "docs" / "medium"
    parser.add_argument("--report", type=Path, default=medium / "report.json")
    parser.add_argument("--walking", type=Path, default=medium / "walking.json")
    parser.add_argument(
        "--floors-db",
        type=Path,
        default=None,
        help="a database with `antmorph evaluate --baseline zero,random --protocol quick` in it",
    )
    parser.add_argument("--out", type=Path, default=medium)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    models = load(args.report, args.walking)
    found, keys, unpaired = comparisons(models)
    if len(found) != FAMILY_SIZE:
        raise SystemExit(f"the family has {len(found)} comparisons, FAMILY_SIZE says {FAMILY_SIZE}")
    adjusted = adjust(found, FAMILY)
    family = [
        comparison_json(c, group, a, b, models[a]["seeds"] if c.paired else [])
        for c, (group, a, b) in zip(adjusted, keys, strict=True)
    ]
    paper_only = [c for c, (g, _, b) in zip(found, keys, strict=True) if g == "paper"]
    paper_18 = [c for c in paper_only if "500 rules" not in c.a]
    sensitivity = adjust(paper_18, "the old page's 18")
    per_model, tests, thresholds = walker_tests(models)
    evidence = {
        "source": {
            "report": shown(args.report),
            "walking": shown(args.walking),
            "floors": shown(args.floors_db) if args.floors_db else "floors.json",
        },
        "walks_m": WALKS_M,
        "floors": floors(args.floors_db, args.out / "floors.json"),
        "family": {"name": FAMILY, "size": len(found), "comparisons": family},
        "paper_18_alone": [
            {
                "a": c.a,
                "b": c.b,
                "metric": c.metric,
                "p": c.p_value,
                "p_holm": c.p_holm,
                "q_bh": c.q_bh,
            }  # fmt: skip
            for c in sensitivity
        ],
        "unpaired_reference": unpaired,
        "walkers": {**per_model, "tests": tests, "threshold_sensitivity": thresholds},
        "merged_sets": merged_sets(models),
        "body_effect": body_effect(models),
    }
    evidence["one_abcd_sample"] = one_sample(models)
    evidence["against_floors"] = against_floors(models, evidence["floors"])
    evidence["all_tests_as_one_family"] = joint(family, tests)
    evidence["text_checks"] = text_checks(models, family)
    (args.out / "evidence.json").write_text(json.dumps(evidence, indent=1) + "\n")
    (args.out / "evidence.md").write_text(markdown(evidence, models))

    for c in family:
        name = f"{c['a_key']}-vs-{c['b_key']}-{c['metric']}"
        print(
            f"RESULT {name} paired={c['paired']} difference={c['difference']:.2f} "
            f"ci=[{c['ci_low']:.2f},{c['ci_high']:.2f}] p={c['p_value']:.4g} "
            f"holm={c['p_holm']:.4g} bh={c['q_bh']:.4g}"
        )
    held = {
        "raw": sum(c["p_value"] < ALPHA for c in family),
        "holm": sum(c["p_holm"] < ALPHA for c in family),
        "bh": sum(c["q_bh"] < ALPHA for c in family),
    }
    print(
        f"RESULT family_size={len(family)} raw_below_0.05={held['raw']} "
        f"holm_below_0.05={held['holm']} bh_below_0.05={held['bh']}"
    )
    for t in tests:
        print(
            f"RESULT walkers {t['a']}={t['a_walkers']}/{t['a_runs']} {t['b']}={t['b_walkers']}/"
            f"{t['b_runs']} fisher_p={t['p_value']:.3g} holm={t['p_holm']:.3g}"
        )
    for metric, m in evidence["merged_sets"].items():
        print(
            f"RESULT merged_sets-{metric} kruskal_p={m['kruskal_wallis']['p']:.3g} "
            f"friedman_p={m['friedman']['p']:.3g}"
        )
    b = evidence["body_effect"]
    fs = [r["F_body"] for r in b["rows"].values()]
    ps = [r["p"] for r in b["rows"].values()]
    z = b["row_mean_z_range"]
    print(
        f"RESULT body_F_range=[{min(fs):.2f},{max(fs):.2f}] body_p_min={min(ps):.3g} "
        f"worst_z_row_means=[{z[0]:.2f},{z[1]:.2f}] noise_z_mean={b['noise_z']['mean']:.2f} "
        f"expected_min30={b['expected_min_of_30_normal']:.3f}"
    )
    for name, f in evidence["floors"].items():
        print(
            f"RESULT floor-{name} original={f['original']:.1f} novel={f['novel']:.2f} "
            f"worst_novel={f['worst_novel']:.2f} walked_m={f['walked']:.3f}"
        )


if __name__ == "__main__":
    main()
