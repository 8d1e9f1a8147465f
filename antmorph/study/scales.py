"""The three sizes of a study: ``paper`` (the paper exactly), ``medium`` (all 12 of Table 1's
models at a fraction of the budget) and ``quick`` (the pipeline end to end, 7 rows).

A scale fixes the ES budget (population, generations, episode length), the merge schedule of
Evolve & Merge (the paper's 600/800/1,000/1,200/1,400 of 1,600, scaled to the same fractions of
the run), the default seeds and models, and the evaluation protocol. Every other setting (σ, lr
and their decays, the network, the training protocol) stays the preset's. The figures behind the
choices (env steps per core-second on this machine, what learns at which size) are in
docs/study.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from antmorph.errors import ConfigError
from antmorph.evolution.evaluation import PAPER, QUICK, EvaluationProtocol, default_morphologies
from antmorph.evolution.presets import PAPER_MERGES

PAPER_GENERATIONS = 1600
TABLE_ONE_PRESETS = (
    "static",
    "small-static",
    "noisy-0.05",
    "noisy-0.1",
    "rules-500",
    "abc",
    "abcd",
    "evolve-merge",
)
"""Table 1's eight trained models; its four other rows are branches of evolve-merge."""

BRANCHED_MERGES = 4
"""The paper's 6,144, 3,072, 1,536 and 768-rule models: branches from the first four merges
(the fifth merge's 384 rules are the Evolve & Merge run itself)."""

STUDY_QUICK = EvaluationProtocol("study-quick", tuple(default_morphologies()), 3, 400)
"""The quick study's evaluation: the 31 bodies, 3 episodes each, as long as its training
episodes (400 steps): 93 episodes a model and seed, 37,200 steps at most."""


@dataclass(frozen=True)
class Scale:
    """What a study's runs are given, and what its numbers can and cannot show."""

    name: str
    popsize: int
    generations: int
    episode_steps: int
    seeds: int
    models: tuple[str, ...]
    protocol: EvaluationProtocol
    shows: str
    """What the scale runs, costs and can show: ``study create --help`` prints it."""

    @property
    def merge_at(self) -> tuple[int, ...]:
        """The paper's merge generations at the same fractions of this scale's run."""
        return tuple(round(g * self.generations / PAPER_GENERATIONS) for g in PAPER_MERGES)

    def settings(self) -> dict[str, int]:
        """The RunConfig fields a scale sets on every run (merges: only on models that merge)."""
        return {
            "popsize": self.popsize,
            "generations": self.generations,
            "episode_steps": self.episode_steps,
        }


PAPER_SCALE = Scale(
    "paper",
    500,
    PAPER_GENERATIONS,
    1000,
    5,
    TABLE_ONE_PRESETS,
    PAPER,
    "the paper's 1,600 generations of 500 × 1,000 steps, 12 models × 5 seeds, protocol paper "
    "(at most 1,800 core-hours here, a cluster's job): Table 1 and the figures as published",
)
MEDIUM_SCALE = Scale(
    "medium",
    64,
    320,
    500,
    5,
    TABLE_ONE_PRESETS,
    QUICK,
    "320 generations of 64 × 500 steps, all 12 models × 5 seeds, merges at "
    "120/160/200/240/280, protocol quick (`study plan`: at most 6.4 to 14 h on 2 cores, by the "
    "machine): the ant stands and starts to move; enough runs for the robustness tests, not the "
    "paper's gaits",
)
QUICK_SCALE = Scale(
    "quick",
    64,
    80,
    400,
    3,
    ("static", "abcd", "evolve-merge"),
    STUDY_QUICK,
    "80 generations of 64 × 400 steps, static, αABCD and Evolve & Merge with its 4 branches × 3 "
    "seeds, protocol study-quick (31 bodies × 3 episodes × 400 steps), about an hour on 2 cores "
    "(69.9 min measured; `study plan`: about 68 min): the whole pipeline and the first phase of "
    "learning (standing), not walking, so not the paper's findings",
)
SCALES = {scale.name: scale for scale in (PAPER_SCALE, MEDIUM_SCALE, QUICK_SCALE)}


def get_scale(name: str) -> Scale:
    try:
        return SCALES[name]
    except KeyError:
        raise ConfigError(f"unknown scale {name!r}; choose from {', '.join(SCALES)}") from None
