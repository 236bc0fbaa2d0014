"""Coarse cells of the projected rows: a full search that reads a few cells, not every row.

At campus size (a million frames) one full projected search
(:class:`edge.index.fast.ProjectedMatcher`) reads the whole ``(N, dims)``
float32 matrix of projected rows (128 MB at 32 dims) and partitions ``N``
scores: tens of milliseconds on one core, about a hundred on a Raspberry Pi 4
core.  :class:`CoarseCells` is an inverted file over those rows (Jegou, Douze
and Schmid, PAMI 2011, "IVFADC"'s coarse quantiser, without the residual
codes): spherical k-means of the unit projected rows into ``cells`` cells,
the rows held in cell order; a query scores the ``(cells, dims)`` centres and
reads only the rows of its ``probes`` best cells.  Rows of one place seen on
different passes look alike and fall into the same few cells, so a place's
rows are found by probing a few percent of the index.

:class:`edge.index.windowed.WindowedMatcher` (``cells=``) uses it for its full
searches: the probed cells' rows, together with the filter's window when the
filter has one, are scored, re-ranked and calibrated as a window is, and every
other row counts for a median row (:meth:`edge.localize.filter.GridFilter.cell_likelihoods`).

Memory: ``(N,) int32`` rows in cell order and ``(cells + 1,) int64`` offsets
(4 MB a million rows) and the ``(cells, dims) float32`` centres; the projected
rows themselves are the matcher's.  Fit: ``iters`` rounds of k-means on a
sample of ``sample`` rows, then one assignment of every row, a block at a time
(about ``2 N cells dims`` FLOP: 65 GFLOP for a million rows and 1,024 cells,
a second or two of one x86 core).  :meth:`CoarseCells.save` / :meth:`CoarseCells.load`
keep them in an ``.npz`` file under a key (the projection's fingerprint and the
parameters).  NumPy only (device side).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.errors import ConfigError
from edge.index.keyed_arrays import load_keyed, save_keyed


def _unit(x: np.ndarray) -> np.ndarray:
    """Rows of ``x`` scaled to unit L2 norm (zero rows stay zero), float32."""
    x = np.asarray(x, np.float32)
    norms = np.sqrt(np.einsum("ij,ij->i", x, x))
    return x / np.where(norms > 0, norms, 1.0)[:, None]


def _assign(z: np.ndarray, centres: np.ndarray, unit: bool = False, block: int = 16384
            ) -> tuple[np.ndarray, np.ndarray]:
    """``(label (N,) int32, cosine (N,) float32)``: the centre of largest cosine for each row
    of ``z (N, d)`` (``unit``: the rows are unit already), ``block`` rows at a time."""
    label = np.empty(z.shape[0], np.int32)
    best = np.empty(z.shape[0], np.float32)
    for r0 in range(0, z.shape[0], block):
        part = z[r0:r0 + block] if unit else _unit(z[r0:r0 + block])
        sim = part @ centres.T
        label[r0:r0 + block] = np.argmax(sim, axis=1)
        best[r0:r0 + block] = sim[np.arange(sim.shape[0]), label[r0:r0 + block]]
    return label, best


class CoarseCells:
    """Spherical k-means cells of projected rows (module docstring).

    Attributes
    ----------
    centres : ``(C, d) float32`` unit centres.
    order : ``(N,) int32`` row indices in cell order (ascending within a cell).
    starts : ``(C + 1,) int64``: cell ``j`` holds ``order[starts[j]:starts[j + 1]]``.
    key : the key the cells were made or loaded under (``""``: none).
    """

    def __init__(self, centres: np.ndarray, order: np.ndarray, starts: np.ndarray,
                 key: str = "") -> None:
        self.centres = np.ascontiguousarray(centres, np.float32)
        self.order = np.ascontiguousarray(order, np.int32)
        self.starts = np.asarray(starts, np.int64)
        self.key = key
        if self.starts.shape != (self.centres.shape[0] + 1,) or \
                int(self.starts[-1]) != self.order.size:
            raise ConfigError(f"coarse cells of {self.centres.shape[0]} centres and "
                              f"{self.order.size} rows do not fit their {self.starts.size} "
                              "offsets; fit them again")

    @property
    def cells(self) -> int:
        """Number of cells ``C``."""
        return int(self.centres.shape[0])

    @property
    def sizes(self) -> np.ndarray:
        """``(C,) int64`` rows per cell."""
        return np.diff(self.starts)

    @classmethod
    def fit(cls, z: np.ndarray, cells: int = 1024, iters: int = 12, sample: int = 131072,
            seed: int = 0, key: str = "") -> CoarseCells:
        """Cells of the projected rows ``z (N, d)``: spherical k-means (cosine; Dhillon and
        Modha 2001) of ``iters`` rounds on a sample of ``sample`` rows, seeded with random
        sampled rows; an emptied cell takes the sampled row farthest from its centre."""
        for what, value in (("cells", cells), ("iters", iters), ("sample", sample)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ConfigError(f"coarse {what} must be a positive integer, got {value!r}")
        z = np.asarray(z, np.float32)
        n = z.shape[0]
        cells = int(min(cells, n))
        rng = np.random.default_rng(seed)
        pick = np.sort(rng.choice(n, size=min(n, max(int(sample), cells)), replace=False))
        x = _unit(z[pick])
        centres = x[rng.choice(x.shape[0], size=cells, replace=False)].copy()
        for _ in range(int(iters)):
            label, best = _assign(x, centres, unit=True)
            sums = np.zeros_like(centres)
            np.add.at(sums, label, x)
            counts = np.bincount(label, minlength=cells)
            empty = np.flatnonzero(counts == 0)
            if empty.size:  # reseed with the worst-served sampled rows
                far = np.argsort(best)[:empty.size]
                sums[empty] = x[far]
            centres = _unit(sums)
        label = _assign(z, centres)[0]
        order = np.argsort(label, kind="stable").astype(np.int32)
        starts = np.r_[0, np.cumsum(np.bincount(label, minlength=cells))].astype(np.int64)
        return cls(centres, order, starts, key)

    @property
    def cell_of(self) -> np.ndarray:
        """``(N,)`` the cell of every row (``int16`` up to 32,767 cells), made at first use."""
        if getattr(self, "_cell_of", None) is None:
            out = np.empty(self.order.size, np.int16 if self.cells < 2**15 else np.int32)
            out[self.order] = np.repeat(np.arange(self.cells), self.sizes)
            self._cell_of = out
        return self._cell_of

    def probe(self, v: np.ndarray, probes: int, extra: np.ndarray | None = None
              ) -> np.ndarray:
        """``(M,) int64`` the rows of the ``probes`` cells whose centres score highest against
        the projected query ``v (d,)`` (cells in no particular order, rows of a cell
        ascending), then the rows of ``extra`` (e.g. the filter's window) not in those cells."""
        probes = int(min(max(1, probes), self.cells))
        s = self.centres @ np.asarray(v, np.float32)
        best = np.argpartition(s, self.cells - probes)[self.cells - probes:] \
            if probes < self.cells else np.arange(self.cells)
        spans = [(int(self.starts[j]), int(self.starts[j + 1])) for j in best.tolist()]
        parts = [self.order[a:b] for a, b in spans]
        if extra is not None and extra.size:
            extra = np.asarray(extra)
            parts.append(extra[~np.isin(self.cell_of[extra], best)])
        return np.concatenate(parts).astype(np.int64)

    # -- keeping ------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write the cells to ``path`` (``.npz``) atomically, with their key."""
        save_keyed(path, self.key, centres=self.centres, order=self.order, starts=self.starts)

    @classmethod
    def load(cls, path: str | Path, key: str, n: int) -> CoarseCells | None:
        """The cells kept in ``path`` under ``key`` for ``n`` rows; ``None`` when the file is
        missing, damaged, another key's or another size's (fit again then)."""
        f = load_keyed(path, key, ("centres", "order", "starts"))
        try:
            cells = None if f is None else cls(f["centres"], f["order"], f["starts"], key)
        except ConfigError:
            return None
        return cells if cells is not None and cells.order.size == n else None


class LocalProjections:
    """One projection per group of coarse cells: the compact scores of a campus.

    A single projection of a few dozen dimensions spends them on what tells
    the campus's buildings apart, and too few are left to tell the places of
    one building apart (on the synthetic campus of ten buildings, 32 global
    dimensions put the best of 100 re-ranked rows within 2 m of a walker
    for 7 % of the frames against 57 % with one building's own projection).
    :meth:`fit` groups the coarse cells by spherical k-means of their centres
    into ``groups`` groups (about one a building) and fits each group's own
    projection (:func:`edge.index.fast.fit_projection`, on ``fit_rows`` of its
    rows) of the same feature map; every row is projected by its group's.
    Each is an approximation of the same chi2 kernel, so compact scores of
    rows of different groups stay comparable and one calibration line serves
    them all (Jegou et al.'s IVF with a local transform; cf. locally optimised
    product quantisation, Kalantidis and Avrithis, CVPR 2014).

    Attributes
    ----------
    projections : ``(G, F * K, d) float32``.
    z : ``(N, d) float32`` every row projected by its group's projection.
    group_of : ``(N,) int16`` each row's group.
    """

    def __init__(self, projections: np.ndarray, z: np.ndarray, group_of: np.ndarray,
                 key: str = "") -> None:
        self.projections = np.ascontiguousarray(projections, np.float32)
        self.z = np.ascontiguousarray(z, np.float32)
        self.group_of = np.asarray(group_of, np.int16)
        self.key = key

    @property
    def groups(self) -> int:
        return int(self.projections.shape[0])

    @classmethod
    def fit(cls, cells: CoarseCells, indptr, words, values, inv, dim: int, groups: int,
            dims: int, fit_rows: int, seed: int, feature: str, key: str = "",
            log=None) -> LocalProjections:
        """Group ``cells`` into ``groups`` groups and fit each group's projection on the
        sparse rows (``indptr``, ``words``, ``values`` as stored, ``inv`` their inverse norms);
        ``log(text)`` is told of each group."""
        from edge.index.fast import _fit

        groups = int(min(groups, cells.cells))
        # the groups: spherical k-means of the cells' centres less their mean (the uncentred
        # projection's first direction is every row's common part: without it the
        # buildings' differences decide the groups)
        centred = cells.centres - cells.centres.mean(axis=0)
        of_cell = CoarseCells.fit(centred, groups, iters=20, sample=cells.cells,
                                  seed=seed).cell_of
        group_of = of_cell[cells.cell_of]
        projections, z = [], None
        indptr = np.asarray(indptr, np.int64)
        for g in range(groups):
            rows = np.flatnonzero(group_of == g)
            lo, hi = indptr[rows], indptr[rows + 1]
            spans = list(zip(lo.tolist(), hi.tolist(), strict=True))
            sub_ptr = np.r_[0, np.cumsum(hi - lo)].astype(np.int64)
            sub_w = np.concatenate([words[a:b] for a, b in spans])
            sub_v = np.concatenate([values[a:b] for a, b in spans])
            if rows.size == 0:
                projections.append(None)
                continue
            p, zg = _fit(sub_ptr, sub_w, sub_v, inv[rows], dim, dims, fit_rows, seed, feature)
            del sub_w, sub_v
            if z is None:
                z = np.zeros((indptr.size - 1, p.shape[1]), np.float32)
            z[rows] = zg
            projections.append(p)
            if log is not None:
                log(f"local projection {g + 1}/{groups}: {rows.size:,} rows")
        shape = next(p.shape for p in projections if p is not None)
        projections = [np.zeros(shape, np.float32) if p is None else p for p in projections]
        return cls(np.stack(projections), z, group_of, key)

    def vectors(self, phi: np.ndarray, which: np.ndarray) -> dict[int, np.ndarray]:
        """``{group: (d,) float32}`` the projected feature map ``phi (F * K,)`` of a query
        in each group of ``which``."""
        return {int(g): phi @ self.projections[g] for g in which.tolist()}

    def compact(self, phi: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(M,) float32`` compact scores of ``rows``, each by its group's projection: the
        rows sorted by group (a stable radix sort of the ``int16`` groups), one product a
        group."""
        g = self.group_of[rows]
        if not g.size:
            return np.zeros(0, np.float32)
        first = int(g[0])
        if np.all(g == first):  # a window: one group, one product
            return self.z[rows] @ (phi @ self.projections[first])
        order = np.argsort(g, kind="stable")
        gs = g[order]
        cuts = np.flatnonzero(gs[1:] != gs[:-1]) + 1
        starts, ends = np.r_[0, cuts].tolist(), np.r_[cuts, gs.size].tolist()
        out = np.empty(rows.size, np.float32)
        for a, b in zip(starts, ends, strict=True):
            sel = order[a:b]
            out[sel] = self.z[rows[sel]] @ (phi @ self.projections[int(gs[a])])
        return out

    def save(self, path: str | Path) -> None:
        """Write to ``path`` (``.npz``) atomically, with the key."""
        save_keyed(path, self.key, projections=self.projections, z=self.z, group_of=self.group_of)

    @classmethod
    def load(cls, path: str | Path, key: str, n: int) -> LocalProjections | None:
        """As :meth:`CoarseCells.load`."""
        f = load_keyed(path, key, ("projections", "z", "group_of"))
        got = None if f is None else cls(f["projections"], f["z"], f["group_of"], key)
        return got if got is not None and got.z.shape[0] == n else None
