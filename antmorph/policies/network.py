"""The networks a rollout drives: static and Hebbian, 28→…→8, no biases, tanh on every layer.

Life cycle (one policy per worker, reused across episodes; ``build_policy(spec)`` makes it)::

    policy.set_params(genome)                # per genome: weights, or rules gathered per connection
    policy.reset(rng, training=True)         # per episode: initial weights, input noise on/off
    loop:  action = policy.act(obs)          # forward with the current weights
           ... physics step ...
           policy.learn(reward)              # Hebbian update from this step's activations

``reward`` is the walk reward of the physics step just taken. Every network takes it; only a kind
whose record says ``takes_reward`` (the reward-modulated one) uses it, the others ignore it (and
may be called ``learn()``). Each kind's record (``kinds.RuleKind``) is registered below its
network class, in one line: ``build_policy`` reads the class from it.

Random draws, all from the ``rng`` given to ``reset``: the initial weights (Hebbian, in
``reset``), then the input noise (``act``, training only, ``obs_dim`` normals per step).

Precision: float64 throughout. float32 would save about 5 µs of ~14 µs per step, but the
unnormalised Hebbian weights integrate every rounding error: over 960 steps on the same inputs,
float32 weights drifted 5e-6 (relative) and actions up to 1e-5 from float64, differences that
contact-rich physics amplifies in closed loop. float64 keeps the kernels equal to a plain
per-connection loop (up to 1 ulp of tanh) and the policy step well under the physics step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

from antmorph.errors import ConfigError
from antmorph.policies import kernels, rules
from antmorph.policies.kinds import RuleKind, register, rule_kind
from antmorph.policies.spec import PolicySpec

if TYPE_CHECKING:
    from antmorph.policies.analysis import DeltaRecorder

INIT_WEIGHT_BOUND = 0.1
"""Hebbian weights start U(−0.1, 0.1) at every episode (HML ``weights_init``)."""

REWARD_BASELINE_RATE = 0.1
"""α of the reward-modulated kind's running mean: ``r̄ ← r̄ + α·(r − r̄)``, a time constant of
about 10 control steps (0.165 s); our choice, not tuned (docs/models.md)."""


def _read_only(view: np.ndarray) -> np.ndarray:
    view.flags.writeable = False
    return view


class Policy(ABC):
    """What is common to all networks: buffers, the forward pass, input noise."""

    def __init__(self, spec: PolicySpec) -> None:
        self.spec = spec
        layout = spec.layout
        self._sizes = np.asarray(layout.sizes, dtype=np.int64)
        self._weights = np.zeros(layout.n_connections)
        self._acts = np.zeros(layout.n_units)
        self._noise = np.zeros(spec.obs_dim)
        self._noise_rng: np.random.Generator | None = None
        self._has_params = False
        starts = layout.unit_offsets[: len(layout.sizes) + 1]  # a recurrent state block aside
        self._layer_acts = tuple(
            _read_only(self._acts[a:b]) for a, b in zip(starts[:-1], starts[1:])
        )
        self._action = self._layer_acts[-1]
        # Compile the kernels (or load them from numba's cache) now, not inside the first episode.
        self.act(self._noise)

    @abstractmethod
    def set_params(self, params: np.ndarray) -> None:
        """Load a genome (``spec.num_params`` floats); once per genome, not per episode."""

    def reset(self, rng: np.random.Generator, training: bool) -> None:
        """Start an episode; input noise (if the spec has any) is drawn from ``rng`` iff
        ``training``."""
        if not self._has_params:
            raise RuntimeError("call set_params(genome) before reset()")
        self._acts[:] = 0.0
        self._noise_rng = rng if training and self.spec.input_noise > 0 else None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Forward pass with the current weights; returns tanh(output), the action.

        The returned array is a read-only view that the next ``act`` overwrites: copy it to keep it.
        """
        if self._noise_rng is None:
            kernels.forward(obs, self._noise, 0.0, self._weights, self._sizes, self._acts)
        else:
            self._noise_rng.standard_normal(out=self._noise)
            kernels.forward(
                obs, self._noise, self.spec.input_noise, self._weights, self._sizes, self._acts
            )
        return self._action

    @abstractmethod
    def learn(self, reward: float) -> None:
        """Plasticity step, after the physics step, from the activations of the last ``act``;
        ``reward``: that physics step's walk reward (used where ``takes_reward``)."""

    @property
    def takes_reward(self) -> bool:
        """Whether ``learn`` uses the reward it is handed (the kind's record says)."""
        return self.spec.takes_reward

    @property
    def weights(self) -> np.ndarray:
        """Current weights, flat in connection order (read-only view)."""
        return _read_only(self._weights[:])

    @property
    def activations(self) -> tuple[np.ndarray, ...]:
        """Activity of every layer in the last ``act``: the (noisy) observation, each hidden
        layer, the action (read-only views)."""
        return self._layer_acts


class StaticPolicy(Policy):
    """The genome is the weights; they stay fixed during an episode."""

    def set_params(self, params: np.ndarray) -> None:
        values = np.asarray(params, dtype=np.float64)
        if values.shape != self._weights.shape:
            raise ConfigError(
                f"a static genome holds {self._weights.size} weights, got shape {values.shape}"
            )
        self._weights[:] = values
        self._has_params = True

    def learn(self, reward: float = 0.0) -> None:
        """Nothing: the weights are the genome."""


register(RuleKind("static", StaticPolicy, random_rules=False, noisy_inputs=True))


class HebbianPolicy(Policy):
    """The genome is a rule table; weights start random and follow their connection's rule.

    ABC networks run the same kernel with D = 0 and η = 1, which computes exactly
    ``A·o_i·o_j + B·o_i + C·o_j``.

    Attach a ``DeltaRecorder`` as ``policy.recorder`` to collect the Δw of chosen rules.
    """

    def __init__(self, spec: PolicySpec) -> None:
        # Rows A, B, C, D, η per connection; the ABC kind keeps D = 0, η = 1.
        self._coeffs = np.zeros((len(rules.ABCD_COLUMNS), spec.n_connections))
        self._coeffs[4] = 1.0
        self.recorder: DeltaRecorder | None = None
        super().__init__(spec)
        kernels.hebbian_update(self._weights, self._coeffs, self._sizes, self._acts)

    def set_params(self, params: np.ndarray) -> None:
        """Gather each connection's rule from the table, once per genome (not per step)."""
        n_rules, width = self.spec.rule_table_shape
        assignment = self.spec.assignment
        assert assignment is not None  # a network with rules has their assignment
        table = rules.rule_table(params, n_rules, width)
        for column in range(width):
            np.take(table[:, column], assignment, out=self._coeffs[column])
        self._has_params = True

    def reset(self, rng: np.random.Generator, training: bool) -> None:
        """As ``Policy.reset``; the initial weights U(−0.1, 0.1) are ``rng``'s first draws."""
        super().reset(rng, training)
        self._weights[:] = rng.uniform(-INIT_WEIGHT_BOUND, INIT_WEIGHT_BOUND, self._weights.size)

    def learn(self, reward: float = 0.0) -> None:
        """``Δw = η·(A·o_i·o_j + B·o_i + C·o_j + D)`` on every layer, from the last ``act``; the
        reward is not used."""
        if self.recorder is not None:
            self.recorder.record(self._acts, self._coeffs)
        kernels.hebbian_update(self._weights, self._coeffs, self._sizes, self._acts)

    @property
    def coefficients(self) -> np.ndarray:
        """``(5, n_connections)``: rows A, B, C, D, η of each connection's rule (read-only)."""
        return _read_only(self._coeffs[:])


register(RuleKind("hebbian", HebbianPolicy, rules.ABCD_COLUMNS))
register(RuleKind("abc", HebbianPolicy, rules.ABC_COLUMNS, random_rules=False))


class ModulatedPolicy(HebbianPolicy):
    """ABCD rules whose every update is scaled by a reward modulation (docs/models.md)::

        m(t) = r(t) − r̄(t−1),   r̄(t) = r̄(t−1) + α·m(t),   r̄(0) = 0,   α = REWARD_BASELINE_RATE
        Δw = m(t)·η·(A·o_i·o_j + B·o_i + C·o_j + D)

    ``r(t)`` is the walk reward of the physics step that followed the last ``act`` (every
    reward term summed, whatever the episode's fitness sums), handed to ``learn(reward)``; so
    a step that went better than the recent ones applies the rules as they are, one that went
    worse applies them reversed, and one as good as expected changes nothing. The baseline
    starts at zero in every episode (``reset``).
    """

    def __init__(self, spec: PolicySpec) -> None:
        self._baseline = 0.0
        self._modulation = 0.0
        super().__init__(spec)
        kernels.modulated_update(self._weights, self._coeffs, self._sizes, self._acts, 0.0)

    def reset(self, rng: np.random.Generator, training: bool) -> None:
        """As ``HebbianPolicy.reset``; the reward baseline back to zero."""
        super().reset(rng, training)
        self._baseline = 0.0
        self._modulation = 0.0

    def learn(self, reward: float = 0.0) -> None:
        """``m = reward − r̄``, then ``r̄ += α·m`` and ``Δw = m·η·(A·o_i·o_j + B·o_i + C·o_j +
        D)`` on every layer, from the last ``act``. ``learn()`` alone, as any network takes it,
        is a step that earned no reward (the episode always passes the step's reward)."""
        modulation = float(reward) - self._baseline
        self._baseline += REWARD_BASELINE_RATE * modulation
        self._modulation = modulation
        if self.recorder is not None:
            self.recorder.record(self._acts, self._coeffs, modulation)
        kernels.modulated_update(self._weights, self._coeffs, self._sizes, self._acts, modulation)

    @property
    def modulation(self) -> float:
        """``m`` of the last ``learn`` (0 before the first)."""
        return self._modulation

    @property
    def baseline(self) -> float:
        """``r̄``: the running mean of this episode's rewards so far."""
        return self._baseline


register(RuleKind("modulated", ModulatedPolicy, rules.MODULATED_COLUMNS, takes_reward=True))


class RecurrentPolicy(HebbianPolicy):
    """ABCD rules on a network whose first hidden layer is recurrent::

        h_t = tanh(W_in·o_t + W_rec·h_{t−1}),   h_0 = 0 (every ``reset``)

    and the later layers as in the feed-forward network. Every weight, ``W_rec``'s too, follows
    its connection's rule with that connection's activities in the last ``act``: for ``W_rec``,
    pre = ``h_{t−1}`` (what it carried into the step), post = ``h_t``.
    """

    def __init__(self, spec: PolicySpec) -> None:
        n_hidden = spec.hidden[0]
        super().__init__(spec)
        self._previous = _read_only(self._acts[self._acts.size - n_hidden :])
        kernels.recurrent_update(self._weights, self._coeffs, self._sizes, self._acts)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """As ``Policy.act``, the first hidden layer also taking its previous activation."""
        if self._noise_rng is None:
            kernels.recurrent_forward(obs, self._noise, 0.0, self._weights, self._sizes, self._acts)
        else:
            self._noise_rng.standard_normal(out=self._noise)
            kernels.recurrent_forward(
                obs, self._noise, self.spec.input_noise, self._weights, self._sizes, self._acts
            )
        return self._action

    def learn(self, reward: float = 0.0) -> None:
        """``Δw = η·(A·o_i·o_j + B·o_i + C·o_j + D)`` on every feed-forward layer and on
        ``W_rec``, from the last ``act``; the reward is not used."""
        if self.recorder is not None:
            self.recorder.record(self._acts, self._coeffs)
        kernels.recurrent_update(self._weights, self._coeffs, self._sizes, self._acts)

    @property
    def previous_hidden(self) -> np.ndarray:
        """``h_{t−1}``: the first hidden layer's activation before the last ``act`` (read-only;
        zero after ``reset``)."""
        return self._previous


register(RuleKind("recurrent", RecurrentPolicy, rules.ABCD_COLUMNS, recurrent=True))


def build_policy(spec: PolicySpec) -> Policy:
    """A policy for ``spec`` with every buffer allocated, to be reused across episodes: the
    network its kind's record names."""
    return rule_kind(spec.kind).network(spec)
