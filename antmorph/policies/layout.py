"""Where each connection, weight and activation lives in the flat buffers of a network.

Connection index order (used by the static genome, the rule assignment and every buffer):
layer by layer, and inside a layer **pre-major**, ``offset_l + i·n_out + j`` for pre-synaptic
unit ``i`` and post-synaptic unit ``j``. That is the C order of a layer's ``(n_in, n_out)`` weight
matrix, and the order HML's ``hebbian_update_ABCD_lr_D_in`` gives its rule rows
(enajx/HebbianMetaLearning, ``hebbian_weights_update.py``), so HML checkpoints map one to one.

Activations sit in one flat vector as well: the observation, then each layer's output.

A recurrent layout (``recurrent=True``, the ``recurrent`` policy kind) adds one block of
connections after all feed-forward ones: the first hidden layer's previous activation onto
itself, ``h_t = tanh(W_in·o_t + W_rec·h_{t−1})``, pre-major like every layer (pre = unit ``i`` of
``h_{t−1}``, post = unit ``j`` of ``h_t``); and one block of activations after the action: that
previous activation ``h_{t−1}``. Feed-forward indices are those of the same layout without
recurrence, so a recurrent network's feed-forward part is laid out exactly like a plain one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from antmorph.errors import ConfigError


@dataclass(frozen=True)
class Layout:
    """Unit counts per layer, input first: ``(28, 128, 64, 8)`` for the paper's network;
    ``recurrent``: the first hidden layer also takes its own previous activation (module
    docstring)."""

    sizes: tuple[int, ...]
    recurrent: bool = False

    def __post_init__(self) -> None:
        sizes = tuple(int(n) for n in self.sizes)
        if len(sizes) < 2 or min(sizes) < 1:
            raise ConfigError(f"a network needs at least two layers of >= 1 unit, got {sizes}")
        if self.recurrent and len(sizes) < 3:
            raise ConfigError("a recurrent network needs a hidden layer to carry its state")
        object.__setattr__(self, "sizes", sizes)
        object.__setattr__(self, "recurrent", bool(self.recurrent))

    @classmethod
    def of(
        cls, obs_dim: int, hidden: tuple[int, ...], act_dim: int, recurrent: bool = False
    ) -> Layout:
        return cls((obs_dim, *hidden, act_dim), recurrent)

    @cached_property
    def shapes(self) -> tuple[tuple[int, int], ...]:
        """``(n_in, n_out)`` of each weight matrix; a recurrent layout's last is ``W_rec``,
        ``(n_1, n_1)`` for the first hidden layer's ``n_1`` units."""
        forward = tuple(zip(self.sizes[:-1], self.sizes[1:]))
        return (*forward, (self.sizes[1], self.sizes[1])) if self.recurrent else forward

    @property
    def recurrent_layer(self) -> int | None:
        """The weight-layer index of ``W_rec`` (after every feed-forward layer); None without
        recurrence."""
        return len(self.sizes) - 1 if self.recurrent else None

    @cached_property
    def weight_offsets(self) -> tuple[int, ...]:
        """First connection index of each layer, then the total."""
        return tuple(np.cumsum([0, *(n_in * n_out for n_in, n_out in self.shapes)]).tolist())

    @cached_property
    def unit_offsets(self) -> tuple[int, ...]:
        """First activation index of each layer (observation = layer 0), then, for a recurrent
        layout, of the first hidden layer's previous activation, then the total."""
        blocks = (*self.sizes, self.sizes[1]) if self.recurrent else self.sizes
        return tuple(np.cumsum([0, *blocks]).tolist())

    @property
    def n_connections(self) -> int:
        return self.weight_offsets[-1]

    @property
    def n_units(self) -> int:
        return self.unit_offsets[-1]

    def connection(self, layer: int, pre: int, post: int) -> int:
        """Flat index of the connection from unit ``pre`` to unit ``post`` of weight layer
        ``layer`` (0 = observation → first hidden layer; ``recurrent_layer``: unit ``pre`` of
        ``h_{t−1}`` → unit ``post`` of ``h_t``)."""
        return self.weight_offsets[layer] + pre * self.shapes[layer][1] + post

    def layer_views(self, flat: np.ndarray) -> list[np.ndarray]:
        """``(n_in, n_out)`` views of each layer's block of a flat per-connection array."""
        return [
            flat[start:stop].reshape(shape)
            for start, stop, shape in zip(self.weight_offsets, self.weight_offsets[1:], self.shapes)
        ]

    def endpoints(self, connections: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices into the flat activation vector of each connection's pre- and post-synaptic
        unit."""
        connections = np.asarray(connections, dtype=np.int64)
        if connections.size and (connections.min() < 0 or connections.max() >= self.n_connections):
            raise ValueError(f"connection indices must lie in [0, {self.n_connections})")
        offsets = np.asarray(self.weight_offsets)
        layer = np.searchsorted(offsets, connections, side="right") - 1
        n_out = np.asarray([n_out for _, n_out in self.shapes])[layer]
        pre, post = np.divmod(connections - offsets[layer], n_out)
        units = np.asarray(self.unit_offsets)
        pre_block, post_block = units[layer], units[layer + 1]
        if self.recurrent:  # W_rec: from h_{t−1} (the last block) onto h_t (layer 1)
            on_itself = layer == self.recurrent_layer
            pre_block = np.where(on_itself, units[-2], pre_block)
            post_block = np.where(on_itself, units[1], post_block)
        return pre_block + pre, post_block + post
