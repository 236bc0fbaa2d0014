"""Encodings as SQLite blobs, and the sparse/dense choice per encoding type.

Hard-assignment histograms (``ha``, and ``ha_cells`` of :mod:`edge.graphs.cells`) are sparse: a frame of ~2000 descriptors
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
SPARSE_ENCODINGS = ("ha", "ha_cells", "ha_tree")  # "ha_tree": the cells' earlier name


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
    ``nnz`` and the three blobs: every column of the ``frames`` and
    ``encodings`` rows but the ids that join them.  The digest hashes a
    header of fixed-size records (the numbers, flags for ``NULL`` and the
    lengths of the profile and of each blob), then the profiles, all
    ``words`` blobs, all ``counts`` blobs and all ``vector`` blobs, each
    concatenated in frame order: a few large updates per pass, which
    :mod:`hashlib` runs without holding the GIL.  Rows a damaged file may
    hold (a number read as text, ...) are hashed value by value instead.
    The same values give the same digest whether they come from the encoder
    (at write time) or from the file (on load and in ``edge index verify``).

    ``add(*fields)`` takes the ten values; :meth:`add_row` takes a row whose
    ten values start at ``offset`` (rows of a query, kept as they are).
    ``count`` is the number of rows added.
    """

    def __init__(self, offset: int = 0) -> None:
        self.rows: list[tuple] = []
        self._offset = offset

    @property
    def count(self) -> int:
        return len(self.rows)

    def add(self, idx, t_mono, t_wall, position_m, device_profile, kind, nnz, words, counts,
            vector) -> None:
        self.rows.append((idx, t_mono, t_wall, position_m, device_profile, kind, nnz, words,
                          counts, vector))

    def add_row(self, row: tuple) -> None:
        self.rows.append(row)

    def hexdigest(self) -> str:
        return rows_digest(self.rows, self._offset)


def rows_digest(rows: list[tuple], offset: int = 0) -> str:
    """The hex digest of :class:`PassChecksum` for ``rows`` (ten values from ``offset``)."""
    pack = _ROW.pack
    header, profiles, words, counts, vectors = [], [], [], [], []
    end = offset + 10
    for r in rows:
        idx, t_mono, t_wall, pos, profile, kind, nnz, w, c, v = r[offset:end]
        kind_code = _KINDS.get(kind) if type(kind) is str else None
        if not (kind_code is not None and type(idx) is int and type(nnz) is int
                and type(t_mono) is float and type(pos) is float
                and (t_wall is None or type(t_wall) is float)
                and (profile is None or type(profile) is str)
                and (w is None or type(w) is bytes) and (c is None or type(c) is bytes)
                and (v is None or type(v) is bytes)):
            return _generic_digest(rows, offset)
        p = b"" if profile is None else profile.encode("utf-8", "surrogatepass")
        header.append(pack(kind_code, (t_wall is None) | (w is None) << 1 | (c is None) << 2
                           | (v is None) << 3 | (profile is None) << 4, idx, nnz, t_mono,
                           0.0 if t_wall is None else t_wall, pos, len(p), len(w or b""),
                           len(c or b""), len(v or b"")))
        if p:
            profiles.append(p)
        if w:
            words.append(w)
        if c:
            counts.append(c)
        if v:
            vectors.append(v)
    h = hashlib.sha256(b"edge-index-pass-rows-v1 R")
    h.update(len(rows).to_bytes(8, "little"))
    for part in (header, profiles, words, counts, vectors):
        h.update(b"".join(part))
    return h.hexdigest()


def _generic_digest(rows: list[tuple], offset: int) -> str:
    h = hashlib.sha256(b"edge-index-pass-rows-v1 G")
    for r in rows:
        for value in r[offset:offset + 10]:
            h.update(_generic(value))
    return h.hexdigest()
