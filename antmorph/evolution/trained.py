"""A trained policy ready to act, in any loop that gives it the 28 observations, and its file.

``TrainedPolicy`` is what ``db.policy(run)`` and ``antmorph.load_policy(path)`` return: a
network (:class:`~antmorph.policies.PolicySpec`), its genome (the ES mean of a checkpoint) and
where it came from. It plays one episode at a time::

    policy.reset(seed)              # Hebbian weights drawn afresh; no input noise
    action = policy.act(observation)
    ...

``act`` does what antmorph's own episode does between two physics steps (see
:mod:`antmorph.evolution.episode`): the Hebbian update from the previous step's activations,
then the forward pass. So the last action of an episode gets no update, as in the paper's code.
A reward-modulated network (``takes_reward``) learns from reward: give it
``act(observation, reward)`` with the walk reward of the step that led to ``observation``
(through Gymnasium, ``info["terms"].sum()``, which is the reward itself under the walk task).
``reset(s)`` draws the network's stream of episode seed ``s``
(:func:`antmorph.env.episode_streams`); with the Gymnasium environment reset with the same seed,
that is antmorph's episode ``s``. Every policy antmorph plays has this one ``reset(seed)``: one
from elsewhere is called so too (:mod:`antmorph.evolution.external`).

The file (``antmorph export RUN --policy FILE.npz``) is a NumPy ``.npz`` archive: the genome,
the network spec (kind, hidden sizes, rule count and assignment, input noise), the port version
and episode length it was trained or scored with, the run it came from and the antmorph version
that wrote it. ``load_policy`` reads it back with no database, exactly (float64 and int32 arrays
round-trip bit for bit). Its ``content_hash`` covers what decides the policy's actions (genome
and spec), not the zip's timestamps, so two exports of one checkpoint have the same hash.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from antmorph.env import MAX_STEPS, episode_streams
from antmorph.env.morphology import PORT_VERSION, check_port_version
from antmorph.errors import ConfigError
from antmorph.evolution.checkpoints import StoredPolicy
from antmorph.policies import Policy, PolicySpec, build_policy, rules
from antmorph.policies.spec import ACT_DIM, OBS_DIM
from antmorph.text import MAX_COUNT, shown
from antmorph.version import __version__

FILE_FORMAT = "antmorph-policy"
FILE_VERSION = 1
"""Bump with any change to the file's keys; ``load_policy`` reads every version it knows."""


@dataclass(eq=False)
class TrainedPolicy:
    """A network, its genome and its origin; ``reset`` and ``act`` play it (module docstring)."""

    spec: PolicySpec
    params: np.ndarray
    port_version: int = PORT_VERSION
    max_steps: int = MAX_STEPS
    origin: dict[str, Any] = field(default_factory=dict)
    """run name, run id, seed, generation, model id, the antmorph version that trained it."""

    def __post_init__(self) -> None:
        params = np.array(self.params, dtype=np.float64)
        if params.shape != (self.spec.num_params,):
            raise ConfigError(
                f"a {self.spec.kind} network of this size takes {self.spec.num_params} "
                f"parameters, got shape {params.shape}"
            )
        params.flags.writeable = False
        self.params = params
        self._network: Policy | None = None  # built at the first reset
        self._acted = False

    @classmethod
    def of(cls, stored: StoredPolicy, **origin: Any) -> TrainedPolicy:
        """The policy of a stored checkpoint (``checkpoints.stored_policy``) and its origin."""
        return cls(
            stored.spec,
            stored.params,
            stored.port_version,
            stored.max_steps,
            {
                "run": stored.run_name,
                "seed": stored.run_seed,
                "generation": stored.generation,
                **origin,
            },
        )

    # -- playing ------------------------------------------------------------------------------

    def reset(self, seed: int = 0, *, training: bool = False) -> None:
        """Start episode ``seed``: the Hebbian weights are drawn from its network stream
        (``episode_streams(seed)[1]``), as antmorph's episode of that seed draws them, and as
        every policy's ``reset(seed)`` is called when antmorph scores it. ``training`` adds the
        spec's input noise, as in training episodes. A Generator (the stream itself, the form of
        antmorph 0.7) is still taken, with a DeprecationWarning."""
        rng: np.random.Generator
        if isinstance(seed, np.random.Generator):
            warnings.warn(
                "TrainedPolicy.reset(rng) is deprecated: pass the episode seed, reset(seed), "
                "the one env.reset(seed=...) takes",
                DeprecationWarning,
                stacklevel=2,
            )
            rng = seed
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            rng = episode_streams(int(seed))[1]
        else:
            raise TypeError(f"reset takes the episode seed, an integer; got {seed!r}")
        if self._network is None:
            self._network = build_policy(self.spec)
            self._network.set_params(self.params)
        self._network.reset(rng, training=training)
        self._acted = False

    def act(self, observation: np.ndarray, reward: float | None = None) -> np.ndarray:
        """The action (8 floats in [-1, 1], a new array) for this step's observation.

        ``reward``: the walk reward of the step that led to ``observation``, which a network
        that ``takes_reward`` needs from the second step of an episode on (others ignore it).
        """
        if self._network is None:
            raise RuntimeError("call reset(seed) before act(): it starts an episode")
        if self._acted:  # learn from the previous step's activations, as the episode does
            if not self._network.takes_reward:
                self._network.learn(0.0)  # a reward it does not read
            elif reward is None:
                raise ConfigError(
                    f"a {self.spec.kind} network learns from each step's reward: "
                    "act(observation, reward) with the walk reward of the step just taken"
                )
            else:
                self._network.learn(float(reward))
        action = self._network.act(np.asarray(observation, dtype=np.float64))
        self._acted = True
        return action.copy()

    __call__ = act

    # -- what it is ---------------------------------------------------------------------------

    @property
    def kind(self) -> str:
        return self.spec.kind

    @property
    def takes_reward(self) -> bool:
        """Whether ``act`` needs the previous step's reward (the reward-modulated kind)."""
        return self.spec.takes_reward

    @property
    def weights(self) -> np.ndarray:
        """The network's current weights, flat in connection order (a copy): the genome for a
        static network; for a Hebbian one, where this episode's learning has taken them."""
        if self.spec.kind == "static":
            return self.params.copy()
        if self._network is None:
            raise RuntimeError("a Hebbian network's weights exist once an episode has started")
        return self._network.weights.copy()

    @property
    def rule_assignment(self) -> np.ndarray | None:
        """Which rule each connection follows (None for a static network)."""
        return None if self.spec.assignment is None else self.spec.assignment.copy()

    @property
    def rule_table(self) -> np.ndarray | None:
        """``(n_rules, width)``: the rules' coefficients, columns as in
        :mod:`antmorph.policies.rules` (None for a static network)."""
        n_rules, width = self.spec.n_rules, self.spec.rule_width
        if n_rules is None or width is None:  # a static network
            return None
        return rules.rule_table(self.params, n_rules, width).copy()

    @property
    def content_hash(self) -> str:
        """sha256 of what decides the actions: the spec and the genome."""
        digest = hashlib.sha256(json.dumps(_spec_fields(self.spec), sort_keys=True).encode())
        digest.update(np.ascontiguousarray(self.params).tobytes())
        if self.spec.assignment is not None:
            digest.update(np.ascontiguousarray(self.spec.assignment).tobytes())
        return digest.hexdigest()

    def __repr__(self) -> str:
        where = ", ".join(
            f"{k}={v!r}" for k, v in self.origin.items() if k in ("run", "generation")
        )
        return (
            f"TrainedPolicy({self.spec.kind}, hidden={self.spec.hidden}, "
            f"{self.spec.num_params:,} parameters{', ' + where if where else ''})"
        )

    # -- the file -----------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the policy as a self-contained ``.npz`` file (module docstring)."""
        spec = self.spec
        meta = {
            "format": FILE_FORMAT,
            "format_version": FILE_VERSION,
            "antmorph_version": __version__,
            "port_version": self.port_version,
            "max_steps": self.max_steps,
            "spec": _spec_fields(spec),
            "origin": self.origin,
        }
        arrays: dict[str, Any] = {
            "params": self.params,
            "meta": np.array(json.dumps(meta, sort_keys=True)),
        }
        if spec.assignment is not None:
            arrays["assignment"] = spec.assignment
        np.savez(path, **arrays)


def load_policy(path: str | os.PathLike[str]) -> TrainedPolicy:
    """A policy file written by ``TrainedPolicy.save`` (``antmorph export --policy``), read
    without any database; a ValueError in one line for anything else: a file that is not an
    ``.npz`` archive (empty, cut short, a ``.npy`` renamed), a key missing, a value of the wrong
    type, parameters that are not finite, a port version this antmorph does not know. A file is
    what a user hands over: every field is checked here, so that nothing it holds reaches the
    network, the physics or the store unchecked."""
    where = os.fspath(path)
    try:
        archive = np.load(path, allow_pickle=False)
    except OSError as error:  # no such file, a directory, unreadable
        raise ConfigError(f"{where}: {error.strerror or error}") from None
    except EOFError:
        raise ConfigError(f"{where} is not an antmorph policy file (it is empty)") from None
    except Exception:  # noqa: BLE001 — whatever bytes that are no NumPy file raise
        raise ConfigError(f"{where} is not an antmorph policy file (not an .npz archive)") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ConfigError(f"{where} is not an antmorph policy file (one array (.npy), no .npz)")
    try:
        with archive:
            meta = json.loads(str(archive["meta"]))
            params = archive["params"]
            assignment = archive["assignment"] if "assignment" in archive.files else None
    except Exception as error:  # noqa: BLE001 — a damaged archive: a member missing, cut short
        reason = str(error).splitlines()[0] if str(error).strip() else type(error).__name__
        raise ConfigError(f"{where} is not an antmorph policy file ({reason})") from None
    if not isinstance(meta, dict) or meta.get("format") != FILE_FORMAT:
        raise ConfigError(f"{where} is not an antmorph policy file")
    if meta.get("format_version") != FILE_VERSION or isinstance(meta["format_version"], bool):
        raise ConfigError(
            f"{where} is a policy file of format {shown(meta.get('format_version'))}; "
            f"antmorph {__version__} reads format {FILE_VERSION}"
        )
    try:
        return _policy_of(meta, params, assignment)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{where} is a damaged policy file: {error}") from None


def _policy_of(
    meta: dict[str, Any], params: np.ndarray, assignment: np.ndarray | None
) -> TrainedPolicy:
    """The policy a file's fields describe, each checked; a ValueError naming the first that is
    missing or wrong."""
    spec = _field(meta, "spec", dict)
    hidden = _field(spec, "hidden", list)
    if not all(_is_int(n) and 1 <= n <= MAX_COUNT for n in hidden):
        raise ConfigError(f"spec.hidden must be layer sizes 1 … {MAX_COUNT:,}, got {shown(hidden)}")
    for key, size in (("obs_dim", OBS_DIM), ("act_dim", ACT_DIM)):
        if _field(spec, key, int) != size:
            raise ConfigError(f"spec.{key} must be {size} (the ant's), got {shown(spec[key])}")
    n_rules = spec.get("n_rules")
    if n_rules is not None and not _is_int(n_rules):
        raise ConfigError(f"spec.n_rules must be an integer or null, got {shown(n_rules)}")
    if params.ndim != 1 or params.dtype.kind != "f":
        raise ConfigError(f"params must be a 1-D float array, got {params.dtype} {params.shape}")
    if not np.all(np.isfinite(params)):
        raise ConfigError(f"{np.count_nonzero(~np.isfinite(params)):,} params are not finite")
    if assignment is not None and (assignment.ndim != 1 or assignment.dtype.kind not in "iu"):
        raise ConfigError(
            f"assignment must be a 1-D integer array, got {assignment.dtype} {assignment.shape}"
        )
    port_version = _field(meta, "port_version", int)
    check_port_version(port_version)
    max_steps = _field(meta, "max_steps", int)
    if not 1 <= max_steps <= MAX_COUNT:
        raise ConfigError(f"max_steps must be 1 … {MAX_COUNT:,}, got {max_steps:,}")
    origin = meta.get("origin", {})
    if not isinstance(origin, dict):
        raise ConfigError(f"origin must be an object, got {shown(origin)}")
    spec = PolicySpec(
        _field(spec, "kind", str),
        hidden=tuple(hidden),
        n_rules=n_rules,
        assignment=assignment,
        input_noise=_field(spec, "input_noise", (int, float)),
        obs_dim=OBS_DIM,
        act_dim=ACT_DIM,
    )
    origin = {**origin, "file_antmorph_version": _field(meta, "antmorph_version", str)}
    return TrainedPolicy(spec, params, port_version, max_steps, origin)


def _field(fields: dict[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
    """``fields[key]``, which must be of ``kind`` (a bool is no number, as JSON's true is not)."""
    if key not in fields:
        raise ConfigError(f"{key} is missing")
    value = fields[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise ConfigError(f"{key} has the wrong type: {shown(value)}")
    return value


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _spec_fields(spec: PolicySpec) -> dict[str, Any]:
    """The spec's fields, the assignment aside (an array of its own in the file)."""
    return {
        "kind": spec.kind,
        "hidden": list(spec.hidden),
        "n_rules": spec.n_rules,
        "input_noise": spec.input_noise,
        "obs_dim": spec.obs_dim,
        "act_dim": spec.act_dim,
    }
