"""The ant as a Gymnasium environment: ``gymnasium.make("antmorph/AntBullet-v0", ...)``.

>>> import antmorph, gymnasium
>>> env = gymnasium.make("antmorph/AntBullet-v0", morphology="FL-0.35", max_episode_steps=1000)
>>> observation, info = env.reset(seed=7)

It runs the very code antmorph's own episodes run (``AntPhysics``, the task, ``FastLoop``), and
splits a reset seed as they do (``episode_streams``), so that ``reset(seed=s)`` with a policy
reset on ``episode_streams(s)[1]`` (``policy.reset(s)``) replays antmorph's episode ``s`` bit for
bit; a stored evaluation episode's ``s`` and the arguments of ``make`` are
``db.replay(run, body=..., episode=...).seed`` and ``.env_kwargs`` (docs/api.md). The spaces are
pybullet's AntBulletEnv-v0's, in float64: the port computes float64 observations, and float32
would round what the policy sees, so the replay would no longer be exact. The observation
bounds stay pybullet's (-inf, inf), although every value is clipped to ±5; Gymnasium's
``check_env`` warns about those two infinite bounds and nothing else. Gymnasium's TimeLimit
(``max_episode_steps``, 1,000 by default as in gym) truncates; the environment terminates only
when the ant falls.
"""

from __future__ import annotations

import sys

import gymnasium
import mujoco
import numpy as np

from antmorph.env import REWARD_TERMS, AntPhysics, FastLoop, episode_streams, make_task
from antmorph.env.morphology import PORT_VERSION, Morphology, by_name, standard
from antmorph.env.physics import CONTROL_TIMESTEP
from antmorph.env.tasks import ACTION_SIZE, OBSERVATION_SIZE
from antmorph.errors import ConfigError

NO_STEP_LIMIT = sys.maxsize
"""FastLoop's own step limit, never reached: Gymnasium's TimeLimit decides truncation."""

EPISODE_SEEDS = 2**63
"""A reset without a seed draws its episode seed from [0, 2**63) with the env's generator."""

RENDER_SIZE = (480, 640)
"""Height, width of an ``rgb_array`` frame, pixels."""

CAMERA = {"distance": 3.5, "elevation": -20.0, "azimuth": 90.0}
"""The ``rgb_array`` camera follows the torso from the side (the ant walks along +x)."""


class AntBulletEnv(gymnasium.Env):
    """pybullet's AntBulletEnv-v0 on antmorph's MuJoCo port, on any body and port version.

    ``morphology``: a body name (``"standard"``, ``"FL-0.35"``, ``"0.4/0.4/0.38/0.4"``) or a
    ``Morphology``; ``port_version``: the port's dynamics (the latest by default); ``task``:
    ``"walk"`` (reward = every AntBullet term summed, the training reward) or ``"distance"``
    (progress only, the novel-body score); ``render_mode``: None or ``"rgb_array"``, which needs
    ``MUJOCO_GL=egl`` or ``osmesa`` in the environment before ``antmorph`` or ``mujoco`` is
    imported (antmorph sets ``MUJOCO_GL=disable`` otherwise).

    Actions outside [-1, 1] are neither clipped nor rejected, as in pybullet: the motors get the
    action clipped, the electricity and stall-torque costs see it as given (``Walk.before_step``);
    an action of another shape than (8,) is refused. ``info`` of a step holds the step's
    reward terms by name (``antmorph.env.REWARD_TERMS``) and as a float64 array ``"terms"`` in
    that order; a reset's ``info`` holds its ``"episode_seed"``. antmorph scores an episode by
    summing each term over the steps and then the totals (``totals += info["terms"]``, then
    ``totals.sum()``, or ``totals[1]`` for distance): the sum of the step rewards is the same
    number up to rounding in the last bits.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1.0 / CONTROL_TIMESTEP}

    def __init__(
        self,
        morphology: str | Morphology | None = None,
        port_version: int = PORT_VERSION,
        task: str = "walk",
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = ", ".join(self.metadata["render_modes"])
            raise ConfigError(f"unknown render_mode {render_mode!r}; choose None or {modes}")
        self.morphology = _morphology(morphology)
        self.port_version = port_version
        self.task = task
        self.render_mode = render_mode
        physics = AntPhysics.from_morphology(self.morphology, port_version)
        self.loop = FastLoop(physics, make_task(task), NO_STEP_LIMIT)
        self.observation_space = gymnasium.spaces.Box(
            -np.inf, np.inf, (OBSERVATION_SIZE,), np.float64
        )
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float64)
        self._started = False
        self._renderer = self._camera = None
        if render_mode == "rgb_array":
            self._renderer, self._camera = _renderer(physics)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: with ``seed`` its body draws are ``episode_streams(seed)[0]``'s;
        without, the episode seed is drawn from the env's generator (``np_random``), so that
        resets differ and the whole sequence follows from the last seeded reset."""
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(EPISODE_SEEDS))
        observation = self.loop.reset(episode_streams(seed)[0])
        self._started = True
        return observation.copy(), {"episode_seed": seed}

    def step(self, action):
        """One control step (4 physics substeps, 0.0165 s); terminated when the ant fell."""
        if not self._started:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        try:
            shape = np.shape(action)
        except ValueError:  # a ragged sequence has no shape
            raise ConfigError(f"expected an action of shape (8,), got {action!r}") from None
        if shape != self.action_space.shape:
            raise ConfigError(f"expected an action of shape (8,), got shape {shape}")
        loop = self.loop
        observation, terms, _ = loop.step(action)
        info = dict(zip(REWARD_TERMS, map(float, terms)))
        info["terms"] = terms.copy()
        reward = loop.task.get_reward(loop.physics)
        return observation.copy(), reward, not loop.task.alive, False, info

    def render(self):
        """The current state seen from the side, (height, width, 3) uint8, in ``rgb_array``."""
        if self._renderer is None:
            return None
        self._renderer.update_scene(self.loop.physics.data.ptr, self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _morphology(morphology: str | Morphology | None) -> Morphology:
    if morphology is None:
        return standard()
    if isinstance(morphology, Morphology):
        return morphology
    if isinstance(morphology, str):
        return by_name(morphology)
    raise TypeError(f"morphology must be a body name or a Morphology, got {morphology!r}")


def _renderer(physics: AntPhysics) -> tuple[mujoco.Renderer, mujoco.MjvCamera]:
    """mujoco.Renderer on the physics' model with a camera tracking the torso."""
    height, width = RENDER_SIZE
    try:
        renderer = mujoco.Renderer(physics.model.ptr, height, width)
    except Exception as error:
        raise RuntimeError(
            f"render_mode='rgb_array' cannot render here ({type(error).__name__}: {error}); "
            "set MUJOCO_GL=egl or MUJOCO_GL=osmesa before importing antmorph or mujoco"
        ) from None
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = mujoco.mj_name2id(physics.model.ptr, mujoco.mjtObj.mjOBJ_BODY, "torso")
    camera.distance, camera.elevation, camera.azimuth = (
        CAMERA["distance"],
        CAMERA["elevation"],
        CAMERA["azimuth"],
    )
    return renderer, camera
