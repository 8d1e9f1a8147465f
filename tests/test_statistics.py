"""The statistics a report rests on (issue 32): each against scipy or a hand-computed case, and
the intervals' coverage measured by simulation at the sample sizes studies have (3, 5, 10 runs a
side), on normal data and on two-cluster data like a row of 2–3 walkers and 2–3 standers.

The simulations use fixed seeds and count how often an interval holds the truth; the verdict
(within 2.5 points of the level the interval claims) depends on no machine.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from antmorph.report import statistics

SIZES = (3, 5, 10)
REPLICATES = 3000
TOLERANCE = 0.025


def normal(rng, n):
    return rng.normal(0.0, 1.0, n)


def two_clusters(rng, n):
    """Half the runs near 0 (standers), half near 10 (walkers), as in the medium study's rows."""
    return np.where(rng.random(n) < 0.5, rng.normal(0.0, 1.0, n), rng.normal(10.0, 1.0, n))


DATA = {"normal": normal, "two clusters": two_clusters}


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("data", DATA)
def test_welchs_interval_covers_the_difference_of_means_at_its_level(data, n):
    rng = np.random.default_rng(2026 + n)
    held = 0
    for _ in range(REPLICATES):
        x, y = DATA[data](rng, n), DATA[data](rng, n) + 3.0  # true difference of means: −3
        interval = statistics.welch_interval(x, y)
        held += interval.low <= -3.0 <= interval.high
    assert abs(held / REPLICATES - 0.95) <= TOLERANCE, held / REPLICATES


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("data", DATA)
def test_the_hodges_lehmann_interval_covers_a_shift_at_the_level_it_claims(data, n):
    rng = np.random.default_rng(7 + n)
    held, claimed = 0, set()
    for _ in range(REPLICATES):
        x, y = DATA[data](rng, n) + 2.0, DATA[data](rng, n)  # x is y's distribution shifted by 2
        interval = statistics.hodges_lehmann(x, y)
        held += interval.low <= 2.0 <= interval.high
        claimed.add(round(interval.confidence, 12))
    (level,) = claimed  # fixed by the sizes: 0.9 at 3 vs 3, 0.968 at 5 vs 5, 0.957 at 10 vs 10
    assert level >= (0.9 if n == 3 else 0.95)
    assert abs(held / REPLICATES - level) <= TOLERANCE, (held / REPLICATES, level)


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("data", DATA)
def test_the_paired_intervals_cover_the_centre_of_per_seed_differences(data, n):
    """Per-seed differences symmetric about 1.5 (the signed-rank interval's model); the paired
    t interval on normal differences, the exact interval on both."""
    rng = np.random.default_rng(11 + n)
    held_t = held_rank = 0
    levels = set()
    for _ in range(REPLICATES):
        raw = DATA[data](rng, n)
        d = 1.5 + (raw - (5.0 if data == "two clusters" else 0.0)) * rng.choice([-1, 1], n)
        t, rank = statistics.paired_t_interval(d), statistics.walsh_hodges_lehmann(d)
        held_t += t.low <= 1.5 <= t.high
        held_rank += rank.low <= 1.5 <= rank.high
        levels.add(round(rank.confidence, 12))
    (level,) = levels  # 0.75 with 3 pairs, 0.9375 with 5, 0.951 with 10: what n allows
    assert abs(held_rank / REPLICATES - level) <= TOLERANCE, (held_rank / REPLICATES, level)
    if data == "normal":
        assert abs(held_t / REPLICATES - 0.95) <= TOLERANCE, held_t / REPLICATES


def test_the_percentile_bootstrap_it_replaces_undercovers_at_five_seeds():
    """Why the bootstrap went: at 5 vs 5 its 95 % interval of a difference of means holds the
    truth about 89 % of the time (Welch's, above, holds 95 %)."""
    rng = np.random.default_rng(5)
    held = 0
    replicates = 400
    for _ in range(replicates):
        x, y = rng.normal(0, 1, 5), rng.normal(0, 1, 5)
        interval = stats.bootstrap(
            (x, y),
            lambda a, b, axis: a.mean(axis=axis) - b.mean(axis=axis),
            method="percentile",
            n_resamples=999,
            rng=rng,
        ).confidence_interval
        held += interval.low <= 0.0 <= interval.high
    assert held / replicates < 0.93


def test_the_exact_null_distributions_are_scipys():
    for m, n in ((3, 3), (5, 5), (4, 7)):
        null = statistics.mann_whitney_null(m, n)
        for u in range(min(n, m * n // 2)):
            p = stats.mannwhitneyu(*_arrangement(m, n, u), method="exact", alternative="less")
            assert p.pvalue == pytest.approx(null[: u + 1].sum()), (m, n, u)
    for n in (3, 5, 8):
        null = statistics.signed_rank_null(n)
        assert null.size == n * (n + 1) // 2 + 1 and null.sum() == pytest.approx(1.0)
        d = -np.arange(1.0, n + 1)  # every difference negative: T+ = 0
        assert stats.wilcoxon(d, method="exact").pvalue == pytest.approx(2 * null[0])


def _arrangement(m: int, n: int, u: int):
    """x and y with exactly U = u pairs x > y: x's first value above u of y's, the rest below."""
    y = np.arange(n, dtype=float)
    x = np.full(m, -1.0)
    x[0] = u - 0.5 if u else -1.0
    return x, y


def test_the_hodges_lehmann_interval_is_the_mann_whitney_tests_inversion():
    """Every shift inside the interval is one the exact test does not reject at the interval's
    level, and shifts just outside it are rejected."""
    x = np.array([12.1, 9.8, 15.2, 11.0, 13.4])
    y = np.array([8.9, 10.5, 7.2, 9.9, 6.4])
    interval = statistics.hodges_lehmann(x, y)
    alpha = 1 - interval.confidence
    assert interval.estimate == pytest.approx(np.median((x[:, None] - y[None, :]).ravel()))

    def p(shift):
        return stats.mannwhitneyu(x - shift, y, method="exact").pvalue

    inside = np.linspace(interval.low + 1e-6, interval.high - 1e-6, 50)
    assert all(p(s) > alpha - 1e-9 for s in inside)
    assert p(interval.low - 1e-6) <= alpha + 1e-9 and p(interval.high + 1e-6) <= alpha + 1e-9


def test_paired_comparisons_use_scipys_exact_signed_rank_and_sign_tests():
    a = [10.0, 12.5, 9.0, 14.0, 11.0]
    b = [8.0, 12.0, 9.5, 11.0, 7.5]
    c = statistics.compare_paired("novel", "A", "B", a, b, "same seeds")
    d = np.subtract(a, b)
    assert c.paired and c.pairs == 5 and c.difference == pytest.approx(d.mean())
    assert c.p_value == pytest.approx(stats.wilcoxon(d, method="exact").pvalue)
    assert c.sign_test_p == pytest.approx(stats.binomtest(4, 5).pvalue)
    low, high = stats.ttest_1samp(d, 0).confidence_interval()
    assert (c.ci_low, c.ci_high) == pytest.approx((low, high))
    assert "signed-rank" in c.test_method and "paired" in c.sentence


def test_unpaired_comparisons_carry_welchs_interval_and_the_exact_mann_whitney_p():
    a, b = [5.0, 6.0, 7.0, 8.0, 9.0], [1.0, 2.0, 3.0, 4.0, 4.5]
    c = statistics.compare("novel", "A", "B", a, b)
    low, high = stats.ttest_ind(a, b, equal_var=False).confidence_interval()
    assert (c.ci_low, c.ci_high) == pytest.approx((low, high))
    assert c.p_value == pytest.approx(2 / 252) and not c.paired
    assert c.shift.confidence == pytest.approx(1 - 2 * 4 / 252)  # k = 3 of 25 differences
    sorted_differences = np.sort((np.array(a)[:, None] - np.array(b)[None, :]).ravel())
    assert (c.shift.low, c.shift.high) == (sorted_differences[2], sorted_differences[-3])


def test_holm_and_benjamini_hochberg_by_hand():
    p = [0.01, 0.04, 0.03, 0.005]
    # Holm: sorted 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 → kept at 0.06
    assert statistics.holm(p) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    # BH: sorted p·m/rank: 0.005·4/1 = 0.02, 0.01·4/2 = 0.02, 0.03·4/3 = 0.04, 0.04·4/4 = 0.04
    assert statistics.benjamini_hochberg(p) == pytest.approx([0.02, 0.04, 0.04, 0.02])


def test_a_family_adjusts_only_its_tested_comparisons_and_says_so():
    tested = statistics.compare("novel", "A", "B", [5.0, 6, 7, 8, 9], [1.0, 2, 3, 4, 4.5])
    untested = statistics.compare("novel", "A", "C", [5.0, 6], [1.0, 2])
    other = statistics.compare("novel", "B", "C", [1.0, 2, 3], [1.5, 2.5, 3.5])
    adjusted = statistics.adjust([tested, untested, other], "primary")
    assert adjusted[1] == untested
    assert adjusted[0].family == "primary" and adjusted[0].family_size == 2
    assert adjusted[0].p_holm == pytest.approx(min(1, 2 * tested.p_value))
    assert "Holm p" in adjusted[0].sentence and "BH q" in adjusted[2].sentence


@pytest.fixture(scope="module")
def lineages(tmp_path_factory):
    """Three seeds of a tiny Evolve & Merge (one merge), a branch from each one's merge, and
    three seeds of a static network, all scored under a tiny protocol."""
    from conftest import TRAINED_EVALUATION, TRAINED_RUN, invoke

    db = tmp_path_factory.mktemp("lineages") / "runs.db"
    for seed in (1, 2, 3):
        invoke("run", "--preset", "demo", *TRAINED_RUN, "--seed", seed, "--name", f"em-{seed}",
               "--generations", "3", "--db", db, check=True)  # fmt: skip
        invoke("branch", "--from-merge", seed, "--name", f"br-{seed}", "--executor", "serial",
               "--generations", "4", "--quiet", "--db", db, check=True)  # fmt: skip
        invoke("run", "--preset", "small-static", *TRAINED_RUN[:6], "--set", "hidden=4,4",
               "--executor", "serial", "--quiet", "--seed", seed, "--name", f"st-{seed}",
               "--db", db, check=True)  # fmt: skip
    for run in [f"{kind}-{seed}" for kind in ("em", "br", "st") for seed in (1, 2, 3)]:
        invoke("evaluate", run, "--protocol", "tiny", "--morphologies", "standard,FL-0.35",
               *TRAINED_EVALUATION, "--db", db, check=True)  # fmt: skip
    return db


def test_compare_pairs_a_branch_with_its_parent_by_seed_and_not_independent_models(lineages):
    import json

    from conftest import invoke

    report = invoke("report", "--protocol", "tiny", "--json", "--db", lineages, check=True)
    labels = [row["label"] for row in json.loads(report.stdout)["rows"]]
    assert len(labels) == 3, labels  # the merging model, its branches, the static network
    result = invoke("compare", *labels, "--protocol", "tiny", "--json", "--db", lineages,
                    check=True)  # fmt: skip
    comparisons = json.loads(result.stdout)["comparisons"]
    by_pair = {(c["a"], c["b"], c["metric"]): c for c in comparisons}
    branch_vs_parent = [c for c in comparisons if "static" not in c["a"] + c["b"]]
    assert branch_vs_parent and all(c["paired"] and c["pairs"] == 3 for c in branch_vs_parent)
    assert all("descend from one run" in c["pairing"] for c in branch_vs_parent)
    against_static = [c for k, c in by_pair.items() if "static" in k[0] + k[1]]
    assert against_static and not any(c["paired"] for c in against_static)
    family = [c for c in comparisons if c["p_value"] is not None]
    assert {c["family_size"] for c in family} == {len(family)}
    assert all(c["p_holm"] >= c["p_value"] and c["q_bh"] >= c["p_value"] for c in family)
    assert {c["test_method"] for c in branch_vs_parent} == {statistics.SIGNED_RANK}
    assert {c["interval_method"] for c in against_static} == {statistics.WELCH}


def test_table_one_gives_metres_walked_from_the_stored_progress_and_counts_walkers(lineages):
    """Each run's distance is its standard-body episodes' summed progress term × the control
    step (the potential is the distance over it), per 1,000 steps of the protocol's length."""
    import contextlib
    import json
    import sqlite3

    from conftest import invoke

    from antmorph.env.physics import CONTROL_TIMESTEP
    from antmorph.report.scores import WALKS_M

    rows = json.loads(
        invoke("report", "--protocol", "tiny", "--json", "--db", lineages, check=True).stdout
    )["rows"]
    with contextlib.closing(sqlite3.connect(lineages)) as connection:
        progress = dict(
            connection.execute(
                "SELECT runs.name, avg(progress) FROM evaluations JOIN evaluation_batches b "
                "ON b.id = batch_id JOIN runs ON runs.id = b.run_id "
                "WHERE morphology = 'standard' GROUP BY runs.name"
            )
        )
    for row in rows:
        for run in row["runs"]:
            expected = progress[run["name"]] * CONTROL_TIMESTEP * 1000 / 5  # 5-step episodes
            assert run["walked_m_per_1000_steps"] == pytest.approx(expected)
            assert run["walks"] == (expected >= WALKS_M)
        assert row["walkers"] == sum(run["walks"] for run in row["runs"])


def test_walker_shares_use_fishers_exact_test():
    c = statistics.compare_walkers("static", "abcd", 9, 20, 0, 40, 4.0)
    assert c.p_value == pytest.approx(stats.fisher_exact([[9, 11], [0, 40]]).pvalue)
    assert c.p_value < 1e-4 and "9 of 20 runs of static" in c.sentence


def test_power_of_a_t_test_matches_the_textbook_cases():
    """Cohen's tables: d = 1 needs 17 a side for 80 % at 5 % two-sided; d = 0.5 paired, 34."""
    assert statistics.seeds_for_power(1.0, 1.0, 1.0) == 17
    assert statistics.t_test_power(1.0, 1.0, 1.0, 17, 0.05) == pytest.approx(0.807, abs=1e-3)
    assert statistics.seeds_for_power(0.5, 1.0) == 34
    assert statistics.seeds_for_power(0.0, 1.0, 1.0) is None
    assert statistics.seeds_for_power(1e-6, 1.0, 1.0) is None  # beyond 1,000 seeds


@pytest.fixture(scope="module")
def pilot(tmp_path_factory):
    """A pilot of three seeds each of a tiny αABCD and a tiny static network, evaluated."""
    from conftest import TRAINED_EVALUATION, TRAINED_RUN, invoke

    db = tmp_path_factory.mktemp("pilot") / "pilot.db"
    for seed in (1, 2, 3):
        for preset, name in (("abcd", "h"), ("static", "s")):
            invoke("run", "--preset", preset, *TRAINED_RUN[:6], "--set", "hidden=4,4",
                   "--executor", "serial", "--quiet", "--seed", seed, "--name", f"{name}{seed}",
                   "--db", db, check=True)  # fmt: skip
            invoke("evaluate", f"{name}{seed}", "--protocol", "tiny", "--morphologies",
                   "standard,FL-0.35", *TRAINED_EVALUATION, "--db", db, check=True)  # fmt: skip
    return db


def test_study_plan_gives_the_seeds_a_pilot_says_each_comparison_needs(pilot, tmp_path):
    import json

    import numpy as np
    from conftest import TINY_STUDY, invoke

    db = tmp_path / "next.db"
    invoke("study", "create", "next", *TINY_STUDY, "--report-dir", tmp_path / "r", "--db", db,
           check=True)  # fmt: skip
    result = invoke("study", "plan", "next", "--pilot", pilot, "--pilot-protocol", "tiny",
                    "--smallest-effect", "0.5", "--measure-seconds", "0.2", "--json", "--db", db,
                    check=True)  # fmt: skip
    plan = json.loads(result.stdout)
    rows = plan["power"]
    assert {(r["a"], r["b"]) for r in rows} == {("abcd*", "static*")}
    assert {r["metric"] for r in rows} == {"novel", "worst_novel"}
    for row in rows:
        assert not row["paired"] and row["pilot_seeds"] == 3 and row["alpha"] == 0.05 / 2
        expected = statistics.seeds_for_power(0.5, row["spread_a"], row["spread_b"], alpha=0.05 / 2)
        assert row["seeds_smallest"] == expected
        if expected is not None:
            assert row["core_hours_smallest"] == pytest.approx(
                expected * plan["core_hours"] / 2  # the tiny study has seeds 0 and 1
            )
        assert np.isfinite(row["difference"])
    text = invoke("study", "plan", "next", "--pilot", pilot, "--pilot-protocol", "tiny",
                  "--db", db, check=True).stdout  # fmt: skip
    assert "seeds for 80% power" in text


def test_a_damaged_stored_primary_declaration_is_one_error_line_not_a_type_error(pilot, tmp_path):
    """`study plan --pilot` reads the comparisons the study declared; a stored declaration that
    is not [a, b, metric] lists (hand-edited, or written by something else) used to surface as a
    TypeError from inside Primary(); it is a damaged record, and the database stays as it was."""
    import json
    import sqlite3

    from conftest import TINY_STUDY, assert_one_error_line, digest, invoke

    db = tmp_path / "next.db"
    invoke("study", "create", "next", *TINY_STUDY, "--primary", "abcd>evolve-merge:novel",
           "--report-dir", tmp_path / "r", "--db", db, check=True)  # fmt: skip
    plan = ["study", "plan", "next", "--measure-seconds", "0.2", "--db", db]
    invoke(*plan, check=True)  # measures this machine once and stores it with the study
    with sqlite3.connect(db) as con:
        (settings,) = con.execute("SELECT settings FROM studies WHERE name = 'next'").fetchone()
        damaged = {**json.loads(settings), "primary": [["abcd", "evolve-merge"]]}
        con.execute("UPDATE studies SET settings = ? WHERE name = 'next'", (json.dumps(damaged),))
    con.close()
    before = digest(db)
    refused = invoke(*plan, "--pilot", pilot, "--pilot-protocol", "tiny")
    assert_one_error_line(refused, "stored primary comparisons are not [a, b, metric] lists")
    assert digest(db) == before


def test_declared_primary_comparisons_are_a_family_apart_from_the_exploratory_ones(lineages):
    """`report --primary`: the declared comparison is adjusted alone (Holm p = raw p), and the
    paper's others among themselves; a side the report lacks is said, not guessed."""
    import json

    from conftest import invoke

    def comparisons(*options):
        result = invoke("report", "--protocol", "tiny", "--json", *options, "--db", lineages)
        assert result.exit_code == 0, result.stderr
        data = json.loads(result.stdout)
        return data["primary"], data["comparisons"]

    primary, exploratory = comparisons("--primary", "demo>small-static:novel")
    assert [(c["a"], c["b"], c["metric"]) for c in primary] == [("demo*", "small-static*", "novel")]
    assert primary[0]["family"] == "primary" and not primary[0]["paired"]
    assert primary[0]["p_holm"] == pytest.approx(primary[0]["p_value"])  # a family of one
    assert all(c["family"] in ("exploratory", None) for c in exploratory)
    text = invoke("report", "--protocol", "tiny", "--primary", "abcd>static:novel,8rules>demo:"
                  "novel", "--db", lineages).stdout  # fmt: skip
    assert "primary abcd>static:novel: no evaluated row of abcd in this report" in text
    assert "primary 8rules>demo:novel: 8rules is more than one row" in " ".join(text.split())


@pytest.mark.parametrize(
    ("spec", "fragment"),
    [
        ("abcd-static:novel", "is not A>B:METRIC"),
        ("abcd>static:speed", "unknown metric 'speed'"),
        ("abcd>abcd:novel", "compares abcd with itself"),
        ("abcd>static:novel,abcd>static:novel", "twice"),
        ("abc>static:novel", "'abc' is no model of the study"),
        ("100rules>abcd:novel", "'100rules' is no model of the study"),
    ],
)
def test_study_create_refuses_a_primary_that_cannot_be_read(spec, fragment, tmp_path):
    from conftest import TINY_STUDY, assert_one_error_line, invoke

    db = tmp_path / "s.db"
    result = invoke("study", "create", "p", *TINY_STUDY, "--primary", spec, "--db", db)
    assert_one_error_line(result, fragment)
    assert not db.exists()


def test_a_studys_primaries_are_stored_with_its_plan_and_read_by_its_report(tmp_path):
    import json

    from conftest import TINY_STUDY, invoke

    db = tmp_path / "s.db"
    report = tmp_path / "report"
    made = invoke("study", "create", "p", *TINY_STUDY, "--primary", "176rules>abcd:novel",
                  "--no-figures", "--report-dir", report, "--db", db)  # fmt: skip
    assert made.exit_code == 0, made.stderr
    shown = json.loads(invoke("study", "show", "p", "--json", "--db", db).stdout)
    assert shown["settings"]["primary"] == [["176rules", "abcd", "novel"]]
    again = invoke("study", "create", "p", *TINY_STUDY, "--no-figures", "--report-dir", report,
                   "--db", db)  # fmt: skip
    assert again.exit_code != 0  # another plan: the primaries are part of it
    ran = invoke("study", "run", "p", "--executor", "serial", "--quiet", "--db", db)
    assert ran.exit_code == 0, ran.stderr
    primary = json.loads((report / "report.json").read_text())["primary"]
    assert [(c["b"], c["metric"]) for c in primary] == [("abcd*", "novel")]  # 2 seeds: no test
    assert "Primary comparisons (declared in advance)" in (report / "table1.txt").read_text()


def test_study_create_seeds_auto_takes_the_seeds_the_pilot_says_and_refuses_half_of_it(
    pilot, tmp_path
):
    import json

    from conftest import assert_one_error_line, invoke

    small = ["--scale", "quick", "--models", "abcd,static", "--protocol", "tiny", "--morphologies",
             "standard,FL-0.35", "--episodes", "1", "--episode-steps", "5", "--set", "popsize=4",
             "--set", "generations=2", "--set", "hidden=4,4", "--no-figures", "--report-dir",
             tmp_path / "r"]  # fmt: skip
    db = tmp_path / "s.db"
    assert invoke("study", "create", "fixed", *small, "--seeds", "2", "--db", db).exit_code == 0
    plan = json.loads(
        invoke(
            "study",
            "plan",
            "fixed",
            "--pilot",
            pilot,
            "--measure-seconds",
            "0.2",
            "--json",
            "--db",
            db,
            check=True,
        ).stdout  # fmt: skip
    )
    needed = max(r["seeds_observed"] for r in plan["power"] if r["seeds_observed"] is not None)
    made = invoke("study", "create", "auto", *small, "--seeds", "auto", "--pilot", pilot,
                  "--db", db)  # fmt: skip
    assert made.exit_code == 0, made.stderr
    assert f"seeds auto: {needed} " in made.stderr
    shown = json.loads(invoke("study", "show", "auto", "--json", "--db", db).stdout)
    assert shown["settings"]["seeds"] == list(range(needed))
    before = tmp_path.joinpath("s.db").read_bytes()
    for half in (["--seeds", "auto"], ["--seeds", "3", "--pilot", str(pilot)]):
        result = invoke("study", "create", "other", *small, *half, "--db", db)
        assert_one_error_line(result, "--seeds auto and --pilot go together")
    assert tmp_path.joinpath("s.db").read_bytes() == before


def test_create_study_from_python_sizes_it_from_a_pilot_as_the_command_does(pilot, tmp_path):
    from conftest import digest, invoke

    import antmorph

    lab = antmorph.open(tmp_path / "py.db", write=True, create=True)
    small = dict(models=["abcd", "static"], protocol="tiny", morphologies=["standard", "FL-0.35"],
                 episodes=1, episode_steps=5, settings={"popsize": 4, "generations": 2,
                 "hidden": (4, 4)}, figures=False, report_dir=tmp_path / "r")  # fmt: skip
    copy = tmp_path / "pilot-copy.db"  # a `db backup` copy is not in WAL mode: a writer's open
    invoke("db", "backup", copy, "--db", pilot, check=True)  # would switch it
    before = digest(copy)
    tasks = lab.create_study("auto", "quick", seeds="auto", pilot=copy, **small)
    assert digest(copy) == before  # the pilot is only read
    from antmorph.study.power import power_from_pilot, seeds_needed

    with antmorph.open(pilot) as view:
        needed = seeds_needed(power_from_pilot(view.store, "tiny")).seeds_observed
    assert len([t for t in tasks.itertuples() if t.kind == "run"]) == 2 * needed
    with pytest.raises(ValueError, match="go together"):
        lab.create_study("half", "quick", seeds="auto", **small)


def test_the_worst_body_comes_with_its_body_effect_test_and_a_low_quantile(tmp_path):
    """`report --json` gives each run the one-way F test's p over its novel bodies' episodes
    (scipy.stats.f_oneway of the stored scores) and the 10 % quantile of their means; the text
    flags the worst-body column exactly when no run shows a body effect."""
    import contextlib
    import json
    import sqlite3

    from conftest import invoke

    db = tmp_path / "runs.db"
    invoke("run", "--preset", "demo", "--generations", "2", "--popsize", "4", "--episode-steps",
           "30", "--set", "n_rules=16", "--merge-at", "none", "--executor", "serial", "--quiet",
           "--name", "one", "--db", db, check=True)  # fmt: skip
    invoke("evaluate", "one", "--protocol", "bodies", "--morphologies",
           "standard,FL-0.35,BR-0.36,FR-0.37", "--episodes", "3", "--episode-steps", "40",
           "--executor", "serial", "--quiet", "--db", db, check=True)  # fmt: skip
    run = json.loads(
        invoke("report", "--protocol", "bodies", "--json", "--db", db, check=True).stdout
    )["rows"][0]["runs"][0]
    with contextlib.closing(sqlite3.connect(db)) as connection:
        episodes = connection.execute(
            "SELECT morphology, score FROM evaluations WHERE morphology != 'standard'"
        ).fetchall()
    groups = {}
    for body, score in episodes:
        groups.setdefault(body, []).append(score)
    assert run["body_effect_p"] == pytest.approx(stats.f_oneway(*groups.values()).pvalue)
    means = [np.mean(scores) for scores in groups.values()]
    assert run["novel_q10"] == pytest.approx(np.quantile(means, 0.1))
    assert min(means) <= run["novel_q10"] <= np.mean(means)
    text = " ".join(invoke("report", "--protocol", "bodies", "--db", db).stdout.split())
    assert ("do the novel bodies score differently" in text) == (run["body_effect_p"] >= 0.05)
