"""Fast Hellinger queries for VLAD: PCA-reduced rows in memory, exact re-ranking from the rows' file.

A VLAD-256 row (256 words x 136 dimensions = 34,816 values, scored with
the Hellinger kernel: signed square root, L2 normalisation, dot product,
:func:`edge.scoring.hellinger`) takes 139 kB; the exhaustive
:class:`~edge.index.query.Matcher` keeps every normalised row in memory
(13.9 GB at 100,000 frames) and reads all of them per query.
:class:`CompactVladMatcher` answers the same question in two steps, as
:class:`~edge.index.fast.ProjectedMatcher` does for chi2:

1. **compact scores** of all ``N`` rows: each Hellinger-normalised row
   ``x (E,)`` is kept as ``z = W P^T (x - mu)``, ``(N, dims) float32``,
   with ``mu (E,)`` the rows' mean and ``P (E, dims)`` their first
   ``dims`` principal directions (a randomised SVD of at most ``fit_rows``
   rows of the index itself, Halko, Martinsson and Tropp, SIAM Review
   2011, Alg. 4.4, computed a block of rows at a time).  ``W`` is the
   whitening of Jegou and Chum (ECCV 2012, "Negative evidences and
   co-occurences in image retrieval: the benefit of PCA and whitening"):
   ``W = diag((lambda_i / lambda_1) ** (-whiten / 2))`` of the
   eigenvalues ``lambda``; ``whiten = 0`` (the default) keeps plain PCA,
   whose dot products ``z . P^T a`` approximate the Hellinger kernel
   ``x . a`` itself up to a constant of the query (``mu . a``), and
   ``whiten > 0`` re-normalises the whitened rows (cosine in the whitened
   space, their retrieval score).  A query costs ``E x dims`` (its
   projection) plus ``N x dims`` multiply-adds;
2. **exact re-ranking**: the ``rerank`` rows with the best compact scores
   are read whole (from the rows' file with ``os.pread`` when the rows come
   from one, :class:`DenseRowFile`, so they never become resident; from
   memory otherwise), Hellinger-normalised exactly as the exact matcher
   normalises them, and scored against the query.

The ``(N,)`` scores are the exact Hellinger values on the re-ranked rows
and, elsewhere, the compact scores mapped onto the Hellinger scale by the
least-squares line fitted on the re-ranked rows, never above the lowest of
them (:func:`edge.index.fast.calibration_line`): the temporal filter sees
one scale, and the best match is exact whenever the exact best row is
among the ``rerank`` candidates.  :meth:`query` has
:meth:`~edge.index.query.Matcher.query`'s semantics (top-k, route
restriction, confidence, the median of a fixed sample of rows as
:attr:`QueryResult.reference`).  :class:`WindowedCompactVladMatcher` is the
same query restricted to the temporal filter's window between full
searches (:mod:`edge.index.windowed`).

Memory: ``N x dims x 4`` bytes of compact rows (102 MB for 100,000 rows at
256 dims) and ``E x dims x 4`` of projection (36 MB); re-ranking reads
``rerank x E x 4`` bytes per query (13.9 MB at 100).  Fit: five passes of
``fit_rows`` rows (one power iteration) and one pass of every row (``2 N E
dims`` FLOP: 1.8 TFLOP at 100,000 rows and 256 dims; 76 s of one shared x86
core, a 304 MB peak, with the rows read from a file,
``tools/bench/bench_vlad.py``); with ``cache=PATH``
the projection and the compact rows are kept in ``PATH`` (``.npz``) under
the fingerprint of :func:`edge.index.fast.projection_fingerprint` (the rows'
content key when they carry one, else a hash of every row) and loaded at
the next start.  NumPy only (device side).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge import scoring
from edge.errors import ConfigError, IndexStoreError, ModelError
from edge.index.arrayfile import pread_into
from edge.index.fast import ProjectedMatcher, projection_fingerprint
from edge.index.keyed_arrays import load_keyed, save_keyed
from edge.index.mapped_rows import DenseRowFacts
from edge.index.store import EncodingSet
from edge.index.windowed import WindowedMatcher

#: Version of the cache file's layout (in its fingerprint).
CACHE_FORMAT = "edge-vlad-projection/1"
#: Rows read and normalised at a time while fitting and projecting.
BLOCK_ROWS = 256


# -- the rows ---------------------------------------------------------------------
def hellinger_rows(x: np.ndarray) -> np.ndarray:
    """Hellinger-normalise the ``(R, E) float32`` rows ``x`` in place and return them: signed
    square root, then each row divided by its L2 norm (summed in float64; rows of norm 0 stay
    0).  The same values as the exact matcher's rows (:class:`~edge.index.query.Matcher`)."""
    root = np.sqrt(np.abs(x))
    np.copysign(root, x, out=x)
    del root
    norms = np.sqrt(np.einsum("ij,ij->i", x, x, dtype=np.float64)).astype(np.float32)
    x /= np.where(norms > 0, norms, np.float32(1.0))[:, None]
    return x


@dataclass(frozen=True)
class DenseRowFile:
    """Dense rows ``(rows, dim)`` of little-endian ``float32`` in C order at byte ``offset``
    of ``path``: where a matcher reads whole rows without holding them (an
    :class:`EncodingSet`'s ``sidecar`` for dense encodings).

    content_key : sha256 hex naming exactly these rows (a rows sidecar's content key); the
        projection cache is keyed by it instead of a hash of every row.
    file_rows : ``(N,) int64`` the file row of each of the set's rows (a selection of the
        file's routes or passes), or ``None``: the set's rows are the file's, in order.
    """

    content_key: str
    path: Path
    offset: int
    rows: int
    dim: int
    file_rows: np.ndarray | None = None

    def _where(self, rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows, np.int64)
        return rows if self.file_rows is None else self.file_rows[rows]

    def read_rows(self, rows: np.ndarray) -> np.ndarray:
        """``(R, dim) float32`` copies of ``rows`` (in the order given), by ``os.pread``:
        one read per run of consecutive file rows, nothing mapped or kept."""
        where = self._where(rows)
        out = np.empty((where.size, self.dim), np.float32)
        if not where.size:
            return out
        size = self.dim * 4
        breaks = np.flatnonzero(np.diff(where) != 1) + 1
        starts = np.r_[0, breaks]
        ends = np.r_[breaks, where.size]
        buf = memoryview(out).cast("B")
        fd = os.open(self.path, os.O_RDONLY)
        try:
            for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
                pread_into(fd, buf[a * size:b * size], self.offset + int(where[a]) * size)
        except OSError as exc:
            raise IndexStoreError(
                f"cannot read rows of {self.path} ({exc}); the file is shorter than its "
                f"{self.rows} rows or unreadable: write it again from the index") from exc
        finally:
            os.close(fd)
        return out


def write_dense_rows(path: str | Path, blocks, rows: int, dim: int) -> None:
    """Write ``rows`` rows of ``dim`` values (``blocks``: an iterable of ``(b, dim)`` arrays,
    in order) as a ``.npy`` file of ``float32``, a block at a time (atomically: a temporary
    file renamed over ``path``).  :func:`open_dense_rows` reads it."""
    from edge.atomic import atomic_open

    written = 0
    with atomic_open(path, "wb") as fh:
        np.lib.format.write_array_header_2_0(
            fh, {"descr": "<f4", "fortran_order": False, "shape": (int(rows), int(dim))})
        for block in blocks:
            b = np.ascontiguousarray(block, dtype="<f4")
            if b.ndim != 2 or b.shape[1] != dim:
                raise ModelError(f"a block of shape {b.shape} does not hold rows of {dim} values")
            fh.write(memoryview(b).cast("B"))
            written += b.shape[0]
        if written != rows:
            raise ModelError(f"{written} rows were given for a file of {rows}; give them all")


def open_dense_rows(path: str | Path, content_key: str) -> tuple[np.ndarray, DenseRowFile]:
    """``(rows mapped read-only (N, E) float32, DenseRowFile)`` of a ``.npy`` file of
    :func:`write_dense_rows`; :class:`IndexStoreError` naming it unless it holds C-order
    little-endian ``float32`` rows of the size its header says."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                np.lib.format.read_array_header_2_0
            shape, fortran, dtype = read(fh)
            offset = fh.tell()
        size = path.stat().st_size
    except (OSError, ValueError) as exc:
        raise IndexStoreError(f"cannot read the dense rows file {path} ({exc}); write it "
                              "again from the index") from exc
    if fortran or np.dtype(dtype) != np.dtype("<f4") or len(shape) != 2 or \
            size != offset + 4 * shape[0] * shape[1]:
        raise IndexStoreError(
            f"{path} holds {'Fortran-order ' if fortran else ''}{np.dtype(dtype)} of shape "
            f"{shape} in {size} bytes, not C-order float32 rows; write it again from the index")
    mapped = np.memmap(path, dtype="<f4", mode="r", offset=offset, shape=tuple(shape))
    return mapped, DenseRowFile(str(content_key), path, int(offset), int(shape[0]),
                                int(shape[1]))


class _Rows:
    """The raw dense rows of an :class:`EncodingSet`: read from its :class:`DenseRowFile`
    or the index's rows sidecar (:class:`~edge.index.mapped_rows.DenseRowFacts`, rows
    checked against their CRC-32 as read) when it has one (nothing resident), else from
    ``db.dense`` in memory."""

    def __init__(self, db: EncodingSet) -> None:
        self.file = db.sidecar if isinstance(db.sidecar, DenseRowFile | DenseRowFacts) \
            else None
        self.dense = None if self.file is not None else db.dense
        if self.file is None and self.dense is None:
            raise ModelError("the VLAD rows are neither in memory nor in a rows file; load the "
                             "index's encodings of this model again")
        f = self.file
        if f is not None and (f.dim != db.dim or (f.rows if f.file_rows is None
                                                   else len(f.file_rows)) != len(db)):
            raise IndexStoreError(
                f"the rows file {self.file.path} holds {self.file.rows} rows of "
                f"{self.file.dim} values, the index's model {len(db)} rows of {db.dim}; "
                "write it again from the index")

    def raw(self, rows: np.ndarray) -> np.ndarray:
        """``(R, E) float32`` copies of ``rows`` as stored."""
        rows = np.asarray(rows, np.int64)
        return self.file.read_rows(rows) if self.file is not None else \
            np.array(self.dense[rows], dtype=np.float32)

    def read(self, rows: np.ndarray) -> np.ndarray:
        """``(R, E) float32`` Hellinger-normalised copies of ``rows`` (the norm from the sum of
        the absolute values, as :meth:`scores` takes it)."""
        t, inv = signed_root(self.raw(rows))
        t *= inv[:, None]
        return t

    def scores(self, rows: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``(R,) float64`` Hellinger scores of ``rows`` against the normalised ``a (E,)
        float32``: ``(sign(x) sqrt|x|) . a / sqrt(sum |x|)``, the normalisation applied to the
        ``R`` dot products instead of the ``R x E`` values (equal to the exact matcher's to
        float32 rounding, about 1e-7)."""
        rows = np.asarray(rows, np.int64)
        out = np.empty(rows.size, np.float64)
        step = max(1, (1 << 20) // (4 * a.size))  # about 1 MB of rows at a time: in cache
        for i in range(0, rows.size, step):
            t, inv = signed_root(self.raw(rows[i:i + step]))
            out[i:i + len(t)] = (t @ a) * inv
        return out

    def block(self, r0: int, r1: int) -> np.ndarray:
        """Rows ``r0:r1``, Hellinger-normalised, ``(r1 - r0, E) float32``."""
        return self.read(np.arange(r0, r1)) if self.file is not None else \
            self._normalised(np.array(self.dense[r0:r1], dtype=np.float32))

    @staticmethod
    def _normalised(x: np.ndarray) -> np.ndarray:
        t, inv = signed_root(x)
        t *= inv[:, None]
        return t


def signed_root(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t, inv)`` of the ``(R, E) float32`` rows ``x`` (overwritten): ``t = sign(x)
    sqrt|x|`` in place of ``x`` and ``inv (R,) float32`` the inverse of its rows' L2 norms,
    ``1 / sqrt(sum |x|)`` (summed in float64; 0 for a row of zeros): ``t * inv`` are the
    Hellinger-normalised rows, equal to :func:`hellinger_rows`' to float32 rounding."""
    t = np.abs(x)
    l1 = t.sum(axis=1, dtype=np.float64)
    np.sqrt(t, out=t)
    np.copysign(t, x, out=x)
    inv = np.divide(1.0, np.sqrt(l1), out=np.zeros_like(l1), where=l1 > 0).astype(np.float32)
    return x, inv


# -- the fit -------------------------------------------------------------------------
def fit_pca(rows: _Rows, n: int, dims: int, fit_rows: int, seed: int = 0, power: int = 1
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(mean (E,), directions (E, d), eigenvalues (d,))`` of the Hellinger-normalised rows.

    A sample of ``min(n, fit_rows)`` rows, centred on its mean; randomised SVD with
    ``power`` power iterations (Halko et al. 2011, Alg. 4.4), each product taken a
    block of :data:`BLOCK_ROWS` rows at a time, so memory holds ``E x (d + p)`` and
    ``M x (d + p)`` values (``p``: oversampling) besides one block, never the sample.
    ``d = min(dims, M, E)``; eigenvalues are the centred sample's variances along the
    directions (``sigma ** 2 / M``).
    """
    rng = np.random.default_rng(seed)
    m = int(min(n, fit_rows))
    pick = np.sort(rng.choice(n, size=m, replace=False))
    spans = [(i, min(m, i + BLOCK_ROWS)) for i in range(0, m, BLOCK_ROWS)]

    def blocks():
        for a, b in spans:
            yield a, b, rows.read(pick[a:b])

    mean = np.zeros(0, np.float64)
    for _, _, x in blocks():
        s = x.sum(axis=0, dtype=np.float64)
        mean = s if not mean.size else mean + s
    mean = (mean / m).astype(np.float32)
    e = mean.size
    d = int(min(dims, m, e))
    k = int(min(m, e, d + max(10, d // 8)))
    omega = rng.standard_normal((e, k), dtype=np.float32)

    def times(right: np.ndarray) -> np.ndarray:  # (A - 1 mean^T) @ right, (M, k)
        out = np.empty((m, right.shape[1]), np.float32)
        shift = mean @ right
        for a, b, x in blocks():
            np.subtract(x @ right, shift, out=out[a:b])
        return out

    def times_t(left: np.ndarray) -> np.ndarray:  # (A - 1 mean^T)^T @ left, (E, k)
        out = np.zeros((e, left.shape[1]), np.float32)
        for a, b, x in blocks():
            out += x.T @ left[a:b]
        out -= np.outer(mean, left.sum(axis=0))
        return out

    q = _orthonormal(times(omega))
    del omega
    for _ in range(int(power)):
        qt = _orthonormal(times_t(q))
        q = _orthonormal(times(qt))
        del qt
    bt = times_t(q)  # (E, k) = (Q^T (A - 1 mean^T))^T
    # the SVD of B = bt^T through its (k, k) Gram matrix: B B^T = U S^2 U^T, V = B^T U / S
    lam, u = np.linalg.eigh(bt.T.astype(np.float64) @ bt.astype(np.float64))
    order = np.argsort(lam)[::-1][:d]
    sig = np.sqrt(np.maximum(lam[order], 0.0))
    directions = bt @ (u[:, order] / np.where(sig > 0, sig, 1.0)).astype(np.float32)
    del bt
    return mean, np.ascontiguousarray(directions, dtype=np.float32), sig ** 2 / m


def _orthonormal(y: np.ndarray) -> np.ndarray:
    """An orthonormal basis ``(rows, k) float32`` of the columns of ``y`` (through the
    eigenvectors of the float64 Gram matrix ``y^T y``, a fraction of a QR's cost for the
    tall blocks of the fit; directions of relative energy below 1e-10 are dropped)."""
    lam, v = np.linalg.eigh(y.T.astype(np.float64) @ y.astype(np.float64))
    keep = lam > lam.max() * 1e-10 if lam.size and lam.max() > 0 else np.zeros(lam.size, bool)
    return (y @ (v[:, keep] / np.sqrt(lam[keep])).astype(np.float32)).astype(np.float32)


def whitening(eigenvalues: np.ndarray, whiten: float) -> np.ndarray:
    """``(d,) float32`` weights ``(lambda_i / lambda_1) ** (-whiten / 2)`` (Jegou and Chum 2012;
    eigenvalues below ``1e-6 lambda_1`` are taken at that floor); all ones for ``whiten = 0``."""
    lam = np.asarray(eigenvalues, np.float64)
    if whiten == 0 or not lam.size or not lam[0] > 0:
        return np.ones(lam.size, np.float32)
    rel = np.maximum(lam / lam[0], 1e-6)
    return (rel ** (-float(whiten) / 2.0)).astype(np.float32)


def project_rows(rows: _Rows, n: int, mean: np.ndarray, directions: np.ndarray,
                 weights: np.ndarray, normalise: bool) -> np.ndarray:
    """``(N, d) float32`` compact rows ``W P^T (x - mean)`` (L2-normalised when ``normalise``),
    a block of rows at a time."""
    z = np.empty((n, directions.shape[1]), np.float32)
    shift = mean @ directions
    for r0 in range(0, n, BLOCK_ROWS):
        r1 = min(n, r0 + BLOCK_ROWS)
        np.subtract(rows.block(r0, r1) @ directions, shift, out=z[r0:r1])
    z *= weights
    if normalise:
        norms = np.sqrt(np.einsum("ij,ij->i", z, z, dtype=np.float64)).astype(np.float32)
        z /= np.where(norms > 0, norms, 1.0)[:, None]
    return z


# -- the cache -------------------------------------------------------------------------
_CACHED = ("mean", "directions", "weights", "z")


def _load(path: Path, key: str, n: int, e: int) -> dict | None:
    """The cached arrays of ``key`` in ``path``; ``None`` when missing, stale or damaged."""
    got = load_keyed(path, key, _CACHED)
    if got is None:
        return None  # missing, damaged or foreign: fitted again and written over
    out = {name: np.ascontiguousarray(got[name], dtype=np.float32) for name in _CACHED}
    d = out["directions"].shape[1] if out["directions"].ndim == 2 else -1
    if out["mean"].shape != (e,) or out["directions"].shape != (e, d) or \
            out["weights"].shape != (d,) or out["z"].shape != (n, d) or \
            not all(np.isfinite(a).all() for a in (out["mean"], out["weights"])):
        return None
    return out


def _save(path: Path, key: str, arrays: dict) -> str:
    """``"saved"``, or ``"unwritable"`` with a warning: the matcher works either way."""
    try:
        save_keyed(path, key, **{name: arrays[name] for name in _CACHED})
        return "saved"
    except OSError as exc:
        print(f"edge: warning: cannot keep the VLAD query's projection in {path} "
              f"({exc.strerror or exc}); it will be fitted again at the next start",
              file=sys.stderr)
        return "unwritable"


# -- the matchers ---------------------------------------------------------------------
def _positive_int(what: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ConfigError(f"{what} must be a positive integer, got {value!r}")
    return int(value)


class CompactVladMatcher(ProjectedMatcher):
    """Hellinger queries by PCA-reduced rows and exact re-ranking (module docstring).

    Parameters
    ----------
    db : the loaded encodings of a Hellinger-scored model (``vlad``): rows in memory
        (``db.dense``) or in a file (``db.sidecar`` a :class:`DenseRowFile`, or the index's
        rows sidecar, :class:`~edge.index.mapped_rows.DenseRowFacts`, as
        ``Index.load_encodings(..., sidecar=True)`` gives them).
    dims : compact dimensions (256 by default; at most the fitted rows' count).
    rerank : rows re-ranked exactly per query (at least the ``k`` asked for).
    fit_rows : rows of the index the principal directions are fitted on.
    seed : seed of the row sample and of the randomised SVD.
    whiten : whitening exponent in [0, 1] (0: plain PCA; 1: full whitening, Jegou and
        Chum 2012; above 0 the whitened rows are re-normalised).
    power : power iterations of the randomised SVD.
    reference_rows : rows of the fixed sample whose median score stands for the whole
        index's (:attr:`QueryResult.reference`).
    cache : ``.npz`` file keeping the fit and the compact rows between runs; ``None``: fit
        every time.  :attr:`cache_status`: ``"loaded"``, ``"saved"``, ``"unwritable"`` or
        ``"off"``.
    """

    name = "projected"  # the query's name (edge.index.choose.QUERIES)

    def __init__(self, db: EncodingSet, dims: int = 256, rerank: int = 100,
                 fit_rows: int = 4096, seed: int = 0, whiten: float = 0.0, power: int = 1,
                 reference_rows: int = 1024, cache: str | Path | None = None) -> None:
        name = db.model.get("scoring")
        if name != "hellinger":
            raise ConfigError(
                f"CompactVladMatcher serves Hellinger-scored VLAD rows, not {name!r} encodings; "
                "use edge.index.fast.ProjectedMatcher for chi2 histograms and edge.index.Matcher "
                "for the others")
        if db.kind != "dense":
            raise ModelError(f"VLAD rows are stored dense, but these are {db.kind!r}; index the "
                             "passes again with the VLAD model")
        dims = _positive_int("dims", dims)
        rerank = _positive_int("rerank", rerank)
        fit_rows = _positive_int("fit_rows", fit_rows)
        if isinstance(power, bool) or not isinstance(power, int | np.integer) or power < 0:
            raise ConfigError(f"power must be a non-negative integer, got {power!r}")
        whiten = float(whiten)
        if not 0.0 <= whiten <= 1.0:
            raise ConfigError(f"whiten must lie in [0, 1] (0: plain PCA, 1: full whitening), "
                              f"got {whiten!r}")
        self._rows_of(db, "hellinger", rerank)
        self._ref_rows = np.linspace(0, self.n - 1, int(min(self.n, max(1, reference_rows))))\
            .astype(np.int64)
        self._rows = _Rows(db)
        self.whiten = whiten
        self.cache_status = "off"
        key = None
        if cache is not None:
            key = projection_fingerprint(db, format=CACHE_FORMAT, dims=dims, fit_rows=fit_rows,
                                         seed=int(seed), whiten=whiten, power=int(power))
        # what the windowed query keys its own derived files by (edge.index.windowed)
        self._cache_path, self._cache_key = (None if cache is None else Path(cache)), key
        if cache is not None:
            loaded = _load(Path(cache), key, self.n, self.dim)
            if loaded is not None:
                self._set(loaded)
                self.cache_status = "loaded"
                return
        mean, directions, lam = fit_pca(self._rows, self.n, dims, fit_rows, int(seed), int(power))
        weights = whitening(lam, whiten)
        z = project_rows(self._rows, self.n, mean, directions, weights, normalise=whiten > 0)
        arrays = {"mean": mean, "directions": directions, "weights": weights, "z": z}
        self._set(arrays)
        if cache is not None:
            self.cache_status = _save(Path(cache), key, arrays)

    def _set(self, arrays: dict) -> None:
        self._mean, self.projection = arrays["mean"], arrays["directions"]
        self._weights, self._z = arrays["weights"], arrays["z"]
        self.dims = self.projection.shape[1]
        self._shift = self._mean @ self.projection  # (d,) P^T mean

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays held for every query (compact rows, projection, mean, per-row facts)."""
        return int(self._z.nbytes + self.projection.nbytes + self._mean.nbytes +
                   self._weights.nbytes + self._route_code.nbytes + self._positions.nbytes)

    # -- scores ------------------------------------------------------------
    def _query(self, q: np.ndarray) -> np.ndarray:
        """``(E,) float64`` the Hellinger-normalised query (signed root, unit L2 norm)."""
        return scoring.hellinger_normalise(self.query_vector(q))

    def _vector(self, a: np.ndarray) -> np.ndarray:
        """``(d,) float32`` compact query of the normalised query ``a``: ``z . v`` orders the
        rows as their compact scores (plain PCA: ``x . a`` less the query's constant
        ``mean . a``; whitened: the cosine in the whitened space)."""
        v = a.astype(np.float32) @ self.projection
        if self.whiten > 0:
            v -= self._shift
        return v * self._weights

    def prepare(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(a, v)`` of the ``(E,)`` query ``q``: ``a (E,) float32`` the Hellinger-normalised
        query and ``v (dims,) float32`` its compact query (``z @ v`` are the compact scores)."""
        a = self._query(q)
        return a.astype(np.float32), self._vector(a)

    def compact_scores(self, q: np.ndarray) -> np.ndarray:
        """``(N,) float32`` compact scores of the ``(E,)`` query ``q``."""
        return self._z @ self._vector(self._query(q))

    def _exact(self, a: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(R,) float64`` exact Hellinger scores of the normalised query ``a (E,) float32``
        against ``rows``, read whole (``_Rows.scores``)."""
        rows = np.asarray(rows, np.int64)
        if not rows.size:
            return np.zeros(0, np.float64)
        return self._rows.scores(rows, np.asarray(a, np.float32))


class WindowedCompactVladMatcher(WindowedMatcher, CompactVladMatcher):
    """:class:`CompactVladMatcher` whose queries may score only the filter's window, with the
    plan, scale and full searches of :class:`~edge.index.windowed.WindowedMatcher`.

    Parameters: :class:`CompactVladMatcher`'s, then ``full_every``, ``full_every_s``, ``mass``,
    ``margin_m``, ``max_share``, ``background``, ``lost_at``, ``belief_rows``,
    ``jump_margin`` (and, where :class:`WindowedMatcher` has coarse full searches,
    ``cells`` and ``probes``) as :class:`WindowedMatcher`'s.
    """

    name = "windowed"  # the query's name (edge.index.choose.QUERIES)
    _vector = CompactVladMatcher._vector

    def __init__(self, db: EncodingSet, dims: int = 256, rerank: int = 100,
                 fit_rows: int = 4096, seed: int = 0, whiten: float = 0.0, power: int = 1,
                 full_every: int | None = None, full_every_s: float | None = 0.5,
                 mass: float = 0.99, margin_m: float = 1.0,
                 max_share: float = 0.5, reference_rows: int = 1024,
                 background: str = "median", lost_at: float = 0.5, cells: int | None = None,
                 probes: int = 32, belief_rows: int = 32, jump_margin: float = 0.25,
                 cache=None) -> None:
        CompactVladMatcher.__init__(self, db, dims=dims, rerank=rerank, fit_rows=fit_rows,
                                    seed=seed, whiten=whiten, power=power,
                                    reference_rows=reference_rows, cache=cache)
        self._cells_cache = cache
        coarse = {} if cells is None else {"cells": cells, "probes": probes}
        self._window_setup(full_every, full_every_s, mass, margin_m, max_share, reference_rows,
                           background, lost_at, **coarse, belief_rows=belief_rows,
                           jump_margin=jump_margin)


def exact_recall(matcher: CompactVladMatcher, queries: np.ndarray, exact) -> tuple[float, float]:
    """``(recall, median score ratio)`` of ``queries (Q, E)``: the share whose exact best row
    (``exact``: a :class:`~edge.index.query.Matcher` of the same rows) is among the
    matcher's candidates, and the median exact score of its answer over the exact best's."""
    hits, ratios = [], []
    for q in np.atleast_2d(queries):
        truth = exact.scores(q)
        best = int(np.argmax(truth))
        top, _ = matcher.candidates(q)
        hits.append(best in set(top.tolist()))
        ratios.append(float(truth[int(np.argmax(matcher.scores(q)))] / truth[best]))
    return float(np.mean(hits)), float(np.median(ratios))


__all__ = ["CompactVladMatcher", "DenseRowFile", "WindowedCompactVladMatcher", "exact_recall",
           "open_dense_rows", "write_dense_rows"]
