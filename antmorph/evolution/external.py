"""Policies from elsewhere (PPO, a hand-written controller, another paper's code), scored under
antmorph's evaluation protocols on the same bodies with the same episode seeds as its own runs.

Such a policy is stored as a run of its own with no training: no generations, no checkpoints,
only evaluation episodes (of "generation 0"). Its config is not a :class:`RunConfig` but

    {"external": IDENTITY, "name": NAME, "description": SOURCE[, "port_version": PORT]}

``IDENTITY`` says which policy it is: its content hash where antmorph can compute one (a policy
file, a ``TrainedPolicy``: ``sha256:…``), where it is imported from for a function named on the
command line (``function:MODULE:FUNCTION``), and ``name:NAME`` otherwise (a Python object: the
name is the user's word that it is the same policy). ``PORT`` is the port version its episodes
were played on, stored only when it is not 2 (:data:`UNRECORDED_PORT`). Identity and port
together are the model (:func:`identity`): the scores of one external policy under several seeds
pool into one Table 1 row, labelled ``NAME (external)``, and never into a row of antmorph's
models (whose configs always name a ``model``); one genome played on port 1 and on port 2 is two
models, as two runs of those ports are. The name and the source (a file path,
``module:function``) label it and decide nothing: one policy file scored under two names is one
model, and one seed of it is stored once.

antmorph 0.5 and 0.6 stored neither the port nor a function's module: a row they stored reads as
port 2 (where they played every function, and every file of a port-2 run), and a row of theirs
named ``name:NAME`` whose source is ``MODULE:FUNCTION`` is that function's (:func:`identity`), so
scoring the same policy again finds it.

A policy is anything with ``act(observation) -> action`` or a plain callable
``policy(observation) -> action``, optionally with ``reset(seed)``, called at the start of every
episode with that episode's seed, the one the Gymnasium environment is reset with to replay it
(``env.reset(seed=seed)``; ``antmorph.env.episode_streams(seed)[1]`` is the episode's network
stream, for a policy that draws), and with ``takes_reward = True`` where it learns from reward:
its ``act(observation, reward)`` then gets the walk reward of the step that led to
``observation`` (None at an episode's first step); a
:class:`~antmorph.evolution.trained.TrainedPolicy` is one, and scores exactly as its run does.
Up to antmorph 0.7 a policy's reset was ``reset(rng)``, handed the network stream itself; a
reset whose parameter is named ``rng`` (or annotated ``numpy.random.Generator``) is still handed
it, so its stored scores stay what they were, with a DeprecationWarning (:func:`takes_stream`).
Episodes play through :class:`~antmorph.evolution.episode.Episode`, the loop every antmorph
episode uses. Whatever the policy raises, or an action that is not 8 finite numbers, is a
:class:`PolicyError`: one line, the policy's own exception chained to it.
"""

from __future__ import annotations

import inspect
import re
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from antmorph.errors import ConfigError
from antmorph.policies import PolicySpec
from antmorph.policies.spec import ACT_DIM
from antmorph.text import shown

EXTERNAL = "external"
"""The config key that marks a policy from elsewhere."""

PORT = "port_version"
"""The config key of the port version its episodes were played on, where it is not 2."""

UNRECORDED_PORT = 2
"""The port of an external row that stores none: every row of antmorph 0.5 and 0.6 (which played
every function, and every file of a port-2 run, there) and every later one of port 2, whose
config, hash and model id stay what 0.6 stored."""

NOT_DECIDING = ("name",)
"""The key of an external config that labels and decides nothing (``description`` is the other)."""

_FUNCTION = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")
"""``module:function`` as ``evaluate --policy`` takes it (and as 0.5 and 0.6 kept it as the
source of a function's row)."""


class PolicyError(ConfigError):
    """An external policy failed while it played: it raised (its exception is the cause), or
    returned something that is not 8 finite numbers. A ConfigError: the user's to fix, one
    line."""


def function_identity(source: str) -> str:
    """The identity of the function ``module:function`` (``evaluate --policy mypolicies:walk``)."""
    return f"function:{source}"


def external_config(
    name: str, identity: str, source: str = "", port_version: int = UNRECORDED_PORT
) -> dict[str, Any]:
    """The stored config of an external policy (module docstring): ``identity`` as
    :func:`identity` reads it back (``sha256:…``, ``function:…``, ``name:…``)."""
    config: dict[str, Any] = {EXTERNAL: identity, "name": name, "description": source}
    if port_version != UNRECORDED_PORT:
        config[PORT] = port_version
    return config


def identity(config: dict[str, Any]) -> dict[str, Any]:
    """What decides an external row's results, as one value: the policy and the port, stored or
    as antmorph 0.5 and 0.6 left them (module docstring). Two rows are one model exactly when
    these are equal; for every row but 0.6's function rows, they are the config less its labels,
    as the model id always read it."""
    policy, source = config[EXTERNAL], config.get("description")
    if isinstance(source, str) and _named_function(policy, source):  # 0.6: by its name alone
        policy = function_identity(source)
    deciding: dict[str, Any] = {EXTERNAL: policy}
    if config.get(PORT, UNRECORDED_PORT) != UNRECORDED_PORT:
        deciding[PORT] = config[PORT]
    return deciding


def _named_function(policy: Any, source: Any) -> bool:
    """Whether a row is 0.5's or 0.6's of a function: ``name:NAME`` from ``module:function``
    (a Python object's source is ``python:TYPE``)."""
    named = isinstance(policy, str) and policy.startswith("name:") and isinstance(source, str)
    return named and bool(_FUNCTION.fullmatch(source)) and not source.startswith("python:")


def port_of(config: dict[str, Any]) -> int:
    """The port version an external row's episodes were played on."""
    port: int = config.get(PORT, UNRECORDED_PORT)  # an int, as external_config stores it
    return port


def is_external(config: Any) -> bool:
    """Whether a stored config is an external policy's (not a RunConfig)."""
    return isinstance(config, dict) and EXTERNAL in config and "model" not in config


def is_baseline(config: Any) -> bool:
    """Whether an external config is one of the built-in floors (:mod:`.baselines`)."""
    return is_external(config) and str(config.get(EXTERNAL, "")).startswith("baseline:")


def external_name(config: dict[str, Any]) -> str:
    return str(config.get("name") or config[EXTERNAL])


def refuse(run: Any, doing: str) -> None:
    """A ValueError in one line when ``run`` (a RunInfo) holds an external policy's scores."""
    if is_external(run.config):
        raise ConfigError(
            f"run {run.id} ({run.name}) holds the scores of an external policy "
            f"({external_name(run.config)}): it has no training to {doing}; score it again with "
            "`antmorph evaluate --policy ...` or antmorph.evaluate_policy"
        )


PLACEHOLDER_SPEC = PolicySpec.static(hidden=())
"""The spec an :class:`Episode` is built with before its network is swapped for the external
policy (the smallest static network; it is never run)."""


def takes_stream(reset: Callable[..., Any]) -> bool:
    """Whether a policy's ``reset`` is the form of antmorph 0.7 and before, ``reset(rng)``,
    handed the episode's network stream (a Generator) instead of its seed: its first parameter
    is named ``rng`` or annotated ``numpy.random.Generator``. Such a policy is still handed the
    stream, so that what it draws, and so its stored scores, stay the same."""
    try:
        parameters = list(inspect.signature(reset).parameters.values())
    except (TypeError, ValueError):  # a builtin without a signature: the current form
        return False
    if not parameters:
        return False
    first = parameters[0]
    return first.name == "rng" or first.annotation in GENERATOR_ANNOTATIONS


GENERATOR_ANNOTATIONS = (
    np.random.Generator,
    "Generator",
    "np.random.Generator",
    "numpy.random.Generator",
)
"""How a ``reset(rng)`` of the form of antmorph 0.7 may be annotated (a string, under ``from
__future__ import annotations``)."""


class ExternalNetwork:
    """An external policy behind the network interface that :class:`Episode` drives: the
    episode's seed goes to the policy's ``reset(seed)`` (:meth:`begin` names it first)."""

    def __init__(self, policy: Any) -> None:
        act = getattr(policy, "act", None)
        if act is None and not callable(policy):
            raise TypeError(
                f"a policy needs act(observation) or to be callable; got {type(policy).__name__}"
            )
        self._act: Callable[..., Any] = act if act is not None else policy
        self._reset = getattr(policy, "reset", None)
        self._stream = self._reset is not None and takes_stream(self._reset)
        if self._stream:
            warnings.warn(
                f"{type(policy).__name__}.reset(rng) is deprecated: antmorph calls reset(seed) "
                "with the episode seed (the one env.reset(seed=...) takes); "
                "antmorph.env.episode_streams(seed)[1] is the rng it is handed now",
                DeprecationWarning,
                stacklevel=2,
            )
        self.takes_reward = bool(getattr(policy, "takes_reward", False))
        self._reward: float | None = None
        self._seed: int | None = None

    def set_params(self, params: Any) -> None:
        """Nothing: an external policy carries its own parameters."""

    def begin(self, seed: int) -> None:
        """The seed of the episode about to start (``Episode.run`` hands ``reset`` only the
        network stream split from it)."""
        self._seed = int(seed)

    def reset(self, rng: np.random.Generator, training: bool) -> None:
        self._reward = None
        if self._reset is None:
            return
        if not self._stream and self._seed is None:
            raise RuntimeError("ExternalNetwork.begin(seed) comes before every episode")
        try:
            self._reset(rng if self._stream else self._seed)
        except Exception as error:
            form = "reset(rng)" if self._stream else "reset(seed)"
            raise PolicyError(f"its {form} raised {_raised(error)}") from error
        finally:
            self._seed = None

    def act(self, observation: np.ndarray) -> np.ndarray:
        try:
            if self.takes_reward:
                raw = self._act(observation.copy(), self._reward)
            else:
                raw = self._act(observation.copy())
        except Exception as error:
            raise PolicyError(f"it raised {_raised(error)}") from error
        try:
            action = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            raise PolicyError(
                f"it returned {type(raw).__name__} {shown(raw)}, not 8 numbers"
            ) from None
        if action.shape != (ACT_DIM,):
            raise PolicyError(f"it returned an action of shape {action.shape}; expected (8,)")
        if not np.all(np.isfinite(action)):
            raise PolicyError(f"it returned a non-finite action: {action}")
        return action

    def learn(self, reward: float | None = None) -> None:
        """Nothing: a policy that learns does so inside its own ``act`` (one that takes reward
        gets this step's there)."""
        self._reward = reward


def _raised(error: Exception) -> str:
    """``ZeroDivisionError: division by zero``: the exception in one line."""
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text else type(error).__name__
