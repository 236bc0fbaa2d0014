"""Queries against an in-memory copy of the index: best route, position, top-k, confidence.

:class:`Matcher` is built once from an :class:`~edge.index.store.EncodingSet`
and answers one query encoding at a time.  Scores are exactly those of
:mod:`edge.scoring` (larger is closer):

- chi2 (HA histograms): rows are L2-normalised at load and turned into an
  *inverted file* (for each word, the rows containing it and their values,
  CSC layout).  The exact kernel ``sum_i 2 a_i b_i / (a_i + b_i)`` needs only
  the words shared by query and row, so a query costs
  ``O(sum over the query's words w of |postings(w)|)`` = ``O(N * s)``, where
  ``s`` is the mean number of words a database row shares with the query
  (``s <= min(nnz_q, nnz_row)``), plus ``O(N)`` for the top-k.  Memory:
  8 bytes per stored non-zero.
- Hellinger (VLAD): rows are signed-square-rooted and L2-normalised at load;
  a query is one ``(N, E) @ (E,)`` product, ``O(N * E)``.
- Euclidean (LW_COLOR): ``|x|^2 - 2 x.q + |q|^2`` with row norms kept,
  ``O(N * E)``.

The confidence of a single-frame answer is the share of the score
likelihood (:func:`likelihoods`) that falls on the best route within
``radius_m`` of the best position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from edge import scoring
from edge.errors import ConfigError, ModelError
from edge.index.store import EncodingSet


def likelihoods(scores: np.ndarray, sharpness: float = 8.0,
                median: float | None = None, spread: float | None = None) -> np.ndarray:
    """Turn similarity scores ``(N,)`` into likelihoods ``(N,)`` in ``(0, 1]``, best = 1.

    Scale-free: ``z = (s - median) / spread`` with ``spread = max - median``
    puts the median row at 0 and the best at 1, then
    ``L = exp(sharpness * (z - 1))``.  The scores' own scale (chi2 near 1,
    Hellinger in -1..1, negative distances) does not matter; ``sharpness``
    sets how much better the best must be to dominate (``exp(-sharpness)``
    is the likelihood of a median row).  ``median``: a known (or estimated)
    median of the scores, ``None`` computes it; ``spread``: a known margin
    of the best over the median (a windowed query scores only some rows),
    ``None`` takes these scores' best.  When the spread is not a finite
    positive number nothing stands out, and every likelihood is 1.

    This is the one likelihood of ``edge``: the matchers' confidence and the
    temporal filter's observation model (:mod:`edge.localize.filter`) use it.
    """
    s = np.asarray(scores, dtype=np.float64)
    med = np.median(s) if median is None else float(median)
    spread = s.max() - med if spread is None else float(spread)
    if not likelihood_spread_ok(spread):
        return np.ones_like(s)
    return np.exp(sharpness * ((s - med) / spread - 1.0))


def likelihood_spread_ok(spread: float | None) -> bool:
    """Whether ``spread`` (best minus median score) can scale likelihoods: finite and > 0."""
    return spread is not None and bool(np.isfinite(spread)) and spread > 0


def top_k(scores: np.ndarray, k: int, candidates: np.ndarray | None = None,
          ids: np.ndarray | None = None) -> np.ndarray:
    """Indices into ``scores (N,)`` of the ``k`` best, best first; equal scores by ``ids``.

    ``candidates``: indices known to hold the ``k`` best when there are at
    least ``k`` of them (every other entry scores no more than the lowest
    candidate: a re-ranked shortlist); ``None`` looks at every entry.
    ``ids`` (default the indices themselves) break ties, lowest first, so
    the best is ``np.argmax``'s answer: the first of the highest scores.
    """
    s = np.asarray(scores)
    k = max(1, min(int(k), s.size))
    if candidates is not None and k <= len(candidates):
        pool = np.asarray(candidates, np.int64)
    elif k < s.size:
        cut = np.partition(s, s.size - k)[s.size - k]
        pool = np.flatnonzero(s >= cut)
    else:
        pool = np.arange(s.size)
    key = pool if ids is None else np.asarray(ids)[pool]
    return pool[np.lexsort((key, -s[pool]))[:k]]


def confidence(lik: np.ndarray, near: np.ndarray, rest: float = 0.0) -> float:
    """Share of the likelihood ``lik (N,)`` (plus ``rest`` of unscored rows) on the rows ``near``
    the best match: the matchers' 0..1 confidence (0 when there is none at all)."""
    total = float(lik.sum()) + rest
    return float(lik[near].sum() / total) if total > 0 else 0.0


class QueryMatcher(Protocol):
    """What every query of the index implements (exact :class:`Matcher`,
    :class:`edge.index.fast.ProjectedMatcher`, :class:`edge.index.windowed.WindowedMatcher`):
    the live pipeline, replay and the service take any of them."""

    name: str  # one of edge.index.choose.QUERIES
    n: int
    route_names: list[str]

    def query(self, q: np.ndarray, k: int = 5, route: str | None = None,
              radius_m: float = 2.0, sharpness: float = 8.0) -> QueryResult: ...


def _hellinger_in_place(x: np.ndarray, block: int = 256) -> None:
    """:func:`edge.scoring.hellinger_normalise` of float32 rows, in place, block by block."""
    for lo in range(0, x.shape[0], block):
        blk = x[lo:lo + block]
        sign = np.signbit(blk)
        np.abs(blk, out=blk)
        np.sqrt(blk, out=blk)
        blk[sign] *= -1.0
        norms = np.sqrt(np.einsum("ij,ij->i", blk, blk, dtype=np.float64))
        blk /= np.where(norms > 0, norms, 1.0).astype(np.float32)[:, None]


@dataclass(frozen=True)
class Match:
    """One database frame and its score."""

    row: int
    frame_id: int
    pass_id: str
    frame_idx: int
    route: str
    position_m: float
    score: float


@dataclass
class QueryResult:
    """The answer to one query.

    ``route``/``position_m`` are those of the best match (the paper's
    single-frame estimate); ``matches`` are the top-k, best first;
    ``confidence`` in 0..1; ``scores`` the ``(N,)`` scores of every row;
    ``reference`` the score of a median row when the matcher estimated it
    (:class:`edge.index.fast.ProjectedMatcher`: from a fixed sample of
    rows), else ``None``.
    """

    route: str
    position_m: float
    score: float
    confidence: float
    matches: list[Match]
    scores: np.ndarray = field(repr=False)
    reference: float | None = None


class Matcher:
    """Scores a query encoding against every row of an :class:`EncodingSet`.

    Parameters
    ----------
    db : the loaded encodings (one model).
    scoring_name : ``chi2``, ``hellinger`` or ``euclidean``; default the model's.
    copy : for Hellinger, normalise a copy of ``db.dense``; ``False`` normalises it
        in place (half the memory; ``db`` then holds the normalised rows).
    """

    name = "exact"  # the query's name (edge.index.choose.QUERIES)

    def __init__(self, db: EncodingSet, scoring_name: str | None = None, copy: bool = True) -> None:
        name = scoring_name or db.model["scoring"]
        if name not in scoring.SCORINGS:
            raise ConfigError(
                f"unknown scoring {name!r}; choose one of {', '.join(scoring.SCORINGS)}"
            )
        self.db = db
        self.scoring = name
        self.n = len(db)
        self.dim = db.dim
        self.route_names = sorted(set(db.routes))
        if name == "chi2":
            self._build_inverted_file()
        else:
            x = np.asarray(db.to_dense(), dtype=np.float32)
            if copy and name == "hellinger" and np.shares_memory(x, db.to_dense()):
                x = x.copy()  # normalised in place below
            if name == "hellinger":
                _hellinger_in_place(x)
            else:
                self._sq = np.einsum("ij,ij->i", x, x, dtype=np.float64)
            self._x = x

    # -- construction ----------------------------------------------------
    #: Version of the inverted file's construction: names the one kept beside a rows sidecar.
    POSTINGS_VERSION = "postings/1"

    def _build_inverted_file(self) -> None:
        """The inverted file of the rows; rows from the index's rows sidecar
        (:mod:`edge.index.sidecar`) keep it beside it, mapped at the next start."""
        facts = getattr(self.db, "sidecar", None)
        if facts is not None and facts.keep is not None:
            arrays = facts.keep("postings", self.POSTINGS_VERSION, self._inverted_file)
        else:
            arrays = self._inverted_file()
        self._post_ptr, self._post_rows = arrays["ptr"], arrays["rows"]
        self._post_vals = arrays["vals"]
        self.nnz = int(self._post_vals.size)

    def _inverted_file(self) -> dict[str, np.ndarray]:
        """``{"ptr": (E+1,) int64, "rows": (nnz,) row ids, "vals": (nnz,) float32}``:
        per word, the rows holding it (ascending) and their L2-normalised values."""
        db = self.db
        if db.kind == "sparse":
            indptr, words, values = db.indptr, db.words, db.values
        else:
            nz = db.dense != 0
            indptr = np.concatenate([[0], np.cumsum(nz.sum(axis=1))])
            words = np.nonzero(nz)[1].astype(np.uint32)
            values = db.dense[nz]
        if values.size and values.min() < 0:
            raise ModelError("chi2 scoring needs non-negative histograms; use hellinger for VLAD")
        n, nnz = self.n, int(values.size)
        row_dtype = np.uint32 if n < 2**32 else np.int64
        counts = np.bincount(words, minlength=self.dim)
        post_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        post_rows = np.empty(nnz, dtype=row_dtype)
        post_vals = np.empty(nnz, dtype=np.float32)
        fill = post_ptr[:-1].copy()
        # Blocked counting sort by word: rows stay in order within each posting list,
        # and temporary memory is bounded by the block, not by the index.
        block = 4096
        for r0 in range(0, n, block):
            r1 = min(n, r0 + block)
            lo, hi = int(indptr[r0]), int(indptr[r1])
            if hi == lo:
                continue
            w = words[lo:hi].astype(np.int64)
            v = values[lo:hi].astype(np.float64)
            rows = np.repeat(np.arange(r0, r1, dtype=np.int64), np.diff(indptr[r0:r1 + 1]))
            norms = np.sqrt(np.bincount(rows - r0, weights=v * v, minlength=r1 - r0))
            v = v / np.where(norms > 0, norms, 1.0)[rows - r0]
            # a stable sort of 16-bit keys is a radix sort in NumPy: several times faster
            keys = w.astype(np.uint16) if self.dim <= 1 << 16 else w
            order = np.argsort(keys, kind="stable")
            ws = w[order]
            group_start = np.flatnonzero(np.r_[True, ws[1:] != ws[:-1]])
            group_len = np.diff(np.r_[group_start, ws.size])
            rank = np.arange(ws.size) - np.repeat(group_start, group_len)
            dest = fill[ws] + rank
            post_rows[dest] = rows[order]
            post_vals[dest] = v[order]
            fill[ws[group_start]] += group_len
        return {"ptr": post_ptr, "rows": post_rows, "vals": post_vals}

    # -- queries -----------------------------------------------------------
    def query_vector(self, q: np.ndarray) -> np.ndarray:
        """``q`` as a ``(E,) float64`` vector; ModelError unless it has the model's length."""
        q = np.asarray(q, dtype=np.float64).ravel()
        if q.size != self.dim:
            raise ModelError(
                f"query encoding has {q.size} values but the index's model "
                f"{self.db.model['sha256'][:12]} makes {self.dim}; use the same model"
            )
        return q

    def scores(self, q: np.ndarray) -> np.ndarray:
        """``(N,) float64`` scores of the ``(E,)`` query ``q`` against every row."""
        q = self.query_vector(q)
        if self.scoring == "chi2":
            return self._chi2(q)
        if self.scoring == "hellinger":
            return (self._x @ scoring.hellinger_normalise(q).astype(np.float32)).astype(np.float64)
        d2 = self._sq - 2.0 * (self._x @ q.astype(np.float32)) + q @ q
        return -np.sqrt(np.maximum(d2, 0.0))

    def _chi2(self, q: np.ndarray) -> np.ndarray:
        if q.min() < 0:
            raise ModelError("chi2 scoring needs a non-negative query histogram")
        a = scoring.l2_normalise(q)
        out = np.zeros(self.n, dtype=np.float64)
        ptr, rows, vals = self._post_ptr, self._post_rows, self._post_vals
        # One posting list per shared word; a row occurs at most once in a list,
        # so the fancy-indexed += is a correct scatter-add.
        for w in np.flatnonzero(a > 0):
            lo, hi = ptr[w], ptr[w + 1]
            if lo == hi:
                continue
            b = vals[lo:hi]
            aw = np.float32(a[w])
            out[rows[lo:hi]] += (2.0 * aw) * b / (aw + b)
        return out

    def query(self, q: np.ndarray, k: int = 5, route: str | None = None,
              radius_m: float = 2.0, sharpness: float = 8.0) -> QueryResult:
        """The best route and position for the query encoding ``q`` ``(E,)``.

        ``route`` restricts the search to one route (``None``: all routes, i.e.
        "which route am I on").  ``k`` best matches are returned, best first.
        """
        s = self.scores(q)
        mask = None
        if route is not None:
            self._check_route(route)
            mask = self.db.routes == route
            s = np.where(mask, s, -np.inf)
        matches = [self._match(int(i), float(s[i])) for i in top_k(s, k)]
        best = matches[0]
        valid = slice(None) if mask is None else mask
        lik = np.zeros(self.n)
        lik[valid] = likelihoods(s[valid], sharpness)
        near = (self.db.routes == best.route) & (np.abs(self.db.positions - best.position_m) <= radius_m)
        return QueryResult(best.route, best.position_m, best.score, confidence(lik, near), matches, s)

    def _check_route(self, route: str) -> None:
        """ConfigError naming the index's routes unless ``route`` is one of them."""
        if route not in self.route_names:
            raise ConfigError(
                f"route {route!r} is not in the index (routes: {', '.join(self.route_names)})"
            )

    def _match(self, i: int, s: float) -> Match:
        db = self.db
        return Match(i, int(db.frame_ids[i]), str(db.pass_ids[i]), int(db.frame_idx[i]),
                     str(db.routes[i]), float(db.positions[i]), s)
