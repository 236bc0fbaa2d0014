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
    cfg = frame_filter_config()
    f = GridFilter(np.full(n_r, "sequence", dtype=object), np.arange(n_r, dtype=np.float64),
                   cfg)
    ranked = np.empty((n_q, n_r))
    estimates = np.empty(n_q, dtype=np.int64)
    confidence = np.empty(n_q)
    frames = np.arange(n_r)
    for q in range(n_q):
        est = f.update(s[q], dt=1.0)
        post = f.belief.sum(axis=1)[:n_r]
        post = post / post.sum()
        e = int(np.clip(np.rint(est.position_m), 0, n_r - 1))
        conf = float(post[np.abs(frames - e) <= cfg.converge_radius_m].sum())
        ranked[q] = post
        ranked[q, e] = 1.0 + conf
        estimates[q], confidence[q] = e, conf
    return ranked, estimates, confidence
