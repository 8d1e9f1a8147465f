"""The two per-step loops of every network, compiled with numba.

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

import numpy as np
from numba import njit

_JIT = {"cache": True, "fastmath": False, "nogil": True}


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
def _layer_update(weights, A, B, C, D, eta, pre, post):  # pragma: no cover - compiled
    n_out = post.shape[0]
    for i in range(pre.shape[0]):
        x = pre[i]
        row = i * n_out
        for j in range(n_out):
            k = row + j
            y = post[j]
            weights[k] += eta[k] * (A[k] * x * y + B[k] * x + C[k] * y + D[k])


@njit(**_JIT)
def hebbian_update(weights, coeffs, sizes, acts):  # pragma: no cover - compiled
    """``w += η·(A·o_i·o_j + B·o_i + C·o_j + D)`` for every connection, in place, from the
    activations of the last forward pass (so every layer learns from the same snapshot).

    ``coeffs`` is ``(5, n_connections)``: rows A, B, C, D, η, already gathered per connection.
    """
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
        )
        w_start = w_stop
        pre_start = post_start
