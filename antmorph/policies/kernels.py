"""The per-step loops of every network, compiled with numba: the forward pass and the Hebbian
update, and their variants for the reward-modulated and the recurrent kinds.

Why numba: numpy spends most of a step on call overhead and temporaries for arrays this small
(a dozen operations per layer); fused loops cost a fraction of a physics step
(``benchmarks/bench_policy.py`` measures both). ``cache=True`` keeps the machine code next to this
file, so fresh worker processes load it instead of compiling; ``fastmath=False`` keeps IEEE
semantics: results equal a plain loop in the same operation order, whatever LLVM vectorises. The
forward pass is a loop of our own rather than BLAS so that its summation order never depends on a
BLAS build or its thread count.

Buffers follow ``layout.Layout``: weights and rule coefficients are flat in connection order,
activations are flat with the observation first. Each layer is handed to a helper as separate
arrays: that is what lets LLVM prove the loads and stores independent and vectorise them (one
flat loop over shared buffers ran 2.5x slower). The kernels trust the policies for buffer shapes,
but check the observation, which comes from outside.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np
from numba import njit


class _JitOptions(TypedDict):
    """``njit``'s keywords by name, so a type checker matches them to its parameters."""

    cache: bool
    fastmath: bool
    nogil: bool


_JIT: _JitOptions = {"cache": True, "fastmath": False, "nogil": True}


@njit(**_JIT)
def _layer_forward(weights, pre, post):  # pragma: no cover - compiled
    n_out = post.shape[0]
    for j in range(n_out):
        post[j] = 0.0
    for i in range(pre.shape[0]):
        x = pre[i]
        row = i * n_out
        for j in range(n_out):
            post[j] += x * weights[row + j]
    for j in range(n_out):
        post[j] = np.tanh(post[j])


@njit(**_JIT)
def forward(obs, noise, sigma, weights, sizes, acts):  # pragma: no cover - compiled
    """``acts[:n_obs] = obs + sigma·noise``, then every layer ``tanh(pre @ W)`` into ``acts``."""
    if obs.ndim != 1 or obs.shape[0] != sizes[0]:
        raise ValueError("the observation does not have the network's input length")
    for i in range(sizes[0]):
        acts[i] = obs[i] + sigma * noise[i] if sigma != 0.0 else obs[i]
    w_start = 0
    pre_start = 0
    for layer in range(sizes.shape[0] - 1):
        post_start = pre_start + sizes[layer]
        w_stop = w_start + sizes[layer] * sizes[layer + 1]
        _layer_forward(
            weights[w_start:w_stop],
            acts[pre_start:post_start],
            acts[post_start : post_start + sizes[layer + 1]],
        )
        w_start = w_stop
        pre_start = post_start


@njit(**_JIT)
def _layer_update(weights, A, B, C, D, eta, pre, post, m):  # pragma: no cover - compiled
    """One layer's ABCD update; ``m``: None for ABCD's ``η·(…)``, a number for the modulated
    ``(m·η)·(…)``. numba compiles one loop for each type of ``m`` and drops the branch not taken
    (an argument's ``is None``), so ABCD's loop has no multiply by ``m`` (one measured 1.1-1.3x
    slower: the loop is that short)."""
    n_out = post.shape[0]
    for i in range(pre.shape[0]):
        x = pre[i]
        row = i * n_out
        for j in range(n_out):
            k = row + j
            y = post[j]
            if m is None:
                weights[k] += eta[k] * (A[k] * x * y + B[k] * x + C[k] * y + D[k])
            else:
                weights[k] += (m * eta[k]) * (A[k] * x * y + B[k] * x + C[k] * y + D[k])


@njit(**_JIT)
def _update_layers(weights, coeffs, sizes, acts, m):  # pragma: no cover - compiled
    """Every feed-forward layer's update (``_layer_update``; ``m`` None for ABCD's), in place,
    from the activations of the last forward pass (so every layer learns from the same
    snapshot)."""
    w_start = 0
    pre_start = 0
    for layer in range(sizes.shape[0] - 1):
        post_start = pre_start + sizes[layer]
        w_stop = w_start + sizes[layer] * sizes[layer + 1]
        _layer_update(
            weights[w_start:w_stop],
            coeffs[0, w_start:w_stop],
            coeffs[1, w_start:w_stop],
            coeffs[2, w_start:w_stop],
            coeffs[3, w_start:w_stop],
            coeffs[4, w_start:w_stop],
            acts[pre_start:post_start],
            acts[post_start : post_start + sizes[layer + 1]],
            m,
        )
        w_start = w_stop
        pre_start = post_start


@njit(**_JIT)
def hebbian_update(weights, coeffs, sizes, acts):  # pragma: no cover - compiled
    """``w += η·(A·o_i·o_j + B·o_i + C·o_j + D)`` for every connection, in place, from the
    activations of the last forward pass (so every layer learns from the same snapshot).

    ``coeffs`` is ``(5, n_connections)``: rows A, B, C, D, η, already gathered per connection.
    The layer loop is the reward-modulated update's, compiled without ``m``.
    """
    _update_layers(weights, coeffs, sizes, acts, None)


# -- reward-modulated rules ------------------------------------------------------------------------


@njit(**_JIT)
def modulated_update(weights, coeffs, sizes, acts, m):  # pragma: no cover - compiled
    """``w += m·η·(A·o_i·o_j + B·o_i + C·o_j + D)`` for every connection, in place; ``m`` is
    this step's modulation, one number for the whole network.

    ``m·η`` is formed first, so ``m = 1`` gives exactly ``hebbian_update``'s weights (the tests
    check it); ``m = 0`` changes nothing and returns at once.
    """
    if m == 0.0:
        return
    _update_layers(weights, coeffs, sizes, acts, m)


# -- a recurrent first hidden layer ----------------------------------------------------------------
# Buffers as ``layout.Layout`` with ``recurrent=True``: W_rec (n_1 x n_1, pre-major) after every
# feed-forward weight, and h_{t-1} (n_1 values) after the action in the activations.


@njit(**_JIT)
def _recurrent_layer_forward(w_in, w_rec, pre, previous, post):  # pragma: no cover - compiled
    n_out = post.shape[0]
    for j in range(n_out):
        post[j] = 0.0
    for i in range(pre.shape[0]):
        x = pre[i]
        row = i * n_out
        for j in range(n_out):
            post[j] += x * w_in[row + j]
    for i in range(previous.shape[0]):
        x = previous[i]
        row = i * n_out
        for j in range(n_out):
            post[j] += x * w_rec[row + j]
    for j in range(n_out):
        post[j] = np.tanh(post[j])


@njit(**_JIT)
def recurrent_forward(obs, noise, sigma, weights, sizes, acts):  # pragma: no cover - compiled
    """As ``forward``, with ``h_t = tanh(o_t @ W_in + h_{t−1} @ W_rec)`` for the first hidden
    layer: its last activation moves to the ``h_{t−1}`` block first (zero after a reset)."""
    if obs.ndim != 1 or obs.shape[0] != sizes[0]:
        raise ValueError("the observation does not have the network's input length")
    n_hidden = sizes[1]
    hidden_start = sizes[0]
    previous_start = acts.shape[0] - n_hidden
    for j in range(n_hidden):
        acts[previous_start + j] = acts[hidden_start + j]
    for i in range(sizes[0]):
        acts[i] = obs[i] + sigma * noise[i] if sigma != 0.0 else obs[i]
    n_forward = 0
    for layer in range(sizes.shape[0] - 1):
        n_forward += sizes[layer] * sizes[layer + 1]
    w_stop = sizes[0] * n_hidden
    _recurrent_layer_forward(
        weights[:w_stop],
        weights[n_forward : n_forward + n_hidden * n_hidden],
        acts[:hidden_start],
        acts[previous_start:],
        acts[hidden_start : hidden_start + n_hidden],
    )
    w_start = w_stop
    pre_start = hidden_start
    for layer in range(1, sizes.shape[0] - 1):
        post_start = pre_start + sizes[layer]
        w_stop = w_start + sizes[layer] * sizes[layer + 1]
        _layer_forward(
            weights[w_start:w_stop],
            acts[pre_start:post_start],
            acts[post_start : post_start + sizes[layer + 1]],
        )
        w_start = w_stop
        pre_start = post_start


@njit(**_JIT)
def recurrent_update(weights, coeffs, sizes, acts):  # pragma: no cover - compiled
    """``hebbian_update`` on every feed-forward layer, then on W_rec with pre = ``h_{t−1}``
    and post = ``h_t``: the activities that connection carried in the last forward pass."""
    hebbian_update(weights, coeffs, sizes, acts)
    n_hidden = sizes[1]
    hidden_start = sizes[0]
    previous_start = acts.shape[0] - n_hidden
    start = weights.shape[0] - n_hidden * n_hidden
    _layer_update(
        weights[start:],
        coeffs[0, start:],
        coeffs[1, start:],
        coeffs[2, start:],
        coeffs[3, start:],
        coeffs[4, start:],
        acts[previous_start:],
        acts[hidden_start : hidden_start + n_hidden],
        None,
    )
