"""Forward-backward smoothing of a whole walk on the filter's grid (beyond the paper).

The live filter (:class:`edge.localize.filter.GridFilter`) answers each frame
from the frames before it.  A walk that is already over can do better: each
frame's position is also told by the frames after it.  :func:`smooth` runs
the same hidden Markov model both ways (the forward-backward algorithm):

- forward, ``alpha_t = L_t * T_t(alpha_{t-1})`` normalised: exactly the live
  filter's belief after frame ``t`` (``L_t`` the frame's cell likelihoods,
  ``T_t`` the motion model of :meth:`GridFilter.transition` over the frame
  interval);
- backward, ``beta_T = 1`` and ``beta_t = T_{t+1}^T(L_{t+1} * beta_{t+1})``
  (:meth:`GridFilter.transition_adjoint`), normalised;
- the smoothed belief of frame ``t`` is ``alpha_t * beta_t``, normalised.

Each frame then gets the route with the most smoothed mass, the position on
it (the belief's mean near its mode), an uncertainty (RMS spread, metres)
and a confidence (the smoothed mass within ``converge_radius_m`` of the
position, 0..1), read off the belief as the live filter reads its own
(:func:`read_belief`).

Memory: the forward beliefs are kept in float64 (a walk that starts lost carries
probabilities far below float32's range), ``8 * C * S * T`` bytes for ``C``
cells, ``S`` speeds and ``T`` frames (about 9 MB for two 60 m corridors and
a thousand frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edge.errors import ConfigError
from edge.localize.filter import GridFilter

#: Largest forward-belief store :func:`smooth` will hold, bytes.
MAX_STORE_BYTES = 1 << 30


@dataclass(frozen=True)
class Smoothed:
    """Per-frame answers of :func:`smooth` (and the forward filter's, for comparison).

    Arrays are ``(T,)``: ``route`` (object), ``position_m``, ``uncertainty_m``,
    ``confidence`` (0..1), ``route_probability`` (0..1), and the same from the
    forward pass alone: ``forward_route``, ``forward_position_m``.
    """

    route: np.ndarray
    position_m: np.ndarray
    uncertainty_m: np.ndarray
    confidence: np.ndarray
    route_probability: np.ndarray
    forward_route: np.ndarray
    forward_position_m: np.ndarray

    def __len__(self) -> int:
        return len(self.position_m)


def read_belief(flt: GridFilter, belief: np.ndarray) -> tuple[str, float, float, float, float]:
    """``(route, position_m, uncertainty_m, confidence, route_probability)`` of ``belief (C, S)``.

    The live filter's reading (:meth:`GridFilter.estimate`) of any belief on
    ``flt``'s grid; ``confidence`` is the mass within ``converge_radius_m``
    of the position (the quantity ``converged`` thresholds).
    """
    cfg = flt.config
    cells = belief.sum(axis=1)
    mass = np.bincount(flt.cell_route, weights=cells, minlength=len(flt.route_names))
    r = int(np.argmax(mass))
    on = flt.cell_route == r
    b, x = cells[on], flt.cell_pos[on]
    mode = x[int(np.argmax(b))]
    near = np.abs(x - mode) <= cfg.mode_window_m
    est = float((b[near] * x[near]).sum() / b[near].sum())
    unc = float(np.sqrt((b * (x - est) ** 2).sum() / b.sum()))
    within = float(b[np.abs(x - est) <= cfg.converge_radius_m].sum() / cells.sum())
    return flt.route_names[r], est, unc, within, float(mass[r] / cells.sum())


def smooth(flt: GridFilter, likelihoods: np.ndarray, t: np.ndarray,
           step_hz: np.ndarray | None = None) -> Smoothed:
    """Smooth a whole walk.

    Parameters
    ----------
    flt : the grid and motion model (its current belief is not used or changed).
    likelihoods : ``(T, C)`` each frame's cell likelihoods
        (:meth:`GridFilter.cell_likelihoods` of its query's scores).
    t : ``(T,)`` frame times, seconds, non-decreasing.
    step_hz : ``(T,)`` walking cadence per frame (NaN where unknown), or ``None``.
    """
    lik = np.asarray(likelihoods, np.float64)
    t = np.asarray(t, np.float64)
    n = len(t)
    if lik.shape != (n, flt.n_cells) or n == 0:
        raise ConfigError(f"smoothing needs (T, {flt.n_cells}) likelihoods for T = {n} frames, "
                          f"got {lik.shape}")
    if np.any(np.diff(t) < 0):
        raise ConfigError("smoothing needs frame times that never decrease")
    hz = [None] * n if step_hz is None else [
        None if not np.isfinite(h) else float(h) for h in np.asarray(step_hz, np.float64)]
    n_speeds = flt.belief.shape[1]
    need = 8 * flt.n_cells * n_speeds * n
    if need > MAX_STORE_BYTES:
        raise ConfigError(f"a walk of {n} frames over {flt.n_cells} cells needs "
                          f"{need / 2**20:.0f} MB to smooth; split it into shorter walks")
    prior = np.tile(flt.speed_prior / flt.n_cells, (flt.n_cells, 1))
    alphas = np.empty((n, flt.n_cells, n_speeds))
    forward = []
    a = prior
    for i in range(n):
        if i > 0:
            a = flt.transition(a, t[i] - t[i - 1], hz[i], total=1.0)
            a = a / a.sum()
        post = a * lik[i][:, None]
        total = post.sum()
        a = post / total if total > 0 and np.isfinite(total) else a
        alphas[i] = a
        forward.append(read_belief(flt, a))
    out = []
    beta = np.ones((flt.n_cells, n_speeds))
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            beta = flt.transition_adjoint(lik[i + 1][:, None] * beta, t[i + 1] - t[i], hz[i + 1])
            beta = beta / beta.max()
        g = alphas[i] * beta
        total = g.sum()
        out.append(read_belief(flt, g / total if total > 0 and np.isfinite(total) else alphas[i]))
    out.reverse()
    return Smoothed(
        route=np.array([o[0] for o in out], dtype=object),
        position_m=np.array([o[1] for o in out]),
        uncertainty_m=np.array([o[2] for o in out]),
        confidence=np.array([o[3] for o in out]),
        route_probability=np.array([o[4] for o in out]),
        forward_route=np.array([f[0] for f in forward], dtype=object),
        forward_position_m=np.array([f[1] for f in forward]),
    )
