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
filter: a full search (``None``) on the first frames, every ``full_every_s``
seconds of the stream (0.5: twice a second, as many frames as the camera
gives in that time; ``full_every`` frames instead or as well), whenever the
belief is not converged, after a full search whose best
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
re-ranked candidates and the matcher has no word probe (``probe_words=0``:
the same rows re-ranked, the same calibration line; a window is not probed
by words, its own rows are few); unscored rows are ``-inf`` in
:attr:`WindowedResult.scores`.  A full search re-ranks the word probe's rows
as :class:`ProjectedMatcher` does (a coarse one adds them to its probed cells'
rows), except the periodic full searches of a wearer being tracked.

**Coarse full searches** (``cells=C``, for indexes of hundreds of thousands of
rows and more): a full search then scores the rows of the ``probes`` coarse
cells (:class:`edge.index.coarse.CoarseCells`) whose centres best match the
query, together with the filter's window when the belief is converged, as a
window is scored (its result has ``rows``), instead of every row: at a million
frames it reads a few percent of the projected rows.  Its best margin over the
sampled median is the one later windows are held to.  Without ``cells`` a full
search scores every row (:meth:`ProjectedMatcher.query`).

The ``(N,)`` scores of a windowed result are written into a buffer the matcher
keeps: the next query resets only the rows the last one wrote, and takes a new
buffer when the last result's scores are still referenced elsewhere, so a
result kept by the caller is never changed.
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass

import numpy as np

from edge.errors import ConfigError
from edge.index.coarse import CoarseCells, LocalProjections
from edge.index.fast import ProjectedMatcher, calibration_line, top_rows
from edge.index.keyed_arrays import kept_beside
from edge.index.query import QueryResult, confidence, likelihoods, top_k
from edge.index.store import EncodingSet
from edge.index.word_probe import PROBE_SHARE, PROBE_WORDS

BACKGROUNDS = ("median", "floor")
#: Rows (spread over the index) whose exact chi2 median is the reference score of a
#: matcher with local projections (``groups=``).
EXACT_REFERENCE_ROWS = 64
#: Window parameters of :class:`WindowedMatcher` beyond :class:`ProjectedMatcher`'s, and
#: their defaults.
WINDOW_DEFAULTS = {"full_every": None, "full_every_s": 0.5, "mass": 0.99, "margin_m": 1.0, "max_share": 0.5,
                   "reference_rows": 1024, "background": "median", "lost_at": 0.5,
                   "cells": None, "probes": 32, "groups": None, "belief_rows": 32,
                   "jump_margin": 0.25}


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
    full_every : a full search at least every this many frames (``None``: no limit
        in frames).
    full_every_s : a full search at least every this many seconds of the stream (the
        filter's :attr:`~edge.localize.filter.GridFilter.elapsed_s`; ``None``: no limit in
        seconds): 0.5, twice a second whatever the camera's frame rate.
    mass : share of the belief the window's cells hold.
    margin_m : the window widened by this many metres on each side.
    max_share : above this share of the index, search it all.
    reference_rows : rows of the fixed sample standing for the whole index.
    background : ``"median"`` or ``"floor"``: what unscored rows are worth to the filter.
    lost_at : a window whose best margin is below this share of the last full
        search's is searched in full instead.
    cells : coarse cells of the full searches (:mod:`edge.index.coarse`; ``None``:
        a full search scores every row).  About ``sqrt(N)`` suits an index of a
        million rows (1,024).
    probes : cells a coarse full search reads.
    groups : with ``cells``, compact scores by one projection per group of cells
        (:class:`edge.index.coarse.LocalProjections`; about one group a building of
        a campus) instead of the index's single projection, and the sampled median
        from the exact chi2 of :data:`EXACT_REFERENCE_ROWS` fixed rows.
    belief_rows : a full search also scores exactly the rows of the filter's heaviest
        cells, this many (:meth:`~edge.localize.filter.GridFilter.heaviest_rows`; 0: only
        the ``rerank`` best by compact score); with coarse cells they are scored as the
        probed rows are, when the belief has no window.  The filter's update weighs
        these rows' likelihoods most: a belief that has not yet converged gathers weak
        evidence on them, which the calibrated compact scores of rows outside the
        re-ranked ones would blur.
    jump_margin : a full search whose best lies away from the converged estimate starts
        full searches until the two agree only when that best beats every row near the
        estimate by more than this share of its margin over the median (otherwise the
        frame's scores, given to the filter, are the only say it has): where single
        frames are ambiguous, a best elsewhere is common and no jump.
    cache : as :class:`ProjectedMatcher`'s (the projection is the same); the coarse
        cells are kept beside it (``<cache>.cells-<C>.npz``).
    probe_words, probe_share : as :class:`ProjectedMatcher`'s (the word probe of full
        searches; a coarse full search adds the probe's rows to its probed cells' and
        re-ranks them exactly).  The periodic full searches of a wearer being tracked do
        without it: they check for a jump, and a jump drops the next window's margin
        below ``lost_at``, whose full search, and every full search while lost, reads it.
    """

    name = "windowed"  # the query's name (edge.index.choose.QUERIES)

    def __init__(self, db: EncodingSet, dims: int = 32, rerank: int = 100,
                 fit_rows: int = 4000, seed: int = 0, feature: str = "chi2",
                 full_every: int | None = None, full_every_s: float | None = 0.5,
                 mass: float = 0.99, margin_m: float = 1.0,
                 max_share: float = 0.5, reference_rows: int = 1024,
                 background: str = "median", lost_at: float = 0.5,
                 cells: int | None = None, probes: int = 32, groups: int | None = None,
                 belief_rows: int = 32, jump_margin: float = 0.25, cache=None,
                 probe_words: int = PROBE_WORDS,
                 probe_share: float = PROBE_SHARE) -> None:
        super().__init__(db, dims=dims, rerank=rerank, fit_rows=fit_rows, seed=seed,
                         feature=feature, reference_rows=reference_rows, cache=cache,
                         probe_words=probe_words, probe_share=probe_share)
        self._cells_cache = cache
        self._window_setup(full_every, full_every_s, mass, margin_m, max_share, reference_rows,
                           background, lost_at, cells, probes, groups, belief_rows,
                           jump_margin)

    @classmethod
    def from_matcher(cls, matcher: ProjectedMatcher, cache=None, **window) -> WindowedMatcher:
        """A windowed matcher sharing ``matcher``'s projection (no second fit); ``window``:
        the parameters of :class:`WindowedMatcher` beyond :class:`ProjectedMatcher`'s
        (:data:`WINDOW_DEFAULTS`); ``cache``: where the coarse cells are kept (``None``:
        beside ``matcher``'s cache, if any)."""
        obj = cls.__new__(cls)
        obj.__dict__.update({k: v for k, v in vars(matcher).items()})
        unknown = sorted(set(window) - set(WINDOW_DEFAULTS))
        if unknown:
            raise ConfigError(f"unknown window parameter(s) {', '.join(unknown)}; known: "
                              f"{', '.join(WINDOW_DEFAULTS)}")
        obj._cells_cache = cache if cache is not None else getattr(matcher, "_cache_path", None)
        obj._window_setup(**{**WINDOW_DEFAULTS, **window})
        return obj

    def _window_setup(self, full_every, full_every_s, mass, margin_m, max_share, reference_rows,
                      background, lost_at, cells=None, probes=32, groups=None,
                      belief_rows=32, jump_margin=0.25) -> None:
        if full_every is not None:
            full_every = _positive("full_every", full_every)
        if full_every_s is not None and (isinstance(full_every_s, bool)
                                         or not isinstance(full_every_s, int | float)
                                         or not full_every_s > 0):
            raise ConfigError(f"full_every_s must be a number of seconds > 0 or None, "
                              f"got {full_every_s!r}")
        if full_every is None and full_every_s is None:
            raise ConfigError("full_every and full_every_s are both None: give at least one, "
                              "or a lost wearer is never searched for again")
        if not 0 < mass <= 1 or not 0 < max_share <= 1 or margin_m < 0:
            raise ConfigError(f"mass={mass}, max_share={max_share}, margin_m={margin_m}: need "
                              "0 < mass <= 1, 0 < max_share <= 1 and margin_m >= 0")
        if background not in BACKGROUNDS:
            raise ConfigError(f"unknown background {background!r}; choose one of "
                              f"{', '.join(BACKGROUNDS)}")
        if isinstance(probes, bool) or not isinstance(probes, int | np.integer) or probes < 1:
            raise ConfigError(f"probes must be a positive integer, got {probes!r}")
        if isinstance(belief_rows, bool) or not isinstance(belief_rows, int | np.integer) \
                or belief_rows < 0:
            raise ConfigError(f"belief_rows must be an integer >= 0 (0: none), got "
                              f"{belief_rows!r}")
        self.belief_rows = int(belief_rows)
        if isinstance(jump_margin, bool) or not isinstance(jump_margin, int | float) \
                or not jump_margin >= 0:
            raise ConfigError(f"jump_margin must be a number >= 0, got {jump_margin!r}")
        self.jump_margin = float(jump_margin)
        self._tracked: tuple[str, float, float] | None = None  # converged estimate at the plan
        self._belief: np.ndarray | None = None  # the filter's heaviest rows, for a full search
        self._probing = True  # the next full search reads the word probe (not a periodic one)
        self.full_every, self.mass, self.margin_m = full_every, float(mass), float(margin_m)
        self.full_every_s = None if full_every_s is None else float(full_every_s)
        self.max_share, self.background = float(max_share), background
        self.lost_at = float(lost_at)
        self._spread: float | None = None
        m = int(min(self.n, max(1, reference_rows)))
        self._ref_rows = np.linspace(0, self.n - 1, m).astype(np.int64)  # as ProjectedMatcher's
        self._z_ref = np.ascontiguousarray(self._z[self._ref_rows])
        self._since_full = 0  # frames since the last full search
        self._now = self._full_at = 0.0  # the stream's seconds, at the last plan and full search
        self._full_best: tuple[str, float] | None = None  # of the last query, if it was full
        self._hint: np.ndarray | None = None  # the filter's window for a coarse full search
        self._buf: np.ndarray | None = None  # (N,) scores of the last windowed result
        self._buf_rows: np.ndarray | None = None
        self.full_searches = 0
        self.window_searches = 0
        self.probes = int(probes)
        self.coarse = None if cells is None else self._coarse_cells(cells)
        if groups is not None and self.coarse is None:
            raise ConfigError(f"groups={groups!r} needs coarse cells; give cells= as well")
        self.local = None if groups is None else self._local_projections(groups)
        self._ref_exact = np.linspace(0, self.n - 1, min(self.n, EXACT_REFERENCE_ROWS))\
            .astype(np.int64)

    def _coarse_cells(self, cells) -> CoarseCells:
        """The coarse cells of the projected rows, loaded from beside the cache or fitted."""
        cells = _positive("cells", cells)
        base = getattr(self, "_cache_key", None)
        key = hashlib.sha256(f"{base}/coarse-cells/1/{cells}".encode()).hexdigest()
        return self._kept(f"cells-{cells}", key, CoarseCells.load,
                          lambda: CoarseCells.fit(self._z, cells, key=key), "the coarse cells")

    def _local_projections(self, groups) -> LocalProjections:
        """The groups' projections, loaded from beside the cache or fitted."""
        from edge.index.fast import _csr

        groups = _positive("groups", groups)
        key = hashlib.sha256(f"{self.coarse.key}/local/2/{groups}/{self.dims}/"
                             f"{self.feature}".encode()).hexdigest()

        def fit() -> LocalProjections:
            indptr, words, values = _csr(self.db)
            return LocalProjections.fit(self.coarse, indptr, words, values, self._inv, self.dim,
                                        groups, self.dims, self.fit_rows, self.seed,
                                        self.feature, key=key)

        return self._kept(f"cells-{self.coarse.cells}.groups-{groups}", key,
                          LocalProjections.load, fit, "the groups' projections")

    def _kept(self, suffix: str, key: str, load, fit, what: str):
        """``load(path, key, n)`` of the file beside the cache named by ``suffix``, or
        ``fit()`` kept there (a file that cannot be written costs a warning naming ``what``)."""
        kept = key if getattr(self, "_cache_key", None) is not None else None
        return kept_beside(self._cells_cache, f"{suffix}.npz", kept, self.n, load, fit, what)

    def reset(self) -> None:
        """A new stream: the next plan is a full search."""
        self._since_full = 0
        self._now = self._full_at = 0.0
        self._full_best = None
        self._hint = None
        self._belief = None
        self._probing = True
        self._tracked = None

    # -- planning ----------------------------------------------------------
    def plan(self, filt) -> np.ndarray | None:
        """Rows of the next query given the filter ``filt`` (``None``: search every row, or
        with coarse cells the probed cells and, when the belief is converged, its window)."""
        self._since_full += 1
        self._now = float(getattr(filt, "elapsed_s", 0.0))
        self._hint = self._belief = None
        self._probing = True
        est = filt.estimate() if filt.frames else None
        lost = est is None or not est.converged
        self._tracked = None if lost else (est.route, est.position_m,
                                           filt.config.converge_radius_m)
        if not lost and self._full_best is not None:  # the last full search disagreed
            route, pos = self._full_best
            lost = route != est.route or abs(pos - est.position_m) > filt.config.converge_radius_m
        if lost:
            return self._plan_full(filt)
        periodic = (self.full_every is not None and self._since_full >= self.full_every) or \
            (self.full_every_s is not None and self._now - self._full_at >= self.full_every_s)
        # a periodic full search of a wearer being tracked checks for a jump; a jump drops
        # the next window's margin and the search redone then reads the word probe
        self._probing = not periodic
        if periodic and self.coarse is None:
            return self._plan_full(filt)
        rows = filt.window_rows(self.mass, self.margin_m)
        if periodic or rows.size == 0 or rows.size > self.max_share * self.n:
            window = rows if self.coarse is not None and 0 < rows.size <= self.max_share * self.n \
                else None
            return self._plan_full(filt, window)
        return rows

    def _plan_full(self, filt, window: np.ndarray | None = None) -> None:
        """Plan a full search: the periods start again; the filter's heaviest rows are
        scored exactly (with coarse cells: the window, if any, else those rows are probed
        as well)."""
        self._mark_full()
        heavy = filt.heaviest_rows(self.belief_rows) if self.belief_rows and filt.frames \
            else None
        if self.coarse is None:
            self._belief = heavy
        else:
            self._hint = window if window is not None else heavy
        return None

    def _mark_full(self) -> None:
        """This frame searches in full: the periods start again."""
        self._since_full = 0
        self._full_at = self._now

    # -- queries -----------------------------------------------------------
    def window_scores(self, q: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(scores of rows, positions in rows re-ranked, reference score)`` of the query ``q``."""
        a, v = self.prepare(q)
        return self._window(a, v, np.asarray(rows, np.int64))

    def _window(self, a: np.ndarray, v: np.ndarray, rows: np.ndarray,
                exact_at: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """Scores of ``rows``: compact, and exact on the ``rerank`` best by them; the word
        probe's positions ``exact_at`` (in ``rows``) keep an exact score that reaches the
        lowest of those (as :meth:`ProjectedMatcher._scored`); the positions scored
        exactly; the reference."""
        local = self.local
        c = self._z[rows] @ v if local is None else local.compact(self.feature_vector(a), rows)
        top = top_rows(c, min(self.rerank, rows.size))
        n_top = top.size
        if exact_at is not None and exact_at.size:
            top = np.concatenate([top, np.setdiff1d(exact_at, top)])
        exact = self._exact(a, rows[top])
        slope, icpt = calibration_line(c[top[:n_top]], exact[:n_top])
        slope = max(slope, 0.0)
        low = exact[:n_top].min() if n_top else -np.inf
        if top.size > n_top:
            keep = np.r_[np.ones(n_top, bool), exact[n_top:] >= low]
            top, exact = top[keep], exact[keep]
        s = np.multiply(c, slope, dtype=np.float64)
        s += icpt
        np.minimum(s, low, out=s)
        s[top] = exact
        if local is not None:  # the groups' scales: the exact median of fixed rows
            return s, top, float(np.median(self._exact(a, self._ref_exact)))
        r = np.multiply(self._z_ref @ v, slope, dtype=np.float64)
        r += icpt
        np.minimum(r, low, out=r)
        return s, top, float(np.median(r))

    def _scores_buffer(self, rows: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``(N,) float64``: ``s`` on ``rows``, ``-inf`` elsewhere, in the kept buffer when no
        earlier result still holds it (only the rows it was last given are reset)."""
        buf = self._buf
        # references: self._buf, buf and getrefcount's argument; more: a result holds it
        if buf is None or sys.getrefcount(buf) > 3:
            buf = np.full(self.n, -np.inf)
        else:
            buf[self._buf_rows] = -np.inf
        buf[rows] = s
        self._buf, self._buf_rows = buf, rows
        return buf

    def query(self, q: np.ndarray, k: int = 5, route: str | None = None,
              radius_m: float = 2.0, sharpness: float = 8.0,
              rows: np.ndarray | None = None) -> QueryResult:
        """As :meth:`ProjectedMatcher.query`; with ``rows``, score only those rows."""
        a, v = self.prepare(q)
        if rows is None:
            return self._full(q, a, v, k, route, radius_m, sharpness)
        rows = np.asarray(rows, np.int64)
        if route is not None:
            self._check_route(route)
            rows = rows[self._route_code[rows] == self.route_names.index(route)]
        if rows.size == 0 or (self.background == "median" and self._spread is None):
            return self._full(q, a, v, k, route, radius_m, sharpness)
        s, cand, ref = self._window(a, v, rows)
        spread = self._spread
        if spread is not None and (s.max() - ref) < self.lost_at * spread:
            # the window's best is far worse than the best of the last full search: lost
            self._mark_full()
            self._hint = None
            self._probing = True
            return self._full(q, a, v, k, route, radius_m, sharpness)
        self.window_searches += 1
        self._full_best = None
        return self._result(rows, s, cand, ref, spread, k, radius_m, sharpness)

    def _result(self, rows, s, cand, ref, spread, k, radius_m, sharpness) -> WindowedResult:
        """The :class:`WindowedResult` of ``rows`` scored ``s`` (candidates ``cand``, positions
        in ``rows``), the sampled median ``ref`` and the margin ``spread``."""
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
        return WindowedResult(best.route, best.position_m, best.score, conf, matches,
                              self._scores_buffer(rows, s), rows=rows, reference=ref,
                              spread=spread)

    def _full(self, q, a, v, k, route, radius_m, sharpness) -> WindowedResult:
        """A full search: every row, or the probed coarse cells (and the filter's window)."""
        self.full_searches += 1
        if self.coarse is None:
            res = self._answer(a, v, k, route, radius_m, sharpness, self._belief,
                               probe=self._probing)
            self._belief, self._probing = None, True
            self._full_best = self._jump(res)
            if np.isfinite(res.reference):
                spread = res.score - res.reference
                self._spread = spread if spread > 0 else None
            return WindowedResult(res.route, res.position_m, res.score, res.confidence,
                                  res.matches, res.scores, reference=res.reference)
        rows = self.coarse.probe(v, self.probes, extra=self._hint)
        self._hint = None
        rows, exact_at = self._with_word_probe(a, rows) if self._probing else (rows, None)
        self._probing = True
        if route is not None:
            self._check_route(route)
            keep = self._route_code[rows] == self.route_names.index(route)
            if exact_at is not None:  # their positions among the rows kept
                exact_at = (np.cumsum(keep) - 1)[exact_at[keep[exact_at]]]
            rows = rows[keep]
            if rows.size == 0:
                rows, exact_at = np.flatnonzero(self._route_code
                                                == self.route_names.index(route)), None
        s, cand, ref = self._window(a, v, rows, exact_at)
        best = float(s.max())
        spread = best - ref
        self._spread = spread if np.isfinite(spread) and spread > 0 else None
        res = self._result(rows, s, cand, ref, self._spread, k, radius_m, sharpness)
        self._full_best = self._jump(res)
        return res

    def _jump(self, res) -> tuple[str, float] | None:
        """The full search's best place, or ``None`` when it does not contradict the
        converged estimate of the plan: it lies near it, or beats the best row near it by
        at most ``jump_margin`` of its margin over the median score."""
        best = (res.route, res.position_m)
        if self._tracked is None:
            return best
        route, pos, radius = self._tracked
        if res.route == route and abs(res.position_m - pos) <= radius:
            return best  # they agree
        near = res.scores[self.near_rows(route, pos, radius)]
        near = near[np.isfinite(near)]
        spread = res.score - res.reference if res.reference is not None else np.nan
        if not near.size or not np.isfinite(spread) or spread <= 0:
            return best
        return best if res.score - near.max() > self.jump_margin * spread else None

    def _with_word_probe(self, a: np.ndarray, rows: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray | None]:
        """``rows`` and the word probe's best rows not among them; the positions of all the
        probe's rows in the result (``None``: no word probe)."""
        if self.probe is None:
            return rows, None
        found = self.probe.top(a, self.rerank, self.probe_words)
        mark = self.__dict__.get("_mark")
        if mark is None:
            mark = self._mark = np.zeros(self.n, bool)
        mark[found] = True
        inside = np.flatnonzero(mark[rows])
        mark[rows[inside]] = False
        outside = found[mark[found]]
        mark[found] = False  # the buffer is all False again
        at = np.concatenate([inside, rows.size + np.arange(outside.size)])
        return np.concatenate([rows, outside]), at


def _positive(name: str, value) -> int:
    """``value`` as a positive int; ConfigError naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ConfigError(f"{name} must be a positive integer or None, got {value!r}")
    return int(value)
