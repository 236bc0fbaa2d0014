"""The temporal filter of :mod:`edge.localize`, run offline over a query pass.

The paper localizes every frame on its own; :class:`edge.localize.filter.GridFilter`
(an HMM forward filter on a grid of cells along the route with a pedestrian
motion model) uses the frames' times as well.  Here it is fed the same
kernel rows the per-frame protocol uses, frame after frame in time order,
with the query's real frame intervals, and its estimate after each frame is
the filtered position.  :func:`filtered_estimates` sees only the query's route (the route is given,
as in the paper's protocol); :func:`filtered_site_estimates` sees all routes
(route identification).  Both use the filter's default configuration.
:func:`device_filtered_estimates` feeds the same filter as the wearable does
with the fast path's query: each frame asks the windowed query
(:class:`edge.index.windowed.WindowedMatcher`) for the rows the belief plans.
"""

from __future__ import annotations

import numpy as np


def filter_name() -> str | None:
    """Name and parameters of the filter in use (part of cache keys), or ``None`` if absent."""
    try:
        from edge.localize.filter import FilterConfig, GridFilter  # noqa: F401
    except ImportError:
        return None
    return f"GridFilter {FilterConfig()!r}"


def filtered_estimates(
    scores: np.ndarray, db_pos: np.ndarray, times: np.ndarray
) -> np.ndarray | None:
    """Filtered position estimates, metres, ``(Q,)``; ``None`` when no filter is available.

    Parameters
    ----------
    scores : ``(Q, N)`` kernel rows of the query frames, in time order.
    db_pos : ``(N,)`` ground-truth positions of the database frames, metres.
    times : ``(Q,)`` the query frames' ``t_mono`` seconds.
    """
    try:
        from edge.localize.filter import GridFilter
    except ImportError:
        return None
    f = GridFilter(np.full(len(db_pos), "route", dtype=object), np.asarray(db_pos, float))
    est = np.empty(len(scores))
    prev = None
    for i, row in enumerate(scores):
        dt = None if prev is None else max(0.0, float(times[i] - prev))
        est[i] = f.update(np.asarray(row, dtype=np.float64), dt=dt).position_m
        prev = float(times[i])
    return est


def device_filtered_estimates(
    queries: np.ndarray, database: np.ndarray, db_pos: np.ndarray, times: np.ndarray,
    seed: int = 0,
) -> np.ndarray:
    """Filtered position estimates, metres, ``(Q,)``, of the device's windowed chi2 query.

    ``queries (Q, K)`` in time order (their ``times``, seconds) and ``database (N, K)``
    histograms at ``db_pos`` metres along one route.  A
    :class:`~edge.index.windowed.WindowedMatcher` with the projection of
    :func:`edge.index.fast.projected_kernel` (``seed``) and its default plan (a full
    search at least every half second of the frames' times) answers each frame, and
    the filter weighs what it answers, as :class:`edge.localize.pipeline.Localizer` does.
    """
    from edge.index.fast import ProjectedMatcher
    from edge.index.store import EncodingSet
    from edge.index.windowed import WindowedMatcher
    from edge.localize.filter import GridFilter

    db = np.atleast_2d(np.asarray(database, np.float32))
    n = len(db)
    rows = EncodingSet(model={"sha256": "0" * 64, "scoring": "chi2", "encoding": "ha"},
                       kind="dense", dim=db.shape[1], frame_ids=np.arange(n),
                       frame_idx=np.arange(n), pass_ids=np.zeros(n, object),
                       routes=np.full(n, "route", object),
                       positions=np.asarray(db_pos, np.float64), dense=db)
    matcher = WindowedMatcher.from_matcher(ProjectedMatcher(rows, seed=seed))
    f = GridFilter(rows.routes, rows.positions)
    est = np.empty(len(queries))
    prev = None
    for i, q in enumerate(np.atleast_2d(np.asarray(queries, np.float32))):
        dt = None if prev is None else max(0.0, float(times[i] - prev))
        plan = matcher.plan(f)
        res = matcher.query(q) if plan is None else matcher.query(q, rows=plan)
        est[i] = f.update(res.scores, dt=dt, rows=getattr(res, "rows", None),
                          reference=getattr(res, "reference", None),
                          spread=getattr(res, "spread", None)).position_m
        prev = float(times[i])
    return est


def filtered_site_estimates(
    scores: np.ndarray, db_routes: np.ndarray, db_pos: np.ndarray, times: np.ndarray
) -> tuple[list[str], np.ndarray] | None:
    """Route not given: one filter over every route's database frames.

    ``scores`` ``(Q, N)`` are the query frames' standardised kernel rows
    against the database frames of all routes (``db_routes``, ``db_pos``
    metres).  Returns the filter's route and position (metres) after each
    frame, or ``None`` when no filter is available.
    """
    try:
        from edge.localize.filter import GridFilter
    except ImportError:
        return None
    f = GridFilter(np.asarray(db_routes, dtype=object), np.asarray(db_pos, float))
    routes, est = [], np.empty(len(scores))
    prev = None
    for i, row in enumerate(scores):
        dt = None if prev is None else max(0.0, float(times[i] - prev))
        e = f.update(np.asarray(row, dtype=np.float64), dt=dt)
        routes.append(e.route)
        est[i] = e.position_m
        prev = float(times[i])
    return routes, est
