"""Policies from elsewhere (PPO, a hand-written controller, another paper's code), scored under
antmorph's evaluation protocols on the same bodies with the same episode seeds as its own runs.

Such a policy is stored as a run of its own with no training: no generations, no checkpoints,
only evaluation episodes (of "generation 0"). Its config is not a :class:`RunConfig` but

    {"external": IDENTITY, "name": NAME, "description": SOURCE}

``IDENTITY`` is the policy's content hash where antmorph can compute one (a policy file, a
``TrainedPolicy``: ``sha256:…``) and ``name:NAME`` otherwise (a Python callable). It is the
model's identity: the scores of one external policy under several seeds pool into one Table 1
row, labelled ``NAME (external)``, and never into a row of antmorph's models (whose configs
always name a ``model``). The name and the source (a file path, ``module:function``) label it
and decide nothing: one policy file scored under two names is one model, and one seed of it is
stored once.

A policy is anything with ``act(observation) -> action`` or a plain callable
``policy(observation) -> action``, optionally with ``reset(rng)``, called at the start of every
episode with that episode's network stream (:func:`antmorph.env.episode_streams`), and with
``takes_reward = True`` where it learns from reward: its ``act(observation, reward)`` then gets
the walk reward of the step that led to ``observation`` (None at an episode's first step); a
:class:`~antmorph.evolution.trained.TrainedPolicy` is one, and scores exactly as its run does.
Episodes play through :class:`~antmorph.evolution.episode.Episode`, the loop every antmorph
episode uses.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from antmorph.policies import PolicySpec
from antmorph.policies.spec import ACT_DIM

EXTERNAL = "external"
"""The config key that marks a policy from elsewhere."""


NOT_DECIDING = ("name",)
"""The key of an external config that labels and decides nothing (``description`` is the other)."""


def external_config(name: str, content: str | None = None, source: str = "") -> dict[str, Any]:
    """The stored config of an external policy (module docstring); ``content``: its hash."""
    identity = f"sha256:{content}" if content else f"name:{name}"
    return {EXTERNAL: identity, "name": name, "description": source}


def is_external(config: Any) -> bool:
    """Whether a stored config is an external policy's (not a RunConfig)."""
    return isinstance(config, dict) and EXTERNAL in config and "model" not in config


def external_name(config: dict[str, Any]) -> str:
    return str(config.get("name") or config[EXTERNAL])


def refuse(run: Any, doing: str) -> None:
    """A ValueError in one line when ``run`` (a RunInfo) holds an external policy's scores."""
    if is_external(run.config):
        raise ValueError(
            f"run {run.id} ({run.name}) holds the scores of an external policy "
            f"({external_name(run.config)}): it has no training to {doing}; score it again with "
            "`antmorph evaluate --policy ...` or antmorph.evaluate_policy"
        )


PLACEHOLDER_SPEC = PolicySpec.static(hidden=())
"""The spec an :class:`Episode` is built with before its network is swapped for the external
policy (the smallest static network; it is never run)."""


class ExternalNetwork:
    """An external policy behind the network interface that :class:`Episode` drives."""

    def __init__(self, policy: Any) -> None:
        act = getattr(policy, "act", None)
        if act is None and not callable(policy):
            raise TypeError(
                f"a policy needs act(observation) or to be callable; got {type(policy).__name__}"
            )
        self._act: Callable[..., Any] = act if act is not None else policy
        self._reset = getattr(policy, "reset", None)
        self.takes_reward = bool(getattr(policy, "takes_reward", False))
        self._reward: float | None = None

    def set_params(self, params: Any) -> None:
        """Nothing: an external policy carries its own parameters."""

    def reset(self, rng: np.random.Generator, training: bool) -> None:
        self._reward = None
        if self._reset is not None:
            self._reset(rng)

    def act(self, observation: np.ndarray) -> np.ndarray:
        if self.takes_reward:
            raw = self._act(observation.copy(), self._reward)
        else:
            raw = self._act(observation.copy())
        action = np.asarray(raw, dtype=np.float64)
        if action.shape != (ACT_DIM,):
            raise ValueError(
                f"the policy returned an action of shape {action.shape}; expected (8,)"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError(f"the policy returned a non-finite action: {action}")
        return action

    def learn(self, reward: float | None = None) -> None:
        """Nothing: a policy that learns does so inside its own ``act`` (one that takes reward
        gets this step's there)."""
        self._reward = reward
