"""The temporal filter of :mod:`edge.localize`, run offline over a query pass.

The paper localizes every frame on its own; :class:`edge.localize.filter.GridFilter`
(an HMM forward filter on a grid of cells along the route with a pedestrian
motion model) uses the frames' times as well.  Here it is fed the same
kernel rows the per-frame protocol uses, frame after frame in time order,
with the query's real frame intervals, and its estimate after each frame is
the filtered position.  :func:`filtered_estimates` sees only the query's route (the route is given,
as in the paper's protocol); :func:`filtered_site_estimates` sees all routes
(route identification).  Both use the filter's default configuration.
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
