"""Evaluation protocols, Table 1 rows and the comparison statistics, on a real SQLite file.

Runs here are constructed (a real ES state, constructed evaluation scores) so that the right
answer is known; tests/test_cli_report.py drives the same through real runs and the CLI.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import antmorph_here
from scipy import stats

from antmorph.env.morphology import by_name, novel, standard
from antmorph.evolution.es import OpenES
from antmorph.evolution.evaluation import (
    PAPER,
    EvaluationProtocol,
    protocol_episodes,
    resolve_protocol,
    task_for,
)
from antmorph.evolution.presets import PRESETS
from antmorph.report.scores import build_rows
from antmorph.report.statistics import MIN_RUNS, compare, compare_bodies
from antmorph.store import EvaluationEpisode, GenerationRecord, RunStatus, RunStore

BODIES = (standard(), by_name("FL-0.35"), by_name("BR-0.39"), by_name("FL+BR-0.37"))
TINY = EvaluationProtocol("tiny", BODIES, 2, 30)


@pytest.fixture
def store(tmp_path):
    with RunStore(tmp_path / "runs.db") as opened:
        yield opened


def constructed_run(
    store,
    name,
    preset,
    seed,
    score_of,
    *,
    protocol=TINY,
    status="FINISHED",
    episodes=None,
    config=None,
):
    """A run with one generation and evaluation scores ``score_of(body, episode)``."""
    config = config or PRESETS[preset]
    run_id = store.create_run(
        name=name, config=config.to_dict(), seed=seed, initial_assignment=None, preset=preset
    )
    state = OpenES(seed=seed).init(12)
    record = GenerationRecord(0, np.zeros(4), 0.1, 0.1, 0, 100, 0.1)
    store.record_generation(run_id, record, state.to_bytes())
    store.set_status(run_id, RunStatus(status))
    store.define_protocol(protocol.name, protocol.definition)
    items = [(b, e) for b in protocol.bodies for e in range(protocol.episodes)]
    store.record_evaluation(
        run_id,
        0,
        [
            EvaluationEpisode(
                b.name, b.ankles, e, float(score_of(b, e)), 0, 0, 0, 0, 0, 30, task=task_for(b)
            )
            for b, e in items[:episodes]
        ],
        max_steps=protocol.max_steps,
        protocol=protocol.name,
    )
    return run_id


def test_the_paper_protocol_is_the_papers():
    assert PAPER.size == 3100 and PAPER.max_steps == 1000 and PAPER.is_paper_shaped()
    tasks = [body["task"] for body in PAPER.definition["bodies"]]
    assert tasks == ["walk"] + ["distance"] * 30
    assert EvaluationProtocol.from_definition("paper", PAPER.definition) == PAPER


def test_protocol_names_mean_one_definition(store):
    assert resolve_protocol(store, None) is PAPER
    assert resolve_protocol(store, "paper", episodes=100) is PAPER  # the same thing, said again
    with pytest.raises(ValueError, match="give the new protocol its own name"):
        resolve_protocol(store, "paper", episodes=2)
    with pytest.raises(ValueError, match="unknown evaluation protocol 'nope'"):
        resolve_protocol(store, "nope")
    check = resolve_protocol(store, None, bodies=[standard()], episodes=2, max_steps=50)
    assert check.name.startswith("custom-") and check.size == 2
    again = resolve_protocol(store, None, bodies=[standard()], episodes=2, max_steps=50)
    assert again.name == check.name  # named by content: the same check, the same name
    mine = resolve_protocol(store, "mine", bodies=list(BODIES), episodes=2, max_steps=30)
    store.define_protocol(mine.name, mine.definition)
    assert resolve_protocol(store, "mine").definition == TINY.definition
    with pytest.raises(ValueError):
        resolve_protocol(store, "mine", episodes=3)
    with pytest.raises(Exception, match="defined otherwise"):
        store.define_protocol("mine", PAPER.definition)


def test_rows_count_only_finished_runs_with_complete_evaluations(store):
    for seed in (1, 2, 3):
        constructed_run(store, f"done-{seed}", "static", seed, lambda b, e: 10.0 + e)
    constructed_run(store, "half", "static", 4, lambda b, e: 99.0, episodes=5)
    constructed_run(store, "stopped", "static", 5, lambda b, e: 99.0, status="INTERRUPTED")
    runs = [s.run for s in store.list_runs()]
    (row,) = build_rows(store, runs, TINY)
    assert [s.run.name for s in row.used] == ["done-1", "done-2", "done-3"]
    reasons = {s.run.name: reason for s, reason in row.left_out}
    assert reasons == {
        "half": "evaluation incomplete (5 of 8 episodes)",
        "stopped": "interrupted, not finished",
    }
    assert row.values("novel").tolist() == [10.5] * 3
    (with_unfinished,) = build_rows(store, runs, TINY, include_unfinished=True)
    assert len(with_unfinished.used) == 4  # "stopped" counts now; "half" is still incomplete
    # Under the paper protocol nothing is evaluated: every run is left out, none silently used.
    (paper_row,) = build_rows(store, runs, PAPER)
    assert not paper_row.used and len(paper_row.left_out) == 5


def test_other_evaluations_never_change_the_protocol_columns(store):
    run_id = constructed_run(
        store, "r", "static", 1, lambda b, e: 5.0 if b.ankles != standard().ankles else 50.0
    )
    (before,) = build_rows(store, [store.get_run(run_id)], TINY)
    custom = by_name("0.4,0.4,0.38,0.4")
    for name, bodies, steps in (("custom-x", (custom,), 30), ("longer", BODIES, 60)):
        store.define_protocol(name, EvaluationProtocol(name, bodies, 1, steps).definition)
    store.record_evaluation(
        run_id,
        0,
        [
            EvaluationEpisode(
                custom.name, custom.ankles, 0, -1000.0, 0, 0, 0, 0, 0, 30, task="distance"
            )
        ],
        max_steps=30,
        protocol="custom-x",
    )
    longer = [
        EvaluationEpisode(b.name, b.ankles, 0, -500.0, 0, 0, 0, 0, 0, 60, task=task_for(b))
        for b in BODIES
    ]
    store.record_evaluation(run_id, 0, longer, max_steps=60, protocol="longer")
    (after,) = build_rows(store, [store.get_run(run_id)], TINY)
    (scores,) = after.used
    assert (scores.original, scores.novel, scores.worst_novel) == (50.0, 5.0, 5.0)
    assert [s.per_body for s in before.used] == [scores.per_body]
    labels = {o.label: o.per_body for o in scores.others}
    assert labels["custom-x · 30 steps · gen 0"] == {custom.name: -1000.0}
    assert labels["longer · 60 steps · gen 0"]["standard"] == -500.0


def test_a_rerun_stores_nothing_twice(store):
    run_id = constructed_run(store, "r", "static", 1, lambda b, e: 1.0)
    again = [
        EvaluationEpisode(b.name, b.ankles, 0, 7.0, 0, 0, 0, 0, 0, 30, task=task_for(b))
        for b in BODIES
    ]
    store.record_evaluation(run_id, 0, again, max_steps=30, protocol="tiny")
    episodes = protocol_episodes(store, run_id, 0, TINY)
    assert len(episodes) == TINY.size and {e.score for e in episodes} == {1.0}


def test_two_configs_under_one_preset_are_two_rows_labelled_apart(store):
    demo = PRESETS["demo"]
    constructed_run(store, "a", "demo", 1, lambda b, e: 1.0, config=demo.replace(generations=25))
    constructed_run(store, "b", "demo", 2, lambda b, e: 1.0, config=demo.replace(generations=50))
    constructed_run(
        store,
        "c",
        "demo",
        3,
        lambda b, e: 1.0,
        config=demo.replace(generations=50, checkpoint_every=7),
    )
    rows = build_rows(store, [s.run for s in store.list_runs()], TINY)
    assert sorted(r.label for r in rows) == ["demo* · 25 gen", "demo* · 50 gen"]
    assert sorted(len(r.used) for r in rows) == [1, 2]  # snapshot spacing decides nothing


def test_a_label_names_an_optimizer_other_than_openes_whatever_stands_beside_it(store):
    """Before: a CMA-ES model was "demo*" alone and "demo* · optimizer=cma" only beside an
    OpenES model of the same label."""
    demo = PRESETS["demo"]
    constructed_run(store, "cma", "demo", 1, lambda b, e: 1.0, config=demo.replace(optimizer="cma"))
    alone = build_rows(store, [store.get_run("cma")], TINY)
    assert [r.label for r in alone] == ["demo* · optimizer=cma"]
    constructed_run(store, "es", "demo", 2, lambda b, e: 1.0)
    constructed_run(
        store, "es-50", "demo", 3, lambda b, e: 1.0, config=demo.replace(generations=50)
    )
    together = build_rows(store, [s.run for s in store.list_runs()], TINY)
    # nor does a model beside it gain the optimizer, nor settings only the CMA-ES one differs by
    assert [r.label for r in together] == ["demo* · optimizer=cma", "demo", "demo*"]


def test_compare_reports_the_sign_and_scipys_p_value():
    better, worse = [10.0, 11.0, 12.0, 13.0, 14.0], [1.0, 2.0, 3.0, 4.0, 5.0]
    result = compare("novel", "A", "B", better, worse)
    assert result.difference == pytest.approx(9.0) and result.ci_low > 0 and result.ci_high > 0
    assert result.p_value == pytest.approx(stats.mannwhitneyu(better, worse).pvalue)
    assert result.p_value == pytest.approx(2 / 252)  # exact: the one most extreme of C(10, 5)
    assert result.cliffs_delta == 1.0 and result.wins == 25
    assert "higher than B's in 25 of 25 run pairs" in result.sentence
    assert "a difference at the 5% level" in result.sentence
    flipped = compare("novel", "B", "A", worse, better)
    assert flipped.difference == pytest.approx(-9.0) and flipped.cliffs_delta == -1.0
    assert flipped.ci_high < 0


def test_a_perfect_separation_of_three_runs_says_more_are_needed():
    result = compare("novel", "A", "B", [5.0, 6.0, 7.0], [1.0, 2.0, 3.0])
    assert result.p_value == pytest.approx(0.1) and result.cliffs_delta == 1.0
    assert "smallest p that 3 vs 3 runs can give" in result.sentence


def test_compare_claims_nothing_with_too_few_runs():
    for a, b in (([3.0], [1.0]), ([3.0, 4.0], [1.0, 2.0, 0.5])):
        result = compare("worst_novel", "A", "B", a, b)
        assert not result.enough_runs and result.p_value is None and result.ci_low is None
        assert "too few runs to support a claim" in result.sentence
    assert MIN_RUNS == 3


def test_body_comparison_pairs_bodies():
    a = {body.name: 10.0 + i for i, body in enumerate(novel())}
    b = {body.name: 9.0 + i for i, body in enumerate(novel())}
    result = compare_bodies("A", "B", a, b)
    assert result.bodies == 30 and result.higher == 30
    assert result.wilcoxon_p == pytest.approx(stats.wilcoxon(np.ones(30)).pvalue)


def test_compare_command_on_constructed_models(tmp_path):
    db = tmp_path / "runs.db"
    with RunStore(db) as store:
        for seed in range(5):
            constructed_run(
                store, f"plastic-{seed}", "abcd", seed, lambda b, e, s=seed: 100.0 + 10 * s + e
            )
            constructed_run(
                store, f"static-{seed}", "static", 10 + seed, lambda b, e, s=seed: 10.0 + s
            )
        constructed_run(store, "lonely", "noisy-0.1", 99, lambda b, e: 1.0)
    out = _cli("compare", "abcd", "static", "--protocol", "tiny", "--json", db=db)
    data = json.loads(out.stdout)
    novel_cmp = next(c for c in data["comparisons"] if c["metric"] == "novel")
    assert novel_cmp["difference"] > 0 and novel_cmp["cliffs_delta"] == 1.0
    expected = stats.mannwhitneyu(novel_cmp["a_values"], novel_cmp["b_values"]).pvalue
    assert novel_cmp["p_value"] == pytest.approx(expected)
    text = _cli("compare", "abcd", "lonely", "--protocol", "tiny", db=db).stdout
    assert "too few runs to support a claim" in text
    report = json.loads(_cli("report", "--protocol", "tiny", "--json", db=db).stdout)
    paper = [c for c in report["comparisons"] if (c["a"], c["b"]) == ("abcd", "static")]
    assert {c["metric"] for c in paper} == {"novel", "worst_novel"}
    assert all(c["p_value"] == pytest.approx(expected) for c in paper)
    mixed = _cli("compare", "abcd", "nope", "--protocol", "tiny", db=db, check=False)
    assert mixed.returncode == 1 and mixed.stderr.startswith("error: ")
    assert len(mixed.stderr.strip().splitlines()) == 1


def _cli(*args, db, check=True):
    """In this process (tests/conftest.py), tables 160 columns wide."""
    return antmorph_here(*args, db=db, check=check, columns=160)


def test_an_evaluator_built_for_another_database_never_scores_this_one(tmp_path):
    """Run 1 of one database and run 1 of another share an id, a generation and a length; a
    worker (here the serial executor's own process) that kept the first one's evaluator must not
    score the second with it. The key of an evaluation problem is its content, not the run id."""
    from antmorph.evolution import loop
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.evaluation import evaluate_run
    from antmorph.exec import SerialExecutor, base

    config = RunConfig.of(
        "hebbian", hidden=(4, 4), n_rules=16, generations=1, popsize=4, episode_steps=15
    )
    tiny = EvaluationProtocol("tiny", (standard(), by_name("FL-0.35")), 1, 15)

    def scores(path, seed, *, fresh):
        if fresh:
            base.built_problems().clear()  # as a new worker process starts
        with RunStore(path) as db, SerialExecutor() as ex:
            run = loop.start(db, config, seed, ex, name=f"s{seed}")
            evaluate_run(db, run, ex, tiny)
            return [e.score for b in db.evaluations(run) for e in b.episodes]

    scores(tmp_path / "a.db", 1, fresh=True)  # builds run 1's evaluator of database a
    after_another = scores(tmp_path / "b.db", 2, fresh=False)
    alone = scores(tmp_path / "c.db", 2, fresh=True)
    assert after_another == alone
