"""The library's refusals, called from Python: a ConfigError (so still a ValueError, as code that
caught antmorph's ValueError expects) that names a parameter as Python spells it (``merge_at``,
not ``--merge-at``), while the command line renders the same error in its own spelling; and an
internal invariant stays a plain ValueError, which the command line shows as the bug it is."""

from __future__ import annotations

import numpy as np
import pytest

from antmorph.errors import AntmorphError, ConfigError, command_line_spelling
from antmorph.evolution.evaluation import resolve_protocol
from antmorph.evolution.loop import continued_config
from antmorph.evolution.presets import get_preset
from antmorph.policies.merge import merge
from antmorph.render.recording import frame_steps
from antmorph.report.primary import parse_primaries
from antmorph.study.scales import get_scale

CLI = command_line_spelling({"settings": "--set"})


def refusal(call) -> ConfigError:
    with pytest.raises(ConfigError) as caught:
        call()
    assert isinstance(caught.value, ValueError)
    return caught.value


def test_a_branch_outside_its_generations_names_merge_at_and_generations_as_python_does():
    parent = get_preset("demo")
    outside = refusal(lambda: continued_config(parent, "demo", 2, generations=6, merge_at=(9,)))
    assert str(outside).startswith("merge_at 9: the branch continues after generation 2")
    assert "--" not in str(outside)
    assert outside.message(CLI).startswith("--merge-at 9: the branch continues")
    short = refusal(lambda: continued_config(parent, "demo", 4, generations=3))
    assert "; generations, a count, must be larger than 5, got 3" in str(short)
    assert "; --generations, a count" in short.message(CLI)
    kept = refusal(lambda: continued_config(parent, "demo", 2, settings={"n_rules": 4}))
    assert str(kept).startswith("a branch cannot set n_rules (settings): ")
    assert kept.message(CLI).startswith("a branch cannot set n_rules (--set): ")
    assert "generations and merge_at give its length" in str(kept)


def test_options_of_evaluation_rendering_and_a_study_read_as_their_python_parameters():
    protocol = refusal(lambda: resolve_protocol(None, "no-such-protocol"))
    assert "(or define one with morphologies/episodes/episode_steps)" in str(protocol)
    assert "--morphologies/--episodes/--episode-steps)" in protocol.message(CLI)
    every = refusal(lambda: frame_steps(100, 0))
    assert str(every) == "every must be at least 1, got 0"
    assert every.message(CLI) == "--every must be at least 1, got 0"
    primary = refusal(lambda: parse_primaries("abcd>static"))
    assert str(primary).startswith("primary: 'abcd>static' is not A>B:METRIC")
    assert primary.message(CLI).startswith("--primary: 'abcd>static'")


def test_a_study_plan_names_its_options_as_create_study_takes_them():
    from antmorph.study.plan import build_plan

    scale = get_scale("quick")
    plan = dict(seeds=[0], models=["abcd"], protocol=scale.protocol)
    both = refusal(
        lambda: build_plan("s", scale, **plan, overrides={"popsize": 8}, grid={"popsize": [8, 16]})
    )
    assert str(both) == "popsize is both in settings and in grid: give it once"
    assert both.message(CLI) == "popsize is both in --set and in --grid: give it once"
    merges = refusal(lambda: build_plan("s", scale, **plan, grid={"merge_at": [(1,), (2,)]}))
    assert str(merges).startswith("grid merge_at: use merge_at (it applies")


def test_the_errors_a_user_fixes_are_config_errors_and_a_dead_worker_an_antmorph_error():
    from antmorph.evolution.external import PolicyError
    from antmorph.exec import WorkerDeathError
    from antmorph.render.backend import BackendError
    from antmorph.render.viewer import NoDisplayError

    for user_error in (PolicyError, BackendError, NoDisplayError):
        assert issubclass(user_error, ConfigError) and issubclass(user_error, ValueError)
    assert issubclass(WorkerDeathError, AntmorphError)
    assert issubclass(WorkerDeathError, RuntimeError)
    assert not issubclass(WorkerDeathError, ValueError)


def test_a_damaged_stored_protocol_is_a_damaged_record_not_int_s_value_error(tmp_path):
    """A hand-edited definition (``"ten"`` episodes) made int() raise a bare ValueError, which
    only the command line's blanket ValueError mapping turned into one line."""
    from antmorph.store import DamagedRecordError, RunStore

    good = resolve_protocol(None, "quick").definition
    damaged = {"ten": {**good, "episodes": "ten"}, "bodiless": {"episodes": 1, "max_steps": 10}}
    for name, problem in (("ten", "'ten'"), ("bodiless", "'bodies' missing")):
        with RunStore(tmp_path / f"{name}.db") as store:
            store.define_protocol(name, damaged[name])
            with pytest.raises(DamagedRecordError, match=f"protocol {name!r} in ") as caught:
                resolve_protocol(store, name)
        assert problem in str(caught.value)
        assert not isinstance(caught.value, ValueError)


def test_an_internal_invariant_stays_a_plain_value_error():
    """merge() takes the rule table antmorph decoded itself: a 1-D one is antmorph's bug, and
    must not read as the caller's mistake."""
    with pytest.raises(ValueError, match="the rule table must be 2-D") as caught:
        merge(np.zeros(6), np.zeros(6, dtype=np.int64), 2, seed=0)
    assert not isinstance(caught.value, AntmorphError)
