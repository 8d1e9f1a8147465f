"""The paper's models as named run configurations, and a demo that finishes in minutes.

Each is a :class:`~antmorph.evolution.config.RunConfig`; ``antmorph run --preset NAME`` starts
from one and options override single settings (``configure``).
"""

from __future__ import annotations

from typing import Any

from antmorph.errors import ConfigError
from antmorph.evolution.config import RunConfig
from antmorph.evolution.es import ESSettings
from antmorph.evolution.protocols import HML
from antmorph.policies.spec import SMALL_HIDDEN
from antmorph.text import shown

PAPER_MERGES = (600, 800, 1000, 1200, 1400)
"""Evolve & Merge: merge after 600 generations, then every 200 (12,288 → … → 384 rules)."""

PRESETS: dict[str, RunConfig] = {
    "static": RunConfig("static", description="plain static network 28-128-64-8 (12,288)"),
    "small-static": RunConfig(
        "static", hidden=SMALL_HIDDEN, description="small static network 28-32-16-8 (1,536)"
    ),
    "noisy-0.05": RunConfig(
        "static", input_noise=0.05, description="static, input noise N(0, 0.05) in training"
    ),
    "noisy-0.1": RunConfig(
        "static", input_noise=0.1, description="static, input noise N(0, 0.1) in training"
    ),
    "rules-500": RunConfig(
        "hebbian", n_rules=500, description="500 ABCD rules from the start, random assignment"
    ),
    "abc": RunConfig("abc", description="ABC rule (no D, no η) per connection (36,864)"),
    "abcd": RunConfig("hebbian", description="αABCD: one ABCD rule per connection (61,440)"),
    "evolve-merge": RunConfig(
        "hebbian",
        merge_at=PAPER_MERGES,
        description="Evolve & Merge: 12,288 ABCD rules, halved by K-Means at each merge",
    ),
    "demo": RunConfig(
        "hebbian",
        n_rules=1536,
        generations=30,
        es=ESSettings(popsize=40),
        episode_steps=300,
        merge_at=(10, 20),
        checkpoint_every=10,
        description="Evolve & Merge in miniature (1,536 → 768 → 384 rules), minutes on 2 cores",
    ),
}
"""The paper's models (Table 1; the 6,144 … 384-rule models are branches of evolve-merge's
merge events, `antmorph branch --from-merge`), and the demo. A description names no schedule
that an option can change (`--merge-at`, a study's scale): `show` would contradict it."""

PRESETS.update(
    {
        "modulated": RunConfig(
            "modulated",
            merge_at=PAPER_MERGES,
            description="reward-modulated ABCD rules (m = r − r̄), halved by K-Means at each "
            "merge as in Evolve & Merge",
        ),
        "recurrent": RunConfig(
            "recurrent",
            merge_at=PAPER_MERGES,
            description="ABCD rules on a recurrent first hidden layer (28,672 connections), "
            "halved by K-Means at each merge as in Evolve & Merge",
        ),
        **{
            f"{model}-demo": PRESETS["demo"].replace(
                model=model,
                description=f"{what} in miniature: the demo's settings (1,536 → 768 → 384 rules)",
            )
            for model, what in (
                ("modulated", "reward-modulated Evolve & Merge"),
                ("recurrent", "recurrent Evolve & Merge"),
            )
        },
    }
)
"""Models from the paper's future directions (docs/models.md): the same Evolve & Merge schedule
with reward-modulated rules and with a recurrent first hidden layer, and each at the demo's
scale. Their model names make them models of their own, never pooled with Table 1's rows."""

PRESETS.update(
    {
        f"{name}-{HML.name}": config.replace(
            training_protocol=HML.name,
            description=f"{config.description}; trained under the {HML.name} protocol",
        )
        for name, config in list(PRESETS.items())
    }
)
"""Every model also trained under HebbianMetaLearning's protocol (``static-hml`` …
``demo-hml``), so that a study can compare the two (docs/training.md). The protocol is the
run's ``training_protocol`` setting; these are the same configs with that one field changed."""


def parameter_counts(config: RunConfig) -> tuple[int, int]:
    """The genome's length at the start of a run of ``config`` and after its last merge (each
    merge halves the rule count, as ``loop`` does); equal for a network without merges."""
    spec = config.policy_spec(seed=0)  # the counts do not depend on the seed
    if spec.rule_width is None:
        return spec.num_params, spec.num_params
    n_rules = spec.n_rules
    assert n_rules is not None  # a network with rules (rule_width) has a count of them
    for _ in config.merge_at:
        n_rules = max(1, n_rules // 2)
    return spec.num_params, n_rules * spec.rule_width


def summaries() -> list[dict[str, Any]]:
    """Each preset as ``antmorph presets --json`` lists it and ``antmorph.presets()`` frames it,
    in the table's order (the paper's models first): its name, model, optimizer, description,
    parameter counts (:func:`parameter_counts`) and its config as a run stores it."""
    rows = []
    for name, config in PRESETS.items():
        start, end = parameter_counts(config)
        rows.append(
            {
                "preset": name,
                "model": config.model,
                "optimizer": config.optimizer,
                "description": config.description,
                "parameters": start,
                "parameters_after_merges": end,
                "config": config.to_dict(),
            }
        )
    return rows


def preset_of(config: RunConfig, prefer: str | None = None) -> str | None:
    """The preset ``config`` is, setting for setting (its description and how often it keeps
    snapshots decide nothing): ``prefer`` where that is one, else the first; ``None`` for a
    config that is no preset's. A branch from a generation whose changes make it another
    preset's model (αABCD with Evolve & Merge's merges) is labelled so."""
    same = [
        name
        for name, preset in PRESETS.items()
        if config.replace(checkpoint_every=preset.checkpoint_every) == preset
    ]
    return prefer if prefer in same else next(iter(same), None)


def get_preset(name: str) -> RunConfig:
    try:
        return PRESETS[name]
    except KeyError:
        known = ", ".join(PRESETS)
        raise ConfigError(f"unknown preset {shown(name)}; choose from {known}") from None
