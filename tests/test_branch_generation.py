"""``antmorph branch RUN --from-generation G``: Evolve & Merge differs from αABCD only by its
merges, so with one seed it stores αABCD's generations until its first merge; an αABCD run
continued from a kept generation with Evolve & Merge's merges stores from there on what
Evolve & Merge from scratch stores, bit for bit, and is that model wherever models are grouped.
Tiny runs on real episodes, a real SQLite file, the command line in this process."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
from conftest import assert_one_error_line, digest, invoke

import antmorph
from antmorph.evolution.checkpoints import genome
from antmorph.evolution.loop import continued_config, same_until
from antmorph.evolution.presets import PAPER_MERGES, PRESETS
from antmorph.report.figures import run_curve
from antmorph.store import RunStore, decode_array

TINY = [
    "--generations",
    "8",
    "--popsize",
    "8",
    "--episode-steps",
    "100",
    "--set",
    "hidden=8,8",
    "--checkpoint-every",
    "2",
    "--seed",
    "3",
    "--executor",
    "serial",
    "--quiet",
]
"""αABCD and Evolve & Merge in miniature: 8 generations of 8, snapshots after generations 1, 3,
5 and 7; Evolve & Merge merges after 4 and 6 generations (after generations 3 and 5)."""
MERGES = (4, 6)


class Stored(NamedTuple):
    """A run's rows as the database holds them, but ids and times."""

    generations: dict[int, tuple]
    checkpoints: dict[int, tuple]  # generation → (kept, state, assignment version, rule index)
    assignments: list[tuple]
    merges: list[tuple]


def stored(db: Path, name: str) -> Stored:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as connection:
        (run_id,) = connection.execute("SELECT id FROM runs WHERE name = ?", (name,)).fetchone()

        def rows(query: str) -> list[tuple]:
            return connection.execute(query, (run_id,)).fetchall()

        generations = rows(
            "SELECT generation, fitness, fitness_mean, fitness_max, fitness_min, fitness_std, "
            "nonfinite_count, sigma, learning_rate, rule_count, env_steps FROM generations "
            "WHERE run_id = ? ORDER BY generation"
        )
        checkpoints = rows(
            "SELECT c.generation, c.kept, c.state, a.version, a.rule_index FROM checkpoints c "
            "LEFT JOIN rule_assignments a ON a.id = c.assignment_id WHERE c.run_id = ? "
            "ORDER BY c.generation"
        )
        return Stored(
            {row[0]: row[1:] for row in generations},
            {row[0]: row[1:] for row in checkpoints},
            rows(
                "SELECT version, generation, rule_index FROM rule_assignments WHERE run_id = ? "
                "ORDER BY version"
            ),
            rows(
                "SELECT generation, rules_before, rules_after, inertia, cluster_sizes, "
                "rule_table_before, rule_table_after FROM merge_events WHERE run_id = ? "
                "ORDER BY generation"
            ),
        )


def content(db: Path, name: str) -> dict[str, Any]:
    return json.loads(invoke("export", name, "--content-only", "--db", db, check=True).stdout)


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> Path:
    """run 1 'abcd' (the abcd preset, no merges) and run 2 'em' (evolve-merge, merges after 4
    and 6 generations), one seed; the file folded, so that its bytes are the database."""
    db = tmp_path_factory.mktemp("pair") / "runs.db"
    invoke("run", "--preset", "abcd", *TINY, "--name", "abcd", "--db", db, check=True)
    merges = ",".join(map(str, MERGES))
    em = ["--preset", "evolve-merge", *TINY, "--merge-at", merges, "--name", "em"]
    invoke("run", *em, "--db", db, check=True)
    sqlite3.connect(db).close()
    return db


@pytest.fixture
def copy(pair, tmp_path) -> Path:
    target = tmp_path / "runs.db"
    shutil.copyfile(pair, target)
    return target


def test_evolve_merge_stores_abcds_generations_until_its_first_merge(pair):
    abcd, em = stored(pair, "abcd"), stored(pair, "em")
    first = MERGES[0]  # after generation 3
    assert [abcd.generations[g] for g in range(first)] == [em.generations[g] for g in range(first)]
    assert abcd.generations[first] != em.generations[first]  # the merge changes what follows
    assert abcd.assignments[0] == em.assignments[0]  # the rule assignment drawn from the seed
    assert abcd.checkpoints[1] == em.checkpoints[1]  # a snapshot before the merge: every byte
    # The merge halves the very rule table αABCD's ES mean holds after that generation.
    before = decode_array(em.merges[0][5])
    state = abcd.checkpoints[first - 1][1]
    assert np.array_equal(before, genome(state).reshape(before.shape))


@pytest.mark.parametrize("generation, how", [(3, "command"), (1, "api")])
def test_abcd_continued_from_a_kept_generation_with_the_merges_is_evolve_merge(
    copy, cli, generation, how
):
    """From generation 3 the branch does the merge after it first (αABCD did not merge
    there); from generation 1 both merges are its own."""
    child = f"abcd-after{generation}"
    if how == "command":
        merges = ",".join(map(str, MERGES))
        options = ["--merge-at", merges, "--executor", "serial", "--quiet", "--db", copy]
        branched = cli("branch", "abcd", "--from-generation", str(generation), *options)
        assert branched.exit_code == 0, branched.stderr
    else:
        with antmorph.open(copy, write=True) as db:
            details = db.branch_from_generation(
                "abcd", generation, merge_at=MERGES, executor="serial"
            )
        assert details.name == child
    full, continued = stored(copy, "em"), stored(copy, child)
    assert sorted(continued.generations) == list(range(generation + 1, 8))
    assert continued.generations == {g: r for g, r in full.generations.items() if g > generation}
    assert continued.checkpoints == {g: c for g, c in full.checkpoints.items() if g >= generation}
    assert continued.assignments == full.assignments
    assert continued.merges == full.merges
    theirs, ours = content(copy, "em"), content(copy, child)
    assert ours["generations"] == [g for g in theirs["generations"] if g["generation"] > generation]
    assert ours["merge_events"] == theirs["merge_events"]
    assert ours["run"]["final_mean"] == theirs["run"]["final_mean"]

    def deciding(data: dict) -> dict:
        return {k: v for k, v in data["run"]["config"].items() if k != "description"}

    assert deciding(ours) == deciding(theirs) and ours["run"]["seed"] == theirs["run"]["seed"]
    shown = cli("show", child, "--db", copy).stdout
    assert f"branched from generation {generation} of: 1 abcd" in shown
    if how == "command":  # it replays as any run, and the database reads as sound
        verified = cli("verify", child, "--db", copy)
        assert verified.exit_code == 0 and "verdict: ok" in verified.stdout, verified.stdout
        assert cli("db", "check", "--db", copy).exit_code == 0


def test_the_continuation_is_the_evolve_merge_model_and_its_curve_starts_at_0(copy, cli):
    options = ["--merge-at", "4,6", "--executor", "serial", "--quiet", "--db", copy]
    assert cli("branch", "abcd", "--from-generation", "3", *options).exit_code == 0
    other = ["--set", "sigma_init=0.2", "--name", "other", *options]
    assert cli("branch", "abcd", "--from-generation", "3", *other).exit_code == 0
    with antmorph.open(copy) as db:
        models = db.runs().set_index("name")["model_id"]
        lineage = db.run("abcd-after3").lineage
    assert models["abcd-after3"] == models["em"] != models["abcd"]  # one Table 1 row
    assert models["other"] not in {models["em"], models["abcd"]}  # σ decided generations 0 … 3
    assert lineage.branched_after == 3 and lineage.ancestors[0].name == "abcd"
    with RunStore(copy, create=False) as store:
        em, ours, theirs = (store.get_run(name).id for name in ("em", "abcd-after3", "other"))
        generation, mean = run_curve(store, ours, True)  # as the training curves figure reads it
        full = run_curve(store, em, True)
        own = run_curve(store, theirs, False)  # a row of its own: what it computed
    assert list(generation) == list(range(8)) and np.array_equal(mean, full[1])
    assert list(own[0]) == list(range(4, 8))


def test_abcd_with_the_papers_merges_from_generation_599_is_the_evolve_merge_preset():
    """The paper's case without its hours: αABCD keeps a snapshot after generation 599 (every
    100), and its continuation with PAPER_MERGES is the evolve-merge preset, config and label."""
    abcd, evolve_merge = PRESETS["abcd"], PRESETS["evolve-merge"]
    config, preset, warnings = continued_config(abcd, "abcd", 599, merge_at=PAPER_MERGES)
    assert config.to_dict() == evolve_merge.to_dict() and preset == "evolve-merge"
    assert warnings == ()
    assert same_until(abcd, evolve_merge, 599) and not same_until(abcd, evolve_merge, 600)
    # Another setting keeps the parent's label (the report stars it), and a shorter run drops
    # the merges it would not reach, saying so.
    _, preset, _ = continued_config(abcd, "abcd", 599, settings={"sigma_init": 0.05})
    assert preset == "abcd"
    config, _, warnings = continued_config(evolve_merge, "evolve-merge", 99, generations=900)
    assert config.merge_at == (600, 800) and "1000, 1200, 1400" in warnings[0]


@pytest.mark.parametrize(
    "arguments, fragments",
    [
        (["abcd", "--from-generation", "2"], ["kept no checkpoint of generation 2", "1 and 3"]),
        (["abcd", "--from-generation", "4"], ["after 4 generations is generation 3's"]),
        (["abcd", "--from-generation", "9"], ["the nearest kept: 7"]),
        (["em", "--from-generation", "5"], ["after generation 5", "--from-merge 2"]),
        (["abcd", "--from-generation", "3", "--merge-at", "3"], ["lie in 4 … 7"]),
        (["abcd", "--from-generation", "7"], ["larger than 8, got 8"]),
        (["abcd", "--from-generation", "1", "--set", "hidden=4,4"], ["cannot set hidden (--set)"]),
        (["abcd", "--from-generation", "3"], ["repeats its parent", "--merge-at"]),
        (["--from-generation", "3"], ["continues a RUN"]),
        (["abcd", "--from-merge", "1"], ["give no RUN"]),
        ([], ["--from-merge ID, or RUN and --from-generation G"]),
    ],
)
def test_a_refused_branch_leaves_the_database_byte_identical(pair, cli, arguments, fragments):
    before = digest(pair)
    refused = cli("branch", *arguments, "--executor", "serial", "--quiet", "--db", pair)
    assert_one_error_line(refused, *fragments)
    assert digest(pair) == before
