"""The rows of one model held in memory: :class:`EncodingSet`.

Made by :meth:`edge.index.store.Index.load_encodings` (from SQLite or from the
rows sidecar, :mod:`edge.index.sidecar`) and read by every query.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class EncodingSet:
    """Every encoding of one model (optionally some routes), in memory.

    Rows are ordered by route, pass and frame number.  Shapes: ``N`` rows.

    Attributes
    ----------
    model : the ``models`` row (dict).
    kind : ``"sparse"`` or ``"dense"``; dim : encoding length ``E``.
    frame_ids, frame_idx : ``(N,) int64`` database ids and frame numbers in their pass.
    pass_ids, routes : ``(N,)`` object arrays of strings.
    positions : ``(N,) float64`` ground truth, metres.
    dense : ``(N, E) float32`` (dense kind), else ``None``.
    indptr, words, values : CSR arrays (sparse kind): row ``i`` has words
        ``words[indptr[i]:indptr[i+1]]`` (``uint32``; ``uint16`` from a rows sidecar)
        with ``values`` (``float32``; read-only arrays mapped from the sidecar there).
    sidecar : what the index's rows sidecar knows of these rows
        (:class:`edge.index.sidecar.RowFacts`: their content key, inverse norms,
        smallest value and a reader of chosen rows), or ``None``.
    """

    model: dict
    kind: str
    dim: int
    frame_ids: np.ndarray
    frame_idx: np.ndarray
    pass_ids: np.ndarray
    routes: np.ndarray
    positions: np.ndarray
    dense: np.ndarray | None = None
    indptr: np.ndarray | None = None
    words: np.ndarray | None = None
    values: np.ndarray | None = None
    sidecar: object | None = None

    def __len__(self) -> int:
        return int(self.frame_ids.size)

    def row(self, i: int) -> np.ndarray:
        """Row ``i`` as a dense ``(E,) float32`` vector."""
        if self.kind == "dense":
            return self.dense[i]
        out = np.zeros(self.dim, dtype=np.float32)
        lo, hi = self.indptr[i], self.indptr[i + 1]
        out[self.words[lo:hi]] = self.values[lo:hi]
        return out

    def to_dense(self) -> np.ndarray:
        """All rows as ``(N, E) float32`` (for checks; large for big indexes)."""
        if self.kind == "dense":
            return self.dense
        out = np.zeros((len(self), self.dim), dtype=np.float32)
        rows = np.repeat(np.arange(len(self)), np.diff(self.indptr))
        out[rows, self.words] = self.values
        return out
