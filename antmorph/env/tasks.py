"""The AntBullet walking task as dm_control Tasks: observation, reward terms, termination.

Everything follows pybullet's ``WalkerBaseBulletEnv.step`` and ``WalkerBase.calc_state``
(bulletphysics/bullet3, ``examples/pybullet/gym/pybullet_envs/``; docs/port.md). One pass over
the physics per control step (``after_step``) computes the observation and every reward term;
the dm_control methods only hand out what it computed, so ``Environment`` and the fast loop run
identical code.
"""

from __future__ import annotations

import collections
from typing import NamedTuple

import numpy as np
from dm_control.rl import control
from dm_env import specs

from antmorph.ant import ACT_DIM, OBS_DIM
from antmorph.env._kernels import measure
from antmorph.env.physics import CONTROL_TIMESTEP, FOOT_CONTACT_DISTANCE, AntPhysics

TARGET = (1000.0, 0.0)
"""Walk target, m: 1 km along +x, so progress means distance walked in +x."""

INITIAL_TORSO_HEIGHT = 0.75
"""Torso height at reset, m (the MJCF body position)."""

INITIAL_JOINT_NOISE = 0.1
"""Every joint starts at U(-0.1, 0.1) rad, as in pybullet's robot_specific_reset."""

ALIVE_HEIGHT = 0.26
"""Torso height below which the ant counts as fallen (alive = -1) and the episode ends, m."""

OBSERVATION_CLIP = 5.0
"""pybullet clips the whole observation to ±5."""

VELOCITY_SCALE = 0.3
"""Torso velocity in the observation is 0.3 x the yaw-rotated world velocity."""

ELECTRICITY_COST = -2.0
"""x mean |action x scaled joint speed|."""

STALL_TORQUE_COST = -0.1
"""x mean action², with the unclipped action."""

JOINTS_AT_LIMIT_COST = -0.1
"""per joint whose relative position exceeds 0.99 in magnitude."""

MAX_STEPS = 1000
"""gym's TimeLimit for AntBulletEnv-v0, in control steps."""

OBSERVATION_SIZE, ACTION_SIZE = OBS_DIM, ACT_DIM
"""The ant's interface, defined once on the ground floor (:mod:`antmorph.ant`)."""


class RewardTerms(NamedTuple):
    """pybullet's ``env.rewards``; the step reward of the walk task is their sum."""

    alive: float
    progress: float
    electricity: float
    joints_at_limit: float
    feet_collision: float


REWARD_TERMS = RewardTerms._fields


class Walk(control.Task):
    """AntBulletEnv-v0: walk towards (1000, 0); reward = alive + progress + costs."""

    def __init__(self, random: int | np.random.Generator | None = None) -> None:
        self.reseed(random)
        self.observation = np.zeros(OBSERVATION_SIZE)
        self.terms = np.zeros(len(RewardTerms._fields))
        self.alive = True
        self._constants_for: AntPhysics | None = None
        self._action = np.zeros(ACTION_SIZE)
        self._potential = 0.0
        self._feet_contact = np.zeros(4)
        self._start_angles: np.ndarray | None = None

    def reseed(self, random: int | np.random.Generator | None) -> None:
        """Use ``random`` (a seed or a Generator) for every draw of the following episodes."""
        if not isinstance(random, np.random.Generator):
            random = np.random.default_rng(random)
        self.random = random

    def start_from(self, joint_angles: np.ndarray | None) -> None:
        """Start the following episodes from these joint angles instead of random ones (to
        replay a recorded start, e.g. pybullet's reference trajectories); None undoes it."""
        self._start_angles = None if joint_angles is None else np.array(joint_angles, float)

    # -- episode -----------------------------------------------------------------------------

    def initialize_episode(self, physics: AntPhysics) -> None:
        """Torso at (0, 0, 0.75), upright and still; every joint at U(-0.1, 0.1) rad."""
        physics.reset()
        qpos = physics.data.qpos
        qpos[0:3] = (0.0, 0.0, INITIAL_TORSO_HEIGHT)
        qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        if self._start_angles is None:
            angles = self.random.uniform(-INITIAL_JOINT_NOISE, INITIAL_JOINT_NOISE, ACTION_SIZE)
        else:
            angles = self._start_angles
        physics.set_joint_angles(angles)
        physics.reset_ratchet()
        physics.after_reset()
        self._feet_contact[:] = 0.0
        self._action[:] = 0.0
        self._potential = self._potential_of(physics.centroid())
        self._measure(physics)
        self.terms[:] = 0.0

    def before_step(self, action, physics: AntPhysics) -> None:
        """Keep the raw action for the costs; the motors get it clipped to [-1, 1]."""
        self._action[:] = action
        np.clip(self._action, -1.0, 1.0, out=physics.views.ctrl)

    def after_step(self, physics: AntPhysics) -> None:
        """Observation and reward terms of the state the step reached (pybullet's order)."""
        self._measure(physics)

    def _measure(self, physics: AntPhysics) -> None:
        views = physics.views
        potential, self.alive = measure(
            views.qpos,
            views.qvel,
            views.xipos,
            views.xanchor,
            views.geom_xpos,
            views.geom_xmat,
            physics.kernel_index,
            self._kernel_constants(physics),
            self._action,
            self._feet_contact,
            self.observation,
            self.terms,
            self._potential,
        )
        self._potential = potential

    def _kernel_constants(self, physics: AntPhysics) -> np.ndarray:
        """The measure kernel's constants for this physics (built once per physics)."""
        if self._constants_for is not physics:
            self._constants = np.concatenate(
                [
                    physics.kernel_geometry(),
                    [
                        TARGET[0],
                        TARGET[1],
                        CONTROL_TIMESTEP,
                        INITIAL_TORSO_HEIGHT,
                        ALIVE_HEIGHT,
                        OBSERVATION_CLIP,
                        VELOCITY_SCALE,
                        ELECTRICITY_COST,
                        STALL_TORQUE_COST,
                        JOINTS_AT_LIMIT_COST,
                        FOOT_CONTACT_DISTANCE,
                        physics.n_centroid_points,
                    ],
                ]
            )
            self._constants_for = physics
        return self._constants

    @property
    def reward_terms(self) -> RewardTerms:
        """The last step's reward terms (alive, progress, electricity, limits, collision)."""
        return RewardTerms(*map(float, self.terms))

    @staticmethod
    def _potential_of(centroid: np.ndarray) -> float:
        distance = np.hypot(TARGET[0] - centroid[0], TARGET[1] - centroid[1])
        return -distance / CONTROL_TIMESTEP

    # -- dm_control interface ----------------------------------------------------------------

    def action_spec(self, physics: AntPhysics) -> specs.BoundedArray:
        return specs.BoundedArray(
            (ACTION_SIZE,), np.float64, -1.0, 1.0, name="torques (fraction of 250 N·m)"
        )

    def observation_spec(self, physics: AntPhysics) -> collections.OrderedDict:
        return collections.OrderedDict(
            state=specs.Array((OBSERVATION_SIZE,), np.float64, name="state")
        )

    def get_observation(self, physics: AntPhysics) -> collections.OrderedDict:
        return collections.OrderedDict(state=self.observation.copy())

    def get_reward(self, physics: AntPhysics) -> float:
        return float(self.terms.sum())

    def get_termination(self, physics: AntPhysics) -> float | None:
        return None if self.alive else 0.0


class Distance(Walk):
    """The novel-morphology score: progress only, so that staying alive earns nothing."""

    def get_reward(self, physics: AntPhysics) -> float:
        return float(self.terms[1])
