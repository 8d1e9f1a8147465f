"""`antmorph run --set NAME=VALUE` and `--config FILE.toml` for any RunConfig field, checked;
presets cut short; precedence preset < config file < options and --set."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from conftest import assert_one_error_line, digest, invoke

from antmorph.cli.options import read_config_file, run_config
from antmorph.evolution.config import RunConfig
from antmorph.evolution.presets import get_preset
from antmorph.evolution.settings import parse_setting, setting_names

SMALL = ["--popsize", "2", "--episode-steps", "20", "--executor", "serial", "--quiet"]


def antmorph(*args: str):
    """``antmorph ARGS`` in this process (tests/conftest.py's ``invoke``)."""
    return invoke(*args)


def stored_run(db: Path) -> tuple[dict, int, str, str]:
    with sqlite3.connect(db) as connection:
        config, seed, name, preset = connection.execute(
            "SELECT config, seed, name, preset FROM runs ORDER BY id DESC"
        ).fetchone()
    return json.loads(config), seed, name, preset


def one_error_line(result) -> str:
    return assert_one_error_line(result)


def test_preset_then_config_file_then_options_and_set(tmp_path):
    settings = tmp_path / "run.toml"
    settings.write_text(
        'preset = "demo"\nseed = 7\nname = "from-file"\n'
        "generations = 3\npopsize = 4\nn_rules = 32\nsigma_init = 0.2\n"
        'hidden = [16, 8]\nmerge_at = "2"\n'
    )
    db = tmp_path / "runs.db"
    result = antmorph(
        "run",
        "--config",
        str(settings),
        "--set",
        "sigma_init=0.05",
        "--popsize",
        "2",
        "--set",
        "fresh_es_at_merge=true",
        "--set",
        "init_std=0.05",
        "--episode-steps",
        "20",
        "--executor",
        "serial",
        "--quiet",
        "--db",
        str(db),
    )
    assert result.exit_code == 0, result.stderr
    config, seed, name, preset = stored_run(db)
    assert (seed, name, preset) == (7, "from-file", "demo")
    expected = get_preset("demo").replace(
        generations=3,
        popsize=2,
        episode_steps=20,
        n_rules=32,
        sigma_init=0.05,
        hidden=(16, 8),
        merge_at=(2,),
        fresh_es_at_merge=True,
        init_std=0.05,
    )
    assert config == expected.to_dict()
    with sqlite3.connect(db) as connection:
        rules = [r for (r,) in connection.execute("SELECT rule_count FROM generations")]
    assert rules == [32, 32, 16]  # the merge after generation 2 halves the 32 rules


def test_a_preset_cut_short_drops_its_later_merges_with_a_warning(tmp_path):
    db = tmp_path / "runs.db"
    result = antmorph(
        "run", "--preset", "evolve-merge", "--generations", "2", *SMALL, "--db", str(db)
    )
    assert result.exit_code == 0, result.stderr
    warning = [line for line in result.stderr.splitlines() if "warning: " in line]
    assert len(warning) == 1 and "600, 800, 1000, 1200, 1400" in warning[0], result.stderr
    config, *_ = stored_run(db)
    assert config["merge_at"] == [] and config["generations"] == 2


def test_no_preset_description_names_a_schedule_that_options_change():
    """Before: a medium-scale Evolve & Merge run, merging after generations 119 … 279, was
    described by `show` as '12,288 rules halved at 600/800/1,000/1,200/1,400'."""
    from antmorph.evolution.presets import PRESETS

    for name, config in PRESETS.items():
        for generation in (*config.merge_at, config.generations):
            for written in (str(generation), f"{generation:,}"):
                assert written not in config.description.split("(")[0], (name, written)


def test_an_explicit_merge_outside_the_run_stays_an_error():
    for explicit, settings in (({"merge_at": (5,)}, {}), ({}, {"merge_at": (600,)})):
        with pytest.raises(ValueError, match="inside the run"):
            run_config("evolve-merge", None, {"generations": 5, **explicit}, settings)
    kept, _, _ = run_config("evolve-merge", None, {"generations": 900}, {}, warn=lambda m: None)
    assert kept.merge_at == (600, 800)


def test_bad_settings_are_one_line_that_says_what_is_valid(tmp_path):
    db = tmp_path / "runs.db"
    unknown = one_error_line(antmorph("run", "--set", "sigma=0.05", "--db", str(db)))
    assert all(name in unknown for name in setting_names()), unknown
    wrong_type = tmp_path / "wrong.toml"
    wrong_type.write_text('n_rules = "many"\n')
    line = one_error_line(antmorph("run", "--config", str(wrong_type), "--db", str(db)))
    assert "n_rules" in line and "an integer or none" in line
    broken = tmp_path / "broken.toml"
    broken.write_text("generations = = 3\n")
    assert "not valid TOML" in one_error_line(antmorph("run", "--config", str(broken)))
    assert not db.exists()


@pytest.mark.parametrize(
    "text, message",
    [
        ("sigmainit=1", "did you mean sigma_init?"),
        ("n_rules=1.5", "an integer or none"),
        ("hidden=64,x", "integers like 64,32"),
        ("sigma_init=nan", "a number"),
        ("fresh_es_at_merge=maybe", "true or false"),
        ("merge_at=800,600", "did you mean 600,800?"),
        ("no-equals-sign", "NAME=VALUE"),
    ],
)
def test_each_bad_setting_names_the_fix(text, message):
    from click.testing import CliRunner

    from antmorph.cli import main

    result = CliRunner().invoke(main, ["run", "--set", text, "--db", "/nonexistent/x.db"])
    assert result.exit_code == 1
    assert message in result.output and result.output.count("\n") == 1, result.output


def test_every_field_is_settable_from_text_so_new_fields_work_unchanged():
    """Whatever fields RunConfig and its ES settings have (others add some), their values
    round-trip as text, by the flat names the stored config uses."""
    config = get_preset("evolve-merge").replace(n_rules=768, description="d")
    for name in setting_names():
        value = config.setting(name)
        if isinstance(value, tuple):
            text = ",".join(map(str, value)) or "none"
        elif isinstance(value, bool):
            text = str(value).lower()
        else:
            text = "none" if value is None else str(value)
        assert parse_setting(name, text) == value, name
    assert parse_setting("n_rules", "none") is None
    assert parse_setting("merge_at", "none") == ()
    with pytest.raises(ValueError, match="is empty"):  # `none` says no merges; "" says nothing
        parse_setting("merge_at", "")


def test_config_files_are_checked_like_set(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('preset = "abc"\nseed = 3\nhidden = [32, 16]\nsigma_init = 1\n')
    settings, extra = read_config_file(path)
    assert settings == {"hidden": (32, 16), "sigma_init": 1.0}
    assert extra == {"preset": "abc", "seed": 3}
    for text, message in [
        ("[es]\nsigma_init = 0.1\n", "is a table"),
        ("seed = -1\n", "seed must be"),
        ("seed = true\n", "an integer"),
        ("colour = 3\n", "unknown setting 'colour'"),
        ("n_rules = 1.5\n", "an integer or none"),
        ("merge_at = [800, 600]\n", "did you mean 600,800?"),
    ]:
        path.write_text(text)
        with pytest.raises(ValueError, match=message.replace("?", r"\?").replace("[", r"\[")):
            read_config_file(path)


def test_an_option_and_a_set_of_the_same_setting_must_agree():
    with pytest.raises(ValueError, match="given twice"):
        run_config("demo", None, {"generations": 5}, {"generations": 6})
    same, _, _ = run_config("demo", None, {"generations": 5}, {"generations": 5}, warn=print)
    assert same.generations == 5


def test_help_documents_set_config_and_merge_at_none():
    help_text = " ".join(antmorph("run", "--help").stdout.split())
    for words in ("--set NAME=VALUE", "--config", "`none` for no merges", "--log-format"):
        assert words in help_text, words


def test_stored_configs_and_their_hashes_do_not_change():
    """--set builds the same RunConfig as before, so old runs' configs load and hash alike."""
    from antmorph.store import config_hash

    preset = get_preset("demo")
    via_set, _, _ = run_config("demo", None, {}, {"popsize": preset.es.popsize})
    assert via_set == preset
    assert config_hash(via_set.to_dict()) == config_hash(preset.to_dict())
    assert RunConfig.from_dict(json.loads(json.dumps(preset.to_dict()))) == preset


@pytest.mark.parametrize("name", ["schema1", "schema3", "schema4"])
def test_the_canonical_form_is_the_stored_form_of_every_release(name):
    """A config keeps its ES settings as one value (``config.es``) but stores them flat, in the
    order older releases wrote: every config those releases stored (tests/data) reads back and
    writes out as the same JSON text, so its stored hash is its hash."""
    import sqlite3

    from antmorph.store import config_hash

    path = Path(__file__).parent / "data" / f"{name}.sqlite"
    with sqlite3.connect(f"file:{path}?mode=ro&immutable=1", uri=True) as connection:
        rows = connection.execute("SELECT config, config_hash FROM runs").fetchall()
    assert rows
    for text, stored_hash in rows:
        stored = json.loads(text)
        config = RunConfig.from_dict(stored)
        written = config.to_dict()
        # settings newer than the file read as what that release did: port version 1, the
        # AntBullet training protocol
        for setting, implied in (("port_version", 1), ("training_protocol", "antbullet")):
            if setting not in stored:
                assert written.pop(setting) == implied
        assert json.dumps(written) == text
        assert config_hash(written) == stored_hash


@pytest.mark.parametrize(
    "preset, setting, models",
    [
        ("small-static", "n_rules=16", "hebbian, modulated, recurrent"),
        ("abc", "n_rules=16", "hebbian, modulated, recurrent"),
        ("demo", "input_noise=0.1", "static"),
        ("small-static", "fresh_es_at_merge=true", "hebbian, abc, modulated, recurrent"),
    ],
)
def test_a_setting_the_model_never_reads_is_refused_everywhere(
    trained_copy, tmp_path, preset, setting, models
):
    """Before: ``--set n_rules=1536`` on a static run was stored and hashed as if it changed
    the run, and changed nothing. Refused from ``run --set``, a ``--config`` file,
    ``Client.train`` and ``study create --set``, naming the models it applies to; the database
    unchanged."""
    from antmorph import open as open_database

    name, value = setting.split("=")
    kind = get_preset(preset).model
    before = digest(trained_copy)
    line = f"{name}={value if name != 'fresh_es_at_merge' else 'True'} has no effect on model "
    refused = antmorph_cli("run", "--preset", preset, "--set", setting, *SMALL, trained_copy)
    assert_one_error_line(refused, line + kind, f"it applies to {models}")
    config_file = tmp_path / "run.toml"
    config_file.write_text(f"{name} = {value}\n")
    refused = antmorph_cli("run", "--preset", preset, "--config", config_file, *SMALL, trained_copy)
    assert_one_error_line(refused, line + kind, f"it applies to {models}")
    study = ("study", "create", "s", "--models", preset, "--scale", "quick", "--set", setting)
    assert_one_error_line(antmorph_cli(*study, trained_copy), f"model {preset}: {line}{kind}")
    typed = parse_setting(name, value)
    with (
        open_database(trained_copy, write=True) as db,
        pytest.raises(ValueError, match=f"it applies to {models}"),
    ):
        db.train(preset, executor="serial", generations=2, popsize=2, merge_at=(), **{name: typed})
    assert digest(trained_copy) == before


def test_a_stored_config_with_a_setting_that_has_no_effect_still_loads():
    """Runs stored before the check keep loading, under their hash; the presets pass it."""
    from antmorph.evolution.config import check_effective
    from antmorph.evolution.presets import PRESETS
    from antmorph.store import config_hash

    stored = get_preset("small-static").to_dict() | {"n_rules": 16}
    config = RunConfig.from_dict(stored)
    assert config.n_rules == 16 and config_hash(config.to_dict()) == config_hash(stored)
    for preset in PRESETS.values():
        assert check_effective(preset) is preset
    with pytest.raises(ValueError, match="has no effect on model static"):
        check_effective(config)


def antmorph_cli(*args):
    """``antmorph ARGS --db DB`` in this process, the database last."""
    *command, db = args
    return invoke(*command, "--db", db)
