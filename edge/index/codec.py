"""Encodings as SQLite blobs, and the sparse/dense choice per encoding type.

Hard-assignment histograms (``ha``, and ``ha_tree`` of :mod:`edge.graphs.cells`) are sparse: a frame of ~2000 descriptors
touches at most ~2000 of K words, so they are stored as ascending word ids
(``uint32``) and their values (``float32``).  Everything else (VLAD, LW_COLOR,
raw encodings) is stored dense as ``float32``.  All blobs are little-endian.

:class:`PassChecksum` is the checksum of a pass's rows that the index keeps
per (pass, model) and checks on every load.
"""

from __future__ import annotations

import hashlib
import struct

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


# -- checksums ---------------------------------------------------------------
_KINDS = {"sparse": 1, "dense": 2}
_ROW = struct.Struct("<BBqqdddqqqq")


def _generic(value) -> bytes:
    """A value of any SQLite type as tagged bytes (rows a damaged file may hold)."""
    if value is None:
        return b"N"
    if isinstance(value, int):
        return b"i" + int(value).to_bytes(9, "little", signed=True)
    if isinstance(value, float):
        return b"f" + struct.pack("<d", value)
    if isinstance(value, str):
        data = value.encode("utf-8", "surrogatepass")
        return b"s" + len(data).to_bytes(8, "little") + data
    data = bytes(value)
    return b"b" + len(data).to_bytes(8, "little") + data


class PassChecksum:
    """SHA-256 of one pass's frames and encodings by one model, in frame order.

    Each row (a frame and its encoding) contributes its frame number, monotonic
    and wall time, ground-truth position, device profile, storage kind,
    ``nnz`` and the three blobs with their lengths: every column of the
    ``frames`` and ``encodings`` rows but the ids that join them.  ``count``
    is the number of rows added.  The same
    values give the same digest whether they come from the encoder (at write
    time) or from the file (on load and in ``edge index verify``).
    """

    def __init__(self) -> None:
        self._hash = hashlib.sha256(b"edge-index-pass-rows-v1")
        self.count = 0

    def add(self, idx, t_mono, t_wall, position_m, device_profile, kind, nnz, words, counts,
            vector) -> None:
        h = self._hash
        self.count += 1
        kind_code = _KINDS.get(kind) if isinstance(kind, str) else None
        if (kind_code is not None and type(idx) is int and type(nnz) is int
                and type(t_mono) is float and type(position_m) is float
                and (t_wall is None or type(t_wall) is float)
                and (device_profile is None or type(device_profile) is str)
                and all(b is None or type(b) is bytes for b in (words, counts, vector))):
            profile = b"" if device_profile is None else device_profile.encode("utf-8",
                                                                             "surrogatepass")
            flags = (t_wall is None) | (words is None) << 1 | (counts is None) << 2 \
                | (vector is None) << 3 | (device_profile is None) << 4
            h.update(b"R")
            h.update(_ROW.pack(kind_code, flags, idx, nnz, t_mono,
                               0.0 if t_wall is None else t_wall, position_m, len(profile),
                               len(words or b""), len(counts or b""), len(vector or b"")))
            h.update(profile)
            for blob in (words, counts, vector):
                if blob:
                    h.update(blob)
            return
        h.update(b"G")
        for value in (idx, t_mono, t_wall, position_m, device_profile, kind, nnz, words, counts,
                      vector):
            h.update(_generic(value))

    def hexdigest(self) -> str:
        return self._hash.hexdigest()
