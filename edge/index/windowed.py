"""Windowed chi2 queries: score only the index rows where the filter's belief is.

Once :class:`edge.localize.filter.GridFilter` has locked on, almost every
index row lies where the belief has no mass: whatever such a row scores, it
cannot move the estimate.  :class:`WindowedMatcher` is a
:class:`~edge.index.fast.ProjectedMatcher` that, given ``rows=`` (the
filter's window, :meth:`GridFilter.window_rows`: the cells holding
``mass`` of the belief, widened by ``margin_m`` on each side for the
frame's motion), computes compact scores and the exact re-ranking of the
``rerank`` best on those rows only.  A fixed sample of ``reference_rows``
rows spread over the whole index is scored compactly as well; its median
(on the chi2 scale of the re-ranked rows) stands for the median score of
the full search, so the filter turns window scores into likelihoods on the
same scale as a full search and gives unscored rows the likelihood of a
median row (``exp(-sharpness)``, what a full search gives a typical row
far from the query) plus its floor.  The best row's margin over the median
is the last full search's (the window's own best is not necessarily the
best of the index: after a jump it is not), so a window that no longer
holds the wearer's place gets low likelihoods.  ``background="floor"``
gives unscored rows the floor alone and normalises by the window's own
scores.

:meth:`WindowedMatcher.plan` chooses the rows of the next query from the
filter: a full search (``None``) on the first frames, every ``full_every``
frames, whenever the belief is not converged, after a full search whose best
match lies away from the filter's estimate (until they agree again), and
when the window would hold more than ``max_share`` of the index anyway;
the window otherwise.  A
windowed query whose best score's margin over the median falls below
``lost_at`` times the last full search's is redone as a full search in the
same frame.  So a
wearer who is lost (the belief spreads, or a periodic full search finds a
better place elsewhere) is found again by the full search, and a wearer
being tracked costs ``O(window)`` a frame instead of ``O(N)``.

:class:`edge.localize.pipeline.Localizer` uses the plan whenever its
matcher has one and the filter is on::

    from edge.index.windowed import WindowedMatcher
    loc = Localizer(encoder, WindowedMatcher(db))

Scores of the rows scored are exactly those of
:meth:`ProjectedMatcher.scores` whenever the window holds the full search's
re-ranked candidates (the same rows re-ranked, the same calibration line);
unscored rows are ``-inf`` in :attr:`WindowedResult.scores`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edge.errors import ConfigError
from edge.index.fast import ProjectedMatcher, calibration_line, feature_map
from edge.index.query import QueryResult, confidence, likelihoods, top_k
from edge.index.store import EncodingSet

BACKGROUNDS = ("median", "floor")


@dataclass
class WindowedResult(QueryResult):
    """:class:`QueryResult` of a windowed query.

    ``rows``: the rows scored (``None``: a full search, every row scored);
    ``reference``: the score standing for a median row of the whole index
    (``None``: normalise by the scored rows' own median); ``spread``: the
    best-minus-median score of the last full search, which stands for the
    best row's margin (``None``: the scored rows' own); ``scores`` is
    ``-inf`` on the rows not scored.
    """

    rows: np.ndarray | None = None
    spread: float | None = None


class WindowedMatcher(ProjectedMatcher):
    """:class:`ProjectedMatcher` whose queries may score only a window of rows (module docstring).

    Parameters (besides :class:`ProjectedMatcher`'s)
    ------------------------------------------------
    full_every : a full search at least every this many frames (8: about
        twice a second at 15 frames per second).
    mass : share of the belief the window's cells hold.
    margin_m : the window widened by this many metres on each side.
    max_share : above this share of the index, search it all.
    reference_rows : rows of the fixed sample standing for the whole index.
    background : ``"median"`` or ``"floor"``: what unscored rows are worth to the filter.
    lost_at : a window whose best margin is below this share of the last full
        search's is searched in full instead.
    cache : as :class:`ProjectedMatcher`'s (the projection is the same).
    """

    name = "windowed"  # the query's name (edge.index.choose.QUERIES)

    def __init__(self, db: EncodingSet, dims: int = 32, rerank: int = 100,
                 fit_rows: int = 4000, seed: int = 0, feature: str = "chi2",
                 full_every: int = 8, mass: float = 0.99, margin_m: float = 1.0,
                 max_share: float = 0.5, reference_rows: int = 1024,
                 background: str = "median", lost_at: float = 0.5,
                 cache=None) -> None:
        super().__init__(db, dims=dims, rerank=rerank, fit_rows=fit_rows, seed=seed,
                         feature=feature, reference_rows=reference_rows, cache=cache)
        self._window_setup(full_every, mass, margin_m, max_share, reference_rows, background,
                           lost_at)

    @classmethod
    def from_matcher(cls, matcher: ProjectedMatcher, **window) -> WindowedMatcher:
        """A windowed matcher sharing ``matcher``'s projection (no second fit); ``window``:
        the parameters of :class:`WindowedMatcher` beyond :class:`ProjectedMatcher`'s."""
        obj = cls.__new__(cls)
        obj.__dict__.update({k: v for k, v in vars(matcher).items()})
        defaults = {"full_every": 8, "mass": 0.99, "margin_m": 1.0, "max_share": 0.5,
                    "reference_rows": 1024, "background": "median", "lost_at": 0.5}
        unknown = sorted(set(window) - set(defaults))
        if unknown:
            raise ConfigError(f"unknown window parameter(s) {', '.join(unknown)}")
        obj._window_setup(**{**defaults, **window})
        return obj

    def _window_setup(self, full_every, mass, margin_m, max_share, reference_rows, background,
                      lost_at) -> None:
        if isinstance(full_every, bool) or not isinstance(full_every, int | np.integer) \
                or full_every < 1:
            raise ConfigError(f"full_every must be a positive integer, got {full_every!r}")
        if not 0 < mass <= 1 or not 0 < max_share <= 1 or margin_m < 0:
            raise ConfigError(f"mass={mass}, max_share={max_share}, margin_m={margin_m}: need "
                              "0 < mass <= 1, 0 < max_share <= 1 and margin_m >= 0")
        if background not in BACKGROUNDS:
            raise ConfigError(f"unknown background {background!r}; choose one of "
                              f"{', '.join(BACKGROUNDS)}")
        self.full_every, self.mass, self.margin_m = int(full_every), float(mass), float(margin_m)
        self.max_share, self.background = float(max_share), background
        self.lost_at = float(lost_at)
        self._spread: float | None = None
        m = int(min(self.n, max(1, reference_rows)))
        self._ref_rows = np.linspace(0, self.n - 1, m).astype(np.int64)  # as ProjectedMatcher's
        self._z_ref = np.ascontiguousarray(self._z[self._ref_rows])
        self._since_full = 0
        self._full_best: tuple[str, float] | None = None  # of the last query, if it was full
        self.full_searches = 0
        self.window_searches = 0

    def reset(self) -> None:
        """A new stream: the next plan is a full search."""
        self._since_full = 0
        self._full_best = None

    # -- planning ----------------------------------------------------------
    def plan(self, filt) -> np.ndarray | None:
        """Rows of the next query given the filter ``filt`` (``None``: search every row)."""
        self._since_full += 1
        est = filt.estimate() if filt.frames else None
        lost = est is None or not est.converged
        if not lost and self._full_best is not None:  # the last full search disagreed
            route, pos = self._full_best
            lost = route != est.route or abs(pos - est.position_m) > filt.config.converge_radius_m
        if lost or self._since_full >= self.full_every:
            self._since_full = 0
            return None
        rows = filt.window_rows(self.mass, self.margin_m)
        if rows.size == 0 or rows.size > self.max_share * self.n:
            self._since_full = 0
            return None
        return rows

    # -- queries -----------------------------------------------------------
    def _vector(self, a: np.ndarray) -> np.ndarray:
        """``(dims,)`` the projected feature map of the normalised query ``a``."""
        nz = np.flatnonzero(a > 0)
        feats = feature_map(a[nz].astype(np.float32), self.feature)
        f = feats.shape[1]
        return feats.ravel() @ self.projection[(nz[:, None] * f + np.arange(f)).ravel()]

    def window_scores(self, q: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(scores of rows, positions in rows re-ranked, reference score)`` of the query ``q``."""
        rows = np.asarray(rows, np.int64)
        a = self._query(q)
        v = self._vector(a)
        c = self._z[rows] @ v
        r = min(self.rerank, rows.size)
        top = np.argpartition(c, rows.size - r)[rows.size - r:] if r < rows.size \
            else np.arange(rows.size)
        exact = self._exact(a.astype(np.float32), rows[top])
        slope, icpt = calibration_line(c[top], exact)
        slope = max(slope, 0.0)
        low = exact.min() if exact.size else -np.inf
        s = np.minimum(np.multiply(c, slope, dtype=np.float64) + icpt, low)
        s[top] = exact
        ref = float(np.median(np.minimum(np.multiply(self._z_ref @ v, slope, dtype=np.float64)
                                         + icpt, low)))
        return s, top, ref

    def query(self, q: np.ndarray, k: int = 5, route: str | None = None,
              radius_m: float = 2.0, sharpness: float = 8.0,
              rows: np.ndarray | None = None) -> QueryResult:
        """As :meth:`ProjectedMatcher.query`; with ``rows``, score only those rows."""
        if rows is None:
            res = super().query(q, k=k, route=route, radius_m=radius_m, sharpness=sharpness)
            self.full_searches += 1
            self._full_best = (res.route, res.position_m)
            if np.isfinite(res.reference):
                spread = res.score - res.reference
                self._spread = spread if spread > 0 else None
            return WindowedResult(res.route, res.position_m, res.score, res.confidence,
                                  res.matches, res.scores, reference=res.reference)
        rows = np.asarray(rows, np.int64)
        if route is not None:
            self._check_route(route)
            rows = rows[self._route_code[rows] == self.route_names.index(route)]
        if rows.size == 0 or (self.background == "median" and self._spread is None):
            return self.query(q, k=k, route=route, radius_m=radius_m, sharpness=sharpness)
        s, cand, ref = self.window_scores(q, rows)
        spread = self._spread
        if spread is not None and (s.max() - ref) < self.lost_at * spread:
            # the window's best is far worse than the best of the last full search: lost
            self._since_full = 0
            return self.query(q, k=k, route=route, radius_m=radius_m, sharpness=sharpness)
        self.window_searches += 1
        self._full_best = None
        matches = [self._match(int(rows[i]), float(s[i])) for i in top_k(s, k, cand, ids=rows)]
        best = matches[0]
        if self.background == "median":
            lik = likelihoods(s, sharpness, ref, spread)
            rest = (self.n - rows.size) * np.exp(-sharpness)
        else:
            lik, rest, ref, spread = likelihoods(s, sharpness), 0.0, None, None
        near = (self._route_code[rows] == self.route_names.index(best.route)) & \
            (np.abs(self._positions[rows] - best.position_m) <= radius_m)
        conf = confidence(lik, near, rest)
        full = np.full(self.n, -np.inf)
        full[rows] = s
        return WindowedResult(best.route, best.position_m, best.score, conf, matches, full,
                              rows=rows, reference=ref, spread=spread)
