"""Fast chi2 queries: a compact projection of every row, exact re-ranking of the few that can win.

:class:`Matcher` scores a query against every row exactly; with HA-4000
histograms of about a thousand words each, the inverted file touches most
of the index's non-zeros, tens of milliseconds at the paper's 90,000 frames.
:class:`ProjectedMatcher` answers the same question in two steps:

1. **compact scores** for all ``N`` rows: each L2-normalised histogram
   ``b`` goes through an explicit feature map whose dot products
   approximate the chi2 kernel ``sum_i 2 a_i b_i / (a_i + b_i)`` (the
   homogeneous kernel map of order 1, three values a word, :func:`feature_map`;
   or the Hellinger map ``sqrt(b)``, whose dot products bound it from above)
   and is projected on its first ``dims`` principal directions (uncentred,
   a randomised SVD of at most ``fit_rows`` rows of the index itself, Halko
   et al. 2011), ``(N, dims) float32``.  A query costs one ``(N, dims) @
   (dims,)`` product;
2. **exact re-ranking**: the ``rerank`` rows with the best compact scores get
   their exact chi2 kernel from their sparse histograms (``O(rerank * nnz)``),
   and so do the ``rerank`` best rows by the query's rarest words
   (:mod:`edge.index.word_probe`, ``probe_words``): the compact ranking alone
   misses the exact best row for most queries at 90,000 frames.

The ``(N,)`` scores returned by :meth:`ProjectedMatcher.scores` are the
exact chi2 values on the re-ranked rows and, elsewhere, the compact scores
mapped onto the chi2 scale by the least-squares line fitted on the re-ranked
rows (so a temporal filter that turns scores into likelihoods sees one
scale).  The best match is therefore exact whenever the true best row is
among the ``rerank`` candidates; ``recall_at`` measures how often it is.

:meth:`query` has :meth:`Matcher.query`'s semantics (top-k, route
restriction, confidence) with routes held as integer codes, which avoids
comparing ``N`` strings per query.

Memory: ``N * dims * 4`` bytes for the projections (12 MB for 90,000 rows
at the default 32 dims) and ``N * 4`` for the rows' inverse norms besides
the sparse rows, which are used as stored (normalised where they are read:
the re-ranked rows), 8 bytes a posting of the rare words (10 % of the
non-zeros: about 60 MB at 90,000 HA-4000 frames) and, from the index's rows sidecar
(:mod:`edge.index.sidecar`), read from its file row by row, so they need not
be resident at all.  Fit: ``F`` dense ``(rows, K) @ (K, dims)`` products per
block of rows (``F`` = 3 values a word for the chi2 map; about 7 s of one
x86 core for 90,000 rows, most of it the feature map of every stored
value).  With ``cache=PATH`` the projection and the projected rows are kept
in ``PATH`` (``.npz``) under a fingerprint of the rows and the parameters
(:func:`projection_fingerprint`: the sidecar's content key, or a hash of
every row), so the next start with the same index loads them instead.
NumPy only (device side).
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

from edge import scoring
from edge.errors import ConfigError, ModelError
from edge.index.keyed_arrays import kept_beside, load_keyed, save_keyed
from edge.index.mapped_rows import inverse_row_norms
from edge.index.query import Matcher, QueryResult, likelihood_spread_ok, likelihoods, top_k
from edge.index.ranking import top_rows
from edge.index.store import EncodingSet
from edge.index.word_probe import PROBE_SHARE, PROBE_WORDS, RareWordProbe


def _csr(db: EncodingSet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``indptr (N+1,) int64, words (nnz,) integer, values (nnz,) float32`` of the rows
    (the stored arrays themselves where their types allow: no copies of a large index)."""
    if db.kind == "sparse":
        words = np.asarray(db.words)
        if words.dtype.kind not in "iu":
            words = words.astype(np.int64)
        return (np.asarray(db.indptr, np.int64), words, np.asarray(db.values, np.float32))
    nz = db.dense != 0
    indptr = np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int64)
    return indptr, np.nonzero(nz)[1].astype(np.int64), db.dense[nz].astype(np.float32)


def _block_dense(indptr, words, values, r0: int, r1: int, dim: int, base: int = 0
                 ) -> np.ndarray:
    """Rows ``r0:r1`` as a dense ``(r1 - r0, dim) float32`` block; ``values`` are indexed
    like ``words`` less ``base`` (the block's own values when ``base = indptr[r0]``)."""
    lo, hi = int(indptr[r0]), int(indptr[r1])
    out = np.zeros((r1 - r0, dim), np.float32)
    rows = np.repeat(np.arange(r1 - r0), np.diff(indptr[r0:r1 + 1]))
    out[rows, words[lo:hi]] = values[lo - base:hi - base]
    return out


FEATURES = ("chi2", "hellinger")
#: Sampling period of the chi2 map (VLFeat's default for order 1: 2 pi / (5.86 + 3.65)).
CHI2_PERIOD = 2.0 * np.pi / (5.86 + 3.65)


def feature_map(values: np.ndarray, feature: str = "chi2") -> np.ndarray:
    """Explicit feature map of positive histogram values ``(n,) -> (n, F) float32``.

    ``"chi2"``: the homogeneous kernel map of order 1 of the additive chi2
    kernel ``2xy / (x + y)`` (Vedaldi and Zisserman, PAMI 2012; VLFeat
    ``vl_homkermap``, uniform window): ``sqrt(L k(0) x)``,
    ``sqrt(2 L k(L) x) cos(L log x)``, ``sqrt(2 L k(L) x) sin(L log x)`` with
    ``k(l) = sech(pi l)`` and period ``L`` = :data:`CHI2_PERIOD`, so that
    ``<psi(x), psi(y)>`` approximates ``2xy / (x + y)``.  ``"hellinger"``:
    ``sqrt(x)`` (an upper bound of the chi2 terms).
    """
    x = np.asarray(values, np.float32)
    if feature == "hellinger":
        return np.sqrt(x)[:, None]
    lam = np.float32(CHI2_PERIOD)
    k1 = np.float32(1.0 / np.cosh(np.pi * CHI2_PERIOD))
    out = np.empty((x.size, 3), np.float32)
    root = np.sqrt(x)
    np.multiply(root, np.sqrt(lam), out=out[:, 0])
    ang = np.log(np.maximum(x, np.float32(1e-30)))
    ang *= lam
    c = root * np.sqrt(np.float32(2.0) * lam * k1)
    np.multiply(c, np.cos(ang), out=out[:, 1])
    np.multiply(c, np.sin(ang), out=out[:, 2])
    return out


def fit_projection(rows: np.ndarray, dims: int, seed: int = 0, power: int = 2) -> np.ndarray:
    """First ``dims`` right singular vectors of ``rows (M, K)``: ``(K, dims) float32``.

    Randomised range finder with ``power`` power iterations (Halko, Martinsson
    and Tropp, SIAM Review 2011, Alg. 4.4), uncentred.
    """
    x = np.asarray(rows, np.float32)
    m, k = x.shape
    dims = int(min(dims, m, k))
    rng = np.random.default_rng(seed)
    over = min(k, dims + 10)
    y = x @ rng.standard_normal((k, over)).astype(np.float32)
    q, _ = np.linalg.qr(y)
    for _ in range(power):
        q, _ = np.linalg.qr(x.T @ q)
        q, _ = np.linalg.qr(x @ q)
    _, _, vt = np.linalg.svd(q.T @ x, full_matrices=False)
    return np.ascontiguousarray(vt[:dims].T, dtype=np.float32)


#: Version of the cache file's layout (:func:`projection_fingerprint` includes it).
CACHE_FORMAT = "edge-projection/1"


def projection_fingerprint(db: EncodingSet, **params) -> str:
    """sha256 over the rows of ``db`` (model, sparse layout and values, as stored) and
    the projection's ``params``: a cache file is used only for exactly these rows.

    Rows that carry a ``content_key`` (rows of the index's sidecar, whose key names the
    checksummed passes they hold, :mod:`edge.index.sidecar`) are named by it instead of
    being hashed: no row is read."""
    h = hashlib.sha256()
    h.update(repr((CACHE_FORMAT, db.model.get("sha256"), db.kind, db.dim, len(db),
                   sorted(params.items()))).encode())
    if db.sidecar is not None:
        h.update(b"content-key " + db.sidecar.content_key.encode())
        return h.hexdigest()
    arrays = (db.indptr, db.words, db.values) if db.kind == "sparse" else (db.dense,)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(repr((a.dtype.str, a.shape)).encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def _load_projection(path: Path, key: str, n: int):
    """``(projection, z)`` from ``path`` if it holds ``key``'s; ``None`` otherwise."""
    got = load_keyed(path, key, ("projection", "z"))
    if got is None:
        return None  # missing, damaged or foreign: fit again and overwrite it
    proj, rows = got["projection"].astype(np.float32), got["z"].astype(np.float32)
    if proj.ndim != 2 or rows.ndim != 2 or rows.shape[0] != n or rows.shape[1] != proj.shape[1]:
        return None
    return np.ascontiguousarray(proj), np.ascontiguousarray(rows)


def _save_projection(path: Path, key: str, projection: np.ndarray, z: np.ndarray) -> str:
    """Write the cache atomically; ``"saved"``, or ``"unwritable"`` (with a warning on
    standard error) when the directory cannot take it: the matcher works either way."""
    try:
        save_keyed(path, key, projection=projection, z=z)
        return "saved"
    except OSError as exc:
        print(f"edge: warning: cannot keep the query's projection in {path} ({exc.strerror}); "
              "it will be fitted again at the next start", file=sys.stderr)
        return "unwritable"


def _fit(indptr, words, values, inv, dim: int, dims: int, fit_rows: int, seed: int,
         feature: str) -> tuple[np.ndarray, np.ndarray]:
    """``(projection (F * K, d), z (N, d))`` of the sparse rows ``values`` scaled by their
    inverse norms ``inv`` (module docstring).  The rows are normalised and feature-mapped
    a block at a time, so temporary memory is bounded by the block, not the index."""
    n = indptr.size - 1
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(n, size=min(n, int(fit_rows)), replace=False))
    lens = indptr[pick + 1] - indptr[pick]
    at = np.repeat(indptr[pick] - np.cumsum(np.r_[0, lens[:-1]]), lens) + np.arange(lens.sum())
    feats = feature_map(np.multiply(values[at], np.repeat(inv[pick], lens), dtype=np.float32),
                        feature)  # (sampled nnz, F)
    f = feats.shape[1]
    sample = np.zeros((pick.size, dim * f), np.float32)
    cols = (words[at, None] * f + np.arange(f)).ravel()
    sample[np.repeat(np.arange(pick.size), lens * f), cols] = feats.ravel()
    projection = fit_projection(sample, int(dims), seed)  # (F * K, d)
    del sample, feats
    z = np.zeros((n, projection.shape[1]), np.float32)
    parts = [np.ascontiguousarray(projection[j::f]) for j in range(f)]
    for r0 in range(0, n, 2048):  # one (rows, K) block per feature
        r1 = min(n, r0 + 2048)
        lo, hi = int(indptr[r0]), int(indptr[r1])
        block = np.multiply(values[lo:hi], np.repeat(inv[r0:r1], np.diff(indptr[r0:r1 + 1])),
                            dtype=np.float32)
        feats = feature_map(block, feature)  # (block nnz, F)
        for j, pj in enumerate(parts):
            z[r0:r1] += _block_dense(indptr, words, feats[:, j], r0, r1, dim, lo) @ pj
    return projection, z


def calibration_line(compact: np.ndarray, exact: np.ndarray) -> tuple[float, float]:
    """Least-squares ``(slope, intercept)`` of ``exact`` on ``compact`` scores (both ``(R,)``);
    ``(1, 0)`` when fewer than two candidates or all compact scores equal."""
    x = np.asarray(compact, np.float64)
    y = np.asarray(exact, np.float64)
    if x.size < 2:
        return 1.0, 0.0
    dx = x - x.mean()
    var = float(dx @ dx)
    if not var > 0:
        return 1.0, 0.0
    slope = float(dx @ (y - y.mean())) / var
    return slope, float(y.mean() - slope * x.mean())


class ProjectedMatcher(Matcher):
    """chi2 queries by compact projections and exact re-ranking (module docstring).

    Parameters
    ----------
    db : the loaded encodings of a chi2-scored model (``ha`` or ``ha_cells``).
    dims : projection dimensions (32 by default; 16 to 256 are sensible).
    rerank : rows re-ranked exactly per query (at least the ``k`` asked for).
    fit_rows : rows of the index used to fit the projection.
    seed : seed of the row sample and of the randomised SVD.
    feature : ``"chi2"`` (explicit chi2 map, 3 values a word) or ``"hellinger"``
        (``sqrt``, 1 value a word); see :func:`feature_map`.
    reference_rows : rows of a fixed sample, spread over the index, whose
        median score stands for the whole index's median (the likelihoods'
        reference, :attr:`QueryResult.reference`): a median of 1,024 values
        instead of ``N`` per query.
    cache : ``.npz`` file keeping the fitted projection and projected rows
        between runs (module docstring); ``None``: fit every time.
        :attr:`cache_status` says ``"loaded"``, ``"saved"``, ``"unwritable"``
        or ``"off"``.  The rare words' postings are kept beside it
        (``<cache>.probe-<share>.postings``, mapped when loaded).
    probe_words : a query also re-ranks exactly the ``rerank`` best rows by the chi2 terms
        of its ``probe_words`` rarest-weighted words (:mod:`edge.index.word_probe`;
        0: only the compact ranking's).
    probe_share : the words whose postings are kept: the rarest, holding this share of
        the index's non-zeros (8 bytes a posting).
    """

    name = "projected"  # the query's name (edge.index.choose.QUERIES)
    probe: RareWordProbe | None = None  # the rare words' postings (None: no word probe)
    probe_words = 0

    def _rows_of(self, db: EncodingSet, scoring: str, rerank: int) -> None:
        """:class:`Matcher`'s attributes of ``db``'s rows, without its inverted file: ``db``,
        ``scoring``, ``n``, ``dim``, ``route_names``, ``rerank`` (at most ``n``), the rows'
        route codes ``(N,) int32`` and positions ``(N,) float64``; every subclass sets them here."""
        self.db = db
        self.scoring = scoring
        self.n = len(db)
        self.dim = db.dim
        self.route_names = sorted(set(db.routes))
        if self.n == 0:
            raise ModelError("the index holds no encodings of this model; index some passes first")
        self.rerank = int(min(rerank, self.n))
        code = {r: i for i, r in enumerate(self.route_names)}
        self._route_code = np.array([code[r] for r in db.routes], dtype=np.int32)
        self._positions = np.asarray(db.positions, np.float64)

    def __init__(self, db: EncodingSet, dims: int = 32, rerank: int = 100,
                 fit_rows: int = 4000, seed: int = 0, feature: str = "chi2",
                 reference_rows: int = 1024, cache: str | Path | None = None,
                 probe_words: int = PROBE_WORDS, probe_share: float = PROBE_SHARE) -> None:
        name = db.model.get("scoring")
        if feature not in FEATURES:
            raise ConfigError(f"unknown feature map {feature!r}; choose one of {', '.join(FEATURES)}")
        if name != "chi2":
            raise ConfigError(
                f"ProjectedMatcher serves chi2-scored histograms, not {name!r} encodings; "
                "use edge.index.Matcher for them"
            )
        for what, value in (("dims", dims), ("rerank", rerank), ("fit_rows", fit_rows)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ConfigError(f"{what} must be a positive integer, got {value!r}")
        if isinstance(probe_words, bool) or not isinstance(probe_words, int | np.integer) \
                or probe_words < 0:
            raise ConfigError(f"probe_words must be an integer >= 0 (0: no word probe), got "
                              f"{probe_words!r}")
        if isinstance(probe_share, bool) or not isinstance(probe_share, int | float) \
                or not 0 < probe_share <= 1:
            raise ConfigError(f"probe_share must lie in (0, 1], got {probe_share!r}")
        self._rows_of(db, "chi2", rerank)
        self.fit_rows, self.seed = int(fit_rows), int(seed)
        facts = db.sidecar if db.kind == "sparse" else None  # edge.index.mapped_rows.RowFacts
        if facts is not None:
            # rows of the index's sidecar: their words and values stay in its file (read
            # row by row when re-ranked; whole only for a fit)
            indptr, words, values = np.asarray(db.indptr, np.int64), None, None
            lowest, self._inv = facts.value_min, facts.inv_norms
            self._read_rows = facts.read_rows
        else:
            indptr, words, values = _csr(db)
            lowest = float(values.min()) if values.size else None
            self._read_rows = None
        if lowest is not None and lowest < 0:
            raise ModelError("chi2 scoring needs non-negative histograms; use hellinger for VLAD")
        if facts is None:
            # the rows as stored and their inverse norms: normalised where they are read
            # (the re-ranked rows), so the stored values are neither copied nor all read
            self._inv = inverse_row_norms(indptr, values)
        self._indptr, self._words, self._values = indptr, words, values
        self.feature = feature
        self._ref_rows = np.linspace(0, self.n - 1, int(min(self.n, max(1, reference_rows))))\
            .astype(np.int64)
        key = None
        self.cache_status = "off"
        self._cache_path = None if cache is None else Path(cache)
        if cache is not None:
            key = projection_fingerprint(db, dims=int(dims), fit_rows=int(fit_rows),
                                         seed=int(seed), feature=feature)
        self._cache_key = key  # names these rows and this projection (None: no cache)
        loaded = None if cache is None else _load_projection(Path(cache), key, self.n)
        if loaded is not None:
            self.projection, self._z = loaded
            self.dims = self.projection.shape[1]
            self.cache_status = "loaded"
        else:
            if words is None:
                indptr, words, values = _csr(db)
            self.projection, self._z = _fit(indptr, words, values, self._inv, self.dim,
                                            int(dims), int(fit_rows), int(seed), feature)
            self.dims = self.projection.shape[1]
            if cache is not None:
                self.cache_status = _save_projection(Path(cache), key, self.projection, self._z)
        self.probe_words = int(probe_words)
        if self.probe_words:
            self.probe = self._word_probe(float(probe_share), (indptr, words, values))

    def _word_probe(self, share: float, csr) -> RareWordProbe:
        """The rare words' postings, loaded from beside the cache or built (and kept there;
        a file that cannot be written costs a warning)."""
        key = None if self._cache_key is None else \
            hashlib.sha256(f"{self._cache_key}/probe/{share!r}".encode()).hexdigest()

        def build() -> RareWordProbe:
            indptr, words, values = csr
            if words is not None:
                return RareWordProbe.build(indptr, words, values, self._inv, self.dim, share,
                                           key)
            # rows of the index's sidecar: read a block at a time, never all at once
            return RareWordProbe.from_blocks(
                lambda r0, r1: self._read_rows(np.arange(r0, r1, dtype=np.int64)),
                self.n, self._inv, self.dim, share, key)

        return kept_beside(self._cache_path, f"probe-{share:g}.postings", key, self.n,
                           RareWordProbe.load, build, "the rare words' postings")

    # -- scores ------------------------------------------------------------
    def prepare(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(a, v)`` of the ``(K,)`` query ``q``: ``a (K,) float32`` the L2-normalised
        histogram and ``v (dims,) float32`` its projected feature map (``z @ v`` are the
        compact scores): the feature map of the query's non-zero words times their
        ``F`` rows each of the projection, gathered (a fifth of the projection's memory
        for a frame of 800 words, which the encoder has just pushed out of the cache)."""
        a = self._query(q).astype(np.float32)
        nz = np.flatnonzero(a)
        feats = feature_map(a[nz], self.feature)  # (n, F)
        rows = self.projection.reshape(self.dim, -1)[nz]  # (n, F * dims): word-major rows
        return a, feats.ravel() @ rows.reshape(-1, self.projection.shape[1])

    def feature_vector(self, a: np.ndarray) -> np.ndarray:
        """``(F * K,) float32`` the feature map of the normalised query ``a (K,)``, dense."""
        nz = np.flatnonzero(a)
        feats = feature_map(a[nz], self.feature)
        phi = np.zeros((self.dim, feats.shape[1]), np.float32)
        phi[nz] = feats
        return phi.ravel()

    def compact_scores(self, q: np.ndarray) -> np.ndarray:
        """``(N,) float32`` projected feature-map scores of the ``(K,)`` query ``q``."""
        return self._z @ self.prepare(q)[1]

    def exact_scores(self, q: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(len(rows),) float64`` exact chi2 kernel of ``q`` against ``rows``."""
        return self._exact(self._query(q).astype(np.float32), np.asarray(rows, np.int64))

    def _row_values(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lengths (R,), words, values)`` of ``rows``, concatenated in their order (from
        the rows sidecar's file when the rows came from one)."""
        if self._read_rows is not None:
            return self._cached_rows(rows)
        lo, hi = self._indptr[rows], self._indptr[rows + 1]
        if rows.size == 0:
            return hi - lo, self._words[:0], self._values[:0]
        spans = list(zip(lo.tolist(), hi.tolist(), strict=True))  # R slices: no index arrays
        return (hi - lo, np.concatenate([self._words[a:b] for a, b in spans]),
                np.concatenate([self._values[a:b] for a, b in spans]))

    #: Rows of the sidecar's file kept after they were read (about 5 kB each for HA-4000):
    #: consecutive frames re-rank mostly the same rows of the window.
    ROW_CACHE = 2048

    def _cached_rows(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:attr:`RowFacts.read_rows` of ``rows`` through a cache of the last
        :attr:`ROW_CACHE` rows read (checked when read; the oldest are dropped first)."""
        cache = self.__dict__.setdefault("_row_cache", {})
        order = rows.tolist()
        missing = [r for r in dict.fromkeys(order) if r not in cache]
        if missing:
            lens, words, values = self._read_rows(np.asarray(missing, np.int64))
            ends = np.cumsum(lens).tolist()
            starts = [0, *ends[:-1]]
            for r, a, b in zip(missing, starts, ends, strict=True):
                cache[r] = (words[a:b].copy(), values[a:b].copy())  # not views of the block
        got = [cache[r] for r in order]
        if len(cache) > self.ROW_CACHE:
            wanted = set(order)
            for old in list(cache)[:len(cache) - self.ROW_CACHE]:
                if old not in wanted:
                    del cache[old]
        lens = np.array([w.size for w, _ in got], np.int64)
        if not got:
            return lens, np.zeros(0, np.uint16), np.zeros(0, np.float32)
        return (lens, np.concatenate([w for w, _ in got]), np.concatenate([v for _, v in got]))

    def _exact(self, a: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(R,) float64`` exact chi2 of the normalised ``a (K,) float32`` against ``rows``:
        the terms ``a b / (a + b)`` in float32, summed per row in float64, times 2."""
        lens, words, values = self._row_values(rows)
        b = np.multiply(values, np.repeat(self._inv[rows], lens), dtype=np.float32)
        aw = np.take(a, words)  # half the time of a[words] with uint32 words
        terms = aw * b
        b += aw  # stored values are > 0, so aw + b > 0 and aw = 0 gives a zero term
        np.divide(terms, b, out=terms)
        out = np.zeros(rows.size, np.float64)
        nz = lens > 0
        if terms.size:
            out[nz] = np.add.reduceat(terms, (np.cumsum(lens) - lens)[nz], dtype=np.float64)
        out *= 2.0
        return out

    def _query(self, q: np.ndarray) -> np.ndarray:
        q = self.query_vector(q)
        if q.size and q.min() < 0:
            raise ModelError("chi2 scoring needs a non-negative query histogram")
        return scoring.l2_normalise(q)

    def candidates(self, q: np.ndarray, mask: np.ndarray | None = None):
        """``(rows, compact)``: the rows a query scores exactly (the ``rerank`` best by
        compact score, then the word probe's that reach the lowest of those: see
        :meth:`_scored`) and all compact scores."""
        _, rows, c, _ = self._scored(*self.prepare(q), mask)
        return rows, c

    @staticmethod
    def _probed(top: np.ndarray, mask: np.ndarray | None, also: np.ndarray | None = None,
                found: np.ndarray | None = None) -> np.ndarray | None:
        """``(M,) int64`` rows to score exactly besides the candidates ``top``: ``also`` and
        the word probe's rows ``found``, those not in ``top`` (inside ``mask``), sorted;
        ``None`` when there are none."""
        parts = [] if also is None or not len(also) else [np.asarray(also, np.int64)]
        if found is not None:
            parts.append(found)
        if not parts:
            return None
        more = np.setdiff1d(np.concatenate(parts), top)
        if mask is not None:
            more = more[mask[more]]
        return more

    def _candidates(self, v: np.ndarray, mask: np.ndarray | None):
        c = self._z @ v
        if mask is not None:
            c = np.where(mask, c, -np.inf).astype(np.float32)
        top = top_rows(c, self.rerank)
        if mask is not None:
            top = top[np.isfinite(c[top])]
        return top, c

    def scores(self, q: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """``(N,) float64`` scores: exact chi2 on the candidates, calibrated compact elsewhere."""
        return self._scores(q, mask)[0]

    def _scores(self, q: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return self._scored(*self.prepare(q), mask)[:2]

    def _scored(self, a: np.ndarray, v: np.ndarray, mask: np.ndarray | None,
                exact_rows: np.ndarray | None = None, probe: bool = True):
        """``(scores (N,) float64, rows scored exactly, compact (N,) float32, (slope, intercept,
        lowest exact score of the candidates))`` of the prepared query (:meth:`prepare`).

        ``exact_rows``: rows scored exactly besides the ``rerank`` candidates (those inside
        ``mask``), for example the temporal filter's heaviest rows, whose likelihoods weigh
        most in its update.  The word probe's rows (``probe=False``: none) are scored
        exactly and keep that score when it reaches the candidates' lowest: they are
        candidates the compact ranking missed; the others are scored as every row that
        was not re-ranked, so the exact scores of chance matches elsewhere do not stand
        out of the calibrated ones around them.  The calibration line and the cap
        (``lowest``) are the candidates'.  The rows scored exactly are the candidates,
        then the others kept, sorted; no other row scores above the candidates' lowest."""
        top, c = self._candidates(v, mask)
        n_top = top.size
        found = self.probe.top(a, self.rerank, self.probe_words) \
            if probe and self.probe is not None else None
        more = self._probed(top, mask, exact_rows, found)
        rows = top if more is None else np.concatenate([top, more])
        exact = self._exact(a, rows)
        slope, icpt = calibration_line(c[top], exact[:n_top])
        slope = max(float(slope), 0.0)
        low = exact[:n_top].min() if n_top else (exact.min() if exact.size else -np.inf)
        s = np.multiply(c, slope, dtype=np.float64)
        s += icpt
        if mask is not None:
            s[~mask] = -np.inf
        # never rank a row not scored exactly above a candidate
        np.minimum(s, low, out=s)
        if found is not None and more is not None and more.size:
            asked = np.zeros(more.size, bool) if exact_rows is None else \
                np.isin(more, np.asarray(exact_rows, np.int64))
            keep = np.r_[np.ones(n_top, bool), asked | (exact[n_top:] >= low)]
            rows, exact = rows[keep], exact[keep]
        s[rows] = exact
        return s, rows, c, (slope, icpt, low)

    def recall_at(self, queries: np.ndarray, exact: Matcher | None = None) -> float:
        """Share of ``queries (Q, K)`` whose exact best row is among the candidates."""
        exact = exact or Matcher(self.db)
        hits = [int(np.argmax(exact.scores(q))) in set(self.candidates(q)[0].tolist())
                for q in np.atleast_2d(queries)]
        return float(np.mean(hits))

    # -- queries -----------------------------------------------------------
    def query(self, q: np.ndarray, k: int = 5, route: str | None = None,
              radius_m: float = 2.0, sharpness: float = 8.0,
              exact_rows: np.ndarray | None = None) -> QueryResult:
        """As :meth:`edge.index.Matcher.query`, with the fast scores.

        The confidence's likelihoods (:func:`edge.index.query.likelihoods`) are summed
        from the compact scores in float32 (``exp`` of a line in them, the calibration
        line folded in) and exactly on the re-ranked rows and the rows near the best; the
        rows near the best are found by position on its route (:meth:`near_rows`), not
        by a test of every row.  ``exact_rows``: rows scored exactly as well as the
        re-ranked ones (:meth:`_scored`)."""
        return self._answer(*self.prepare(q), k, route, radius_m, sharpness, exact_rows)

    def _answer(self, a: np.ndarray, v: np.ndarray, k: int, route: str | None,
                radius_m: float, sharpness: float,
                exact_rows: np.ndarray | None = None, probe: bool = True) -> QueryResult:
        """:meth:`query` of the prepared query ``(a, v)`` (:meth:`prepare`)."""
        mask = None
        if route is not None:
            self._check_route(route)
            mask = self._route_code == self.route_names.index(route)
        s, cand, c, line = self._scored(a, v, mask, exact_rows, probe)
        # every row outside the candidates scores at most the lowest candidate
        matches = [self._match(int(i), float(s[i])) for i in top_k(s, k, cand)]
        best = matches[0]
        ref = self.reference(s)
        near = self.near_rows(best.route, best.position_m, radius_m)
        conf = self._confidence(s, c, cand, near, mask, line, ref, best.score, sharpness)
        return QueryResult(best.route, best.position_m, best.score, conf, matches, s, ref)

    def _confidence(self, s, c, cand, near, mask, line, ref: float, best: float,
                    sharpness: float) -> float:
        """:func:`edge.index.query.confidence` of the likelihoods of ``s`` (median ``ref``,
        spread ``best - ref``) on ``near``: the non-candidates' likelihoods from their compact
        scores ``c`` by the calibration ``line`` ``(slope, intercept, lowest exact)``."""
        spread = best - ref
        if not likelihood_spread_ok(spread):  # every likelihood 1
            total = self.n if mask is None else int(mask.sum())
            return float(near.size / total) if total else 0.0
        slope, icpt, low = line
        a = np.float32(sharpness * slope / spread)
        with np.errstate(invalid="ignore"):  # 0 x -inf outside a route's mask: set below
            e = np.multiply(c, a, dtype=np.float32)
        e += np.float32(sharpness * ((icpt - ref) / spread - 1.0))
        np.minimum(e, np.float32(sharpness * ((low - ref) / spread - 1.0)), out=e)
        np.exp(e, out=e)
        if mask is not None:
            e[~mask] = 0.0
        lik = likelihoods(s[cand], sharpness, ref, spread)
        total = float(e.sum(dtype=np.float64)) - float(e[cand].sum(dtype=np.float64)) \
            + float(lik.sum())
        here = float(likelihoods(s[near], sharpness, ref, spread).sum())
        return here / total if total > 0 else 0.0

    def near_rows(self, route: str, position_m: float, radius_m: float) -> np.ndarray:
        """Rows of ``route`` within ``radius_m`` of ``position_m`` (ascending): two binary
        searches in the rows sorted by route and position (``(N,)`` order and positions,
        made at the first call)."""
        if getattr(self, "_by_place", None) is None:
            order = np.lexsort((self._positions, self._route_code))
            code = self._route_code[order]
            bounds = np.searchsorted(code, np.arange(len(self.route_names) + 1))
            self._by_place = (order.astype(np.int32 if self.n < 2**31 else np.int64),
                              self._positions[order], bounds)
        order, pos, bounds = self._by_place
        r = self.route_names.index(route)
        lo, hi = int(bounds[r]), int(bounds[r + 1])
        seg = pos[lo:hi]
        i0 = lo + int(np.searchsorted(seg, position_m - radius_m, side="left"))
        i1 = lo + int(np.searchsorted(seg, position_m + radius_m, side="right"))
        # the test of Matcher.query itself on the rows at the ends (rounding of the bounds)
        rows = np.sort(order[max(lo, i0 - 1):min(hi, i1 + 1)]).astype(np.int64)
        return rows[np.abs(self._positions[rows] - position_m) <= radius_m]

    def reference(self, scores: np.ndarray) -> float:
        """The median of ``scores (N,)`` over the fixed reference sample (its finite values;
        all finite scores if the sample has none)."""
        s = scores[self._ref_rows]
        s = s[np.isfinite(s)]
        if not s.size:
            s = scores[np.isfinite(scores)]
        return float(np.median(s)) if s.size else float("nan")


def projected_kernel(queries: np.ndarray, database: np.ndarray, dims: int = 32, rerank: int = 100,
                     seed: int = 0) -> np.ndarray:
    """The fast path's chi2 scores as a plain ``(Q, N) float32`` matrix.

    ``queries (Q, K)`` and ``database (N, K)`` are non-negative histograms;
    row ``i`` is :meth:`ProjectedMatcher.scores` of query ``i`` against the
    database (exact chi2 on its ``rerank`` candidates, calibrated compact
    scores elsewhere), shaped like :func:`edge.evaluate.kernels.kernel`'s
    ``"chi2"`` matrix so an evaluation can put the fast path beside the exact one.
    """
    from edge.index.store import EncodingSet

    db = np.atleast_2d(np.asarray(database, np.float32))
    q = np.atleast_2d(np.asarray(queries, np.float32))
    if q.shape[1] != db.shape[1]:
        raise ModelError(f"query histograms have {q.shape[1]} words but the database's "
                         f"{db.shape[1]}; encode both with the same vocabulary")
    n = len(db)
    rows = EncodingSet(model={"sha256": "0" * 64, "scoring": "chi2", "encoding": "ha"},
                       kind="dense", dim=db.shape[1], frame_ids=np.arange(n),
                       frame_idx=np.arange(n), pass_ids=np.zeros(n, object),
                       routes=np.full(n, "route", object), positions=np.zeros(n), dense=db)
    m = ProjectedMatcher(rows, dims=dims, rerank=rerank, seed=seed)
    return np.stack([m.scores(x) for x in q]).astype(np.float32) if len(q) else \
        np.zeros((0, n), np.float32)
