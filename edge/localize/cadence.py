"""Walking cadence (steps per second) from an IMU's accelerometer.

Each step is a bump of vertical acceleration, so the magnitude of the
acceleration, minus its mean, oscillates at the step frequency (about 1.6
to 2.2 Hz when walking).  :func:`step_cadence` finds it as the strongest
peak of the normalised autocorrelation over the last ``window_s`` seconds,
searched between ``min_hz`` and ``max_hz``; too weak a peak (standing, or
no rhythm) gives ``None``.  The temporal filter uses the cadence as a
measurement of the walking speed (``step_hz * step_length_m``).
"""

from __future__ import annotations

import numpy as np


def step_cadence(t: np.ndarray, accel: np.ndarray, at: float, window_s: float = 4.0,
                 min_hz: float = 1.0, max_hz: float = 3.0, rate_hz: float = 50.0,
                 min_peak: float = 0.3) -> float | None:
    """Step frequency (Hz) at time ``at`` from accelerometer samples before it.

    Parameters
    ----------
    t : ``(K,)`` sample times, seconds (CLOCK_MONOTONIC), increasing.
    accel : ``(K, 3)`` accelerations, m/s^2.
    at : the time to estimate at; samples in ``[at - window_s, at]`` are used.
    rate_hz : the samples are resampled to this rate first (IMUs jitter).
    min_peak : the autocorrelation peak (0..1) needed to call it walking.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.size < 8:
        return None
    lo, hi = np.searchsorted(t, [at - window_s, at], side="right")
    if hi - lo < 8 or t[hi - 1] - t[lo] < 2.0 / min_hz:
        return None
    ts = t[lo:hi]
    mag = np.linalg.norm(np.asarray(accel, dtype=np.float64)[lo:hi], axis=1)
    grid = np.arange(ts[0], ts[-1], 1.0 / rate_hz)
    x = np.interp(grid, ts, mag)
    x = x - x.mean()
    energy = float(x @ x)
    if energy <= 1e-9:
        return None
    lag_lo = max(1, int(rate_hz / max_hz))
    lag_hi = min(x.size - 1, int(np.ceil(rate_hz / min_hz)))
    if lag_hi <= lag_lo:
        return None
    ac = np.array([x[:-k] @ x[k:] for k in range(lag_lo, lag_hi + 1)]) / energy
    best = int(np.argmax(ac))
    if ac[best] < min_peak:
        return None
    k = lag_lo + best
    if 0 < best < ac.size - 1:  # parabolic refinement of the peak's lag
        a, b, c = ac[best - 1], ac[best], ac[best + 1]
        den = a - 2 * b + c
        if den < 0:
            k = k + 0.5 * (a - c) / den
    return float(rate_hz / k)
