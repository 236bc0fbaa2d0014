"""Encodings as SQLite blobs, and the sparse/dense choice per encoding type.

Hard-assignment histograms (``ha``, and ``ha_tree`` of :mod:`edge.graphs.tree`) are sparse: a frame of ~2000 descriptors
touches at most ~2000 of K words, so they are stored as ascending word ids
(``uint32``) and their values (``float32``).  Everything else (VLAD, LW_COLOR,
raw encodings) is stored dense as ``float32``.  All blobs are little-endian.
"""

from __future__ import annotations

import numpy as np

from edge.errors import IndexStoreError

WORD_DTYPE = np.dtype("<u4")
VALUE_DTYPE = np.dtype("<f4")

#: encoding type -> storage kind.
SPARSE_ENCODINGS = ("ha", "ha_tree")


def kind_for(encoding: str) -> str:
    """``"sparse"`` for histogram encodings, ``"dense"`` otherwise."""
    return "sparse" if encoding.lower() in SPARSE_ENCODINGS else "dense"


def pack_sparse(vector: np.ndarray) -> tuple[bytes, bytes, int]:
    """``(E,)`` non-negative vector -> ``(words blob, counts blob, nnz)``."""
    v = np.asarray(vector, dtype=np.float32).ravel()
    words = np.flatnonzero(v)
    return (
        words.astype(WORD_DTYPE).tobytes(),
        v[words].astype(VALUE_DTYPE).tobytes(),
        int(words.size),
    )


def unpack_sparse(words: bytes, counts: bytes, dim: int) -> np.ndarray:
    """The blobs of :func:`pack_sparse` -> ``(dim,) float32`` dense vector."""
    w = np.frombuffer(words, dtype=WORD_DTYPE)
    c = np.frombuffer(counts, dtype=VALUE_DTYPE)
    if w.size != c.size or (w.size and int(w.max()) >= dim):
        raise IndexStoreError(
            f"a sparse encoding blob is inconsistent ({w.size} words, {c.size} counts, "
            f"dimension {dim}); the index is damaged, rebuild it with 'edge index add'"
        )
    out = np.zeros(dim, dtype=np.float32)
    out[w] = c
    return out


def pack_dense(vector: np.ndarray) -> bytes:
    """``(E,)`` vector -> ``float32`` blob."""
    return np.asarray(vector, dtype=VALUE_DTYPE).ravel().tobytes()


def unpack_dense(blob: bytes, dim: int) -> np.ndarray:
    """``float32`` blob -> ``(dim,) float32``."""
    v = np.frombuffer(blob, dtype=VALUE_DTYPE)
    if v.size != dim:
        raise IndexStoreError(
            f"a dense encoding blob has {v.size} values, expected {dim}; "
            f"the index is damaged, rebuild it with 'edge index add'"
        )
    return v.astype(np.float32)
