"""Training-episode protocols: what one ES fitness evaluation is, apart from the network and body.

The paper does not spell out its training episode, and the two readings push evolution towards
different things, so the choice is a named, stored part of a run's configuration
(``RunConfig.training_protocol``):

``antbullet`` (the default)
    The paper read literally: fitness = the sum of every AntBullet reward term, and the episode
    is AntBulletEnv-v0's own, ending at the first fall (torso below 0.26 m) or at the time limit.
    Standing still earns +1 a step (the alive bonus), an easy optimum at small scale.
``hml``
    The training episode of the code the paper built on, enajx/HebbianMetaLearning
    ``fitness_functions.py`` @ ec65143 (docs/training.md cites every line): 40 zero-action steps
    first, with the network idle; fitness = progress only (distance walked); neither falls nor
    negative progress checked during the first 201 policy steps; after that the episode ends at
    a fall or after more than 30 consecutive steps of negative progress.

Evaluation never uses these: the paper's scores (standard body with the AntBullet reward, novel
bodies by distance) are the same for every model, whatever it was trained under, so that Table 1
rows stay comparable (:mod:`antmorph.evolution.evaluation`). The time
limit (``episode_steps``) counts every
control step, burn-in included, as gym's TimeLimit does in that code, and always ends the
episode: HML's grace period ignores it too, which only matters when the limit falls inside the
grace period (never at the paper's 1,000 steps).
"""

from __future__ import annotations

from dataclasses import dataclass

from antmorph.env import REWARD_TERMS, TASKS
from antmorph.errors import ConfigError

PROGRESS = REWARD_TERMS.index("progress")
"""Index of the progress term (the potential difference: distance walked in +x / 0.0165 s)."""


@dataclass(frozen=True)
class TrainingProtocol:
    """How a training episode runs and what its fitness sums.

    Counting: a *policy step* is a control step in which the network acts; burn-in steps are not
    policy steps. ``fall_grace_steps = G`` means falls and negative progress are first checked on
    policy step G + 1.
    """

    name: str
    task: str  # the fitness: "walk" sums every AntBullet term, "distance" progress only
    burn_in_steps: int = 0  # zero-action control steps after the reset, before the policy acts
    learn_during_burn_in: bool = False  # the network sees the burn-in and learns from it
    fall_grace_steps: int = 0  # policy steps at the start in which a fall does not end it
    negative_progress_limit: int | None = None  # end after MORE than this many steps of
    #   negative progress in a row (counted once the grace period is over); None: never
    description: str = ""

    def __post_init__(self) -> None:
        checks = [
            (self.task in TASKS, f"unknown task {self.task!r}; choose from {', '.join(TASKS)}"),
            (self.burn_in_steps >= 0, "burn_in_steps must be at least 0"),
            (self.fall_grace_steps >= 0, "fall_grace_steps must be at least 0"),
            (
                self.negative_progress_limit is None or self.negative_progress_limit >= 0,
                "negative_progress_limit must be at least 0 or None",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)


ANTBULLET = TrainingProtocol(
    "antbullet",
    task="walk",
    description="AntBulletEnv-v0 as it is: every reward term summed, the episode ends at a fall",
)

HML_BURN_IN_STEPS = 40
"""``for _ in range(40): env.step(zeros)`` (fitness_functions.py:131-135): the ant settles."""

HML_GRACE_STEPS = 201
"""Stops are checked ``if t > 200`` with t = 0 at the first policy step (lines 144, 187, 199):
policy steps 1 … 201 go unchecked."""

HML_NEGATIVE_PROGRESS_LIMIT = 30
"""``neg_count > 30`` (lines 188-189): the 31st step of negative progress in a row ends it."""

HML = TrainingProtocol(
    "hml",
    task="distance",
    burn_in_steps=HML_BURN_IN_STEPS,
    learn_during_burn_in=False,
    fall_grace_steps=HML_GRACE_STEPS,
    negative_progress_limit=HML_NEGATIVE_PROGRESS_LIMIT,
    description="HebbianMetaLearning's: 40 still steps, progress only, falls ignored for 201 "
    "steps, then a stop at a fall or after 30 steps of negative progress",
)

PROTOCOLS: dict[str, TrainingProtocol] = {p.name: p for p in (ANTBULLET, HML)}
"""The named protocols; ``RunConfig.training_protocol`` stores one of these names."""


def get_protocol(name: str) -> TrainingProtocol:
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise ConfigError(
            f"unknown training protocol {name!r}; choose from {', '.join(PROTOCOLS)}"
        ) from None
