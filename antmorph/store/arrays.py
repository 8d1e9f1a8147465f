"""How arrays are stored: bit-exact, without pickle, readable with numpy alone.

Two encodings, both little-endian:

- fitness vectors are raw float64 bytes (``numpy.frombuffer(blob, "<f8")``), the simplest thing
  a plain ``sqlite3`` user can decode; NaN and ±inf survive because the bytes are the IEEE values;
- every other array (rule tables, assignments, cluster sizes) is one ``.npy`` record (dtype, shape,
  then the bytes), written with ``allow_pickle=False``: ``numpy.load(io.BytesIO(blob))`` reads it.
"""

from __future__ import annotations

import io

import numpy as np

FLOAT64_LE = np.dtype("<f8")


def encode_float64(values: np.ndarray) -> bytes:
    """Raw little-endian float64 bytes of a 1-D vector."""
    vector = np.asarray(values, dtype=FLOAT64_LE)
    if vector.ndim != 1:
        raise ValueError(f"expected a 1-D vector, got shape {vector.shape}")
    return vector.tobytes()


def decode_float64(blob: bytes) -> np.ndarray:
    """The vector of :func:`encode_float64` (a fresh, writable array)."""
    return np.frombuffer(blob, dtype=FLOAT64_LE).copy()


def encode_array(array: np.ndarray) -> bytes:
    """One ``.npy`` record of a numeric array, little-endian and C-ordered."""
    array = np.asarray(array)
    if array.dtype.hasobject:
        raise TypeError("object arrays cannot be stored (they would need pickle)")
    little_endian = array.astype(array.dtype.newbyteorder("<"), order="C", copy=False)
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, little_endian, allow_pickle=False)
    return buffer.getvalue()


def decode_array(blob: bytes) -> np.ndarray:
    """The array of :func:`encode_array`."""
    return np.lib.format.read_array(io.BytesIO(blob), allow_pickle=False)


def encode_indices(indices: np.ndarray) -> bytes:
    """Non-negative integers in the narrowest unsigned dtype that holds them.

    A 12,288-connection assignment takes 24 KiB as uint16 instead of 96 KiB as int64.
    """
    indices = np.asarray(indices)
    if indices.dtype.kind not in "iu":
        raise TypeError(f"indices must be integers, got dtype {indices.dtype}")
    if indices.size and indices.min() < 0:
        raise ValueError("indices must be non-negative")
    narrowest = np.min_scalar_type(int(indices.max()) if indices.size else 0)
    return encode_array(indices.astype(narrowest))


def decode_indices(blob: bytes) -> np.ndarray:
    """The indices of :func:`encode_indices`, as int64."""
    return decode_array(blob).astype(np.int64)
