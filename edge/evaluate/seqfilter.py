"""The temporal filter of :mod:`edge.localize` along a reference image sequence.

:class:`edge.localize.filter.GridFilter` tracks a walker along a route in
metres and seconds.  Between two image sequences the route is the
reference sequence and the natural units are frames: a position is a
reference frame index, time advances one query frame per update, and the
walking prior is a speed in *reference frames per query frame* (1 when both
traversals were sampled alike, as Nordland's seasons).
:data:`FRAME_FILTER` is the filter's configuration in these units, fixed
(not tuned per dataset): one cell per reference frame, speeds 0 .. 2 frames
per frame around a typical 1, the filter's default observation model and
re-initialisation.

:func:`filtered_scores` runs it causally over the queries in order (each
estimate uses only the queries up to it) and returns, per query, the
posterior over reference frames with the filter's estimate ranked first
and a confidence, so the metrics of :mod:`edge.evaluate.placerec` apply:
recall@1 is the share of estimates that are correct, recall@k looks at the
estimate and the ``k - 1`` next most probable frames, and a claim's
confidence is the posterior mass within ``converge_radius_m`` (2) frames
of the estimate.

:func:`device_filtered_scores` is the same filter fed as the wearable feeds
it: each query asks the device's windowed query
(:class:`edge.index.windowed.WindowedMatcher`) for the rows the filter's
belief plans, so the fast path's filter rows measure the query the device
runs with the filter on, not a matrix of full searches.
"""

from __future__ import annotations

import numpy as np

#: GridFilter's configuration with positions in reference frames and time in query frames.
FRAME_FILTER_PARAMS = dict(
    cell_m=1.0, v_max=2.0, n_speeds=9, accel_sigma=0.1, speed_reset_per_s=0.05,
    typical_speed=1.0, typical_sigma=0.25, p_still=0.1, revert_s=10.0, sigma_rate=0.5,
    route_switch_per_s=0.0, reinit_per_s=0.02, mode_window_m=3.0, converge_radius_m=2.0,
)


def frame_filter_config():
    """:data:`FRAME_FILTER_PARAMS` as a :class:`~edge.localize.filter.FilterConfig`."""
    from edge.localize.filter import FilterConfig

    return FilterConfig(**FRAME_FILTER_PARAMS)


def filtered_scores(scores: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the frame filter over ``scores`` ``(Q, R)``, queries in travel order.

    Returns ``(ranked (Q, R) float64, estimates (Q,) int64, confidence (Q,) float64)``:
    ``ranked[q]`` is the posterior over reference frames after query ``q``
    with ``ranked[q, estimates[q]]`` raised above every other entry (to
    ``1 + confidence``); ``estimates[q]`` is the filter's position estimate
    rounded to a reference frame; ``confidence[q]`` the posterior mass within
    ``converge_radius_m`` frames of it.
    """
    from edge.localize.filter import GridFilter

    s = np.asarray(scores, dtype=np.float64)
    n_q, n_r = s.shape
    f = GridFilter(np.full(n_r, "sequence", dtype=object), np.arange(n_r, dtype=np.float64),
                   frame_filter_config())
    out = _Posteriors(n_q, n_r, f.config.converge_radius_m)
    for q in range(n_q):
        out.add(q, f, f.update(s[q], dt=1.0))
    return out.ranked, out.estimates, out.confidence


#: Query frames between the device query's full searches along a sequence: the device's
#: half second (edge.index.windowed.WINDOW_DEFAULTS["full_every_s"]) at 15 frames a second.
SEQUENCE_FULL_EVERY = 8


def device_filtered_scores(queries: np.ndarray, database: np.ndarray, seed: int = 0
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`filtered_scores` with each query asked of the device's windowed chi2 query.

    ``queries (Q, K)`` in travel order and ``database (N, K)``: non-negative
    histograms.  A :class:`~edge.index.windowed.WindowedMatcher` (the
    projection of :func:`edge.index.fast.projected_kernel`: 32 dimensions,
    100 re-ranked rows, ``seed``) over the references, with a full search at
    least every :data:`SEQUENCE_FULL_EVERY` query frames, plans each query's
    rows from the filter's belief, and the filter weighs what it answers,
    as :class:`edge.localize.pipeline.Localizer` does on the wearable.
    Returns what :func:`filtered_scores` returns.
    """
    from edge.index.fast import ProjectedMatcher
    from edge.index.store import EncodingSet
    from edge.index.windowed import WindowedMatcher
    from edge.localize.filter import GridFilter

    db = np.atleast_2d(np.asarray(database, np.float32))
    q = np.atleast_2d(np.asarray(queries, np.float32))
    n_q, n_r = len(q), len(db)
    rows = EncodingSet(model={"sha256": "0" * 64, "scoring": "chi2", "encoding": "ha"},
                       kind="dense", dim=db.shape[1], frame_ids=np.arange(n_r),
                       frame_idx=np.arange(n_r), pass_ids=np.zeros(n_r, object),
                       routes=np.full(n_r, "sequence", object),
                       positions=np.arange(n_r, dtype=np.float64), dense=db)
    matcher = WindowedMatcher.from_matcher(ProjectedMatcher(rows, seed=seed),
                                           full_every=SEQUENCE_FULL_EVERY, full_every_s=None)
    f = GridFilter(rows.routes, rows.positions, frame_filter_config())
    out = _Posteriors(n_q, n_r, f.config.converge_radius_m)
    for i in range(n_q):
        plan = matcher.plan(f)
        res = matcher.query(q[i]) if plan is None else matcher.query(q[i], rows=plan)
        est = f.update(res.scores, dt=1.0, rows=getattr(res, "rows", None),
                       reference=getattr(res, "reference", None),
                       spread=getattr(res, "spread", None))
        out.add(i, f, est)
    return out.ranked, out.estimates, out.confidence


class _Posteriors:
    """Per query, the filter's posterior over reference frames, its estimate ranked first."""

    def __init__(self, n_q: int, n_r: int, radius: float) -> None:
        self.ranked = np.empty((n_q, n_r))
        self.estimates = np.empty(n_q, dtype=np.int64)
        self.confidence = np.empty(n_q)
        self._frames, self._radius, self._n_r = np.arange(n_r), radius, n_r

    def add(self, q: int, f, est) -> None:
        post = f.belief.sum(axis=1)[:self._n_r]
        post = post / post.sum()
        e = int(np.clip(np.rint(est.position_m), 0, self._n_r - 1))
        conf = float(post[np.abs(self._frames - e) <= self._radius].sum())
        self.ranked[q] = post
        self.ranked[q, e] = 1.0 + conf
        self.estimates[q], self.confidence[q] = e, conf
