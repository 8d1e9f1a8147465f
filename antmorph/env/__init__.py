"""The AntBullet ant as dm_control environments, and the fast episode loop the ES uses.

>>> env = load()                      # standard body, walk task
>>> timestep = env.reset()
>>> timestep = env.step(np.zeros(8))
"""

from __future__ import annotations

import numpy as np
from dm_control.rl import control

from antmorph.env.fast import FastLoop, episode_streams
from antmorph.env.morphology import PORT_VERSION, Morphology
from antmorph.env.physics import CONTROL_TIMESTEP, JOINTS, N_SUBSTEPS, AntPhysics
from antmorph.env.tasks import MAX_STEPS, REWARD_TERMS, Distance, RewardTerms, Walk
from antmorph.errors import ConfigError

TASKS = {"walk": Walk, "distance": Distance}
"""walk: the training task (AntBullet reward); distance: progress only (novel-body score)."""

__all__ = [
    "CONTROL_TIMESTEP",
    "JOINTS",
    "MAX_STEPS",
    "N_SUBSTEPS",
    "REWARD_TERMS",
    "TASKS",
    "AntPhysics",
    "Distance",
    "FastLoop",
    "RewardTerms",
    "Walk",
    "episode_streams",
    "load",
    "make_task",
]


def make_task(task: str, seed: int | np.random.Generator | None = None) -> Walk:
    """A task by name, with its random stream."""
    try:
        return TASKS[task](random=seed)
    except KeyError:
        raise ConfigError(f"unknown task {task!r}; choose from {', '.join(TASKS)}") from None


def load(
    morphology: Morphology | None = None,
    task: str = "walk",
    seed: int | np.random.Generator | None = None,
    max_steps: int = MAX_STEPS,
    port_version: int = PORT_VERSION,
) -> control.Environment:
    """A dm_control Environment of the ant with the given ankle lengths (standard if None), on
    a version of the port (the latest if not given)."""
    physics = AntPhysics.from_morphology(morphology, port_version)
    # Half a step of slack: dm_control compares a float step limit, 16.5 / 0.0165 is not exact.
    time_limit = (max_steps - 0.5) * CONTROL_TIMESTEP
    return control.Environment(
        physics, make_task(task, seed), time_limit=time_limit, n_sub_steps=N_SUBSTEPS
    )
