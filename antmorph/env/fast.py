"""The episode loop the ES runs: dm_control's Physics and Task, without the Environment.

``control.Environment.step`` wraps every step in a ``dm_env.TimeStep`` with an OrderedDict
observation. A rollout needs none of that; it needs the flat observation, the reward terms
and whether the episode ended. ``FastLoop`` calls the same task and physics methods in the
same order and hands out the task's own arrays (no copies): read them before the next step.
"""

from __future__ import annotations

import numpy as np

from antmorph.env.physics import N_SUBSTEPS, AntPhysics
from antmorph.env.tasks import MAX_STEPS, Walk


def episode_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The two independent random streams of an episode seed: (the body's initial joint angles,
    the network's initial weights and input noise). Every antmorph episode splits its seed so;
    the Gymnasium environment's ``reset(seed=s)`` takes the first and a trained policy's
    ``reset(s)`` the second, so the two together replay antmorph's episode ``s``."""
    body, network = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(body), np.random.default_rng(network)


class FastLoop:
    """Reset and step one physics/task pair with no per-step allocation beyond the terms."""

    def __init__(self, physics: AntPhysics, task: Walk, max_steps: int = MAX_STEPS) -> None:
        self.physics = physics
        self.task = task
        self.max_steps = max_steps
        self.steps = 0

    def reset(self, random: int | np.random.Generator | None = None) -> np.ndarray:
        """Start an episode (reseeding the task if ``random`` is given); the first observation."""
        if random is not None:
            self.task.reseed(random)
        self.task.initialize_episode(self.physics)
        self.steps = 0
        return self.task.observation

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """One control step: (observation, reward terms in ``REWARD_TERMS`` order, over)."""
        task, physics = self.task, self.physics
        task.before_step(action, physics)
        physics.step(N_SUBSTEPS)
        task.after_step(physics)
        self.steps += 1
        return task.observation, task.terms, not task.alive or self.steps >= self.max_steps
