"""Ground truth of a pass: each frame's position along the route, from the wheel log.

The surveyor's wheel logs ``(t_mono, ticks)``: the cumulative signed tick
count after each counted edge, on the same monotonic clock as the frames.
A frame's position is the tick count linearly interpolated at the frame's
time, times the wheel's calibration in metres per tick.  This is the
paper's alignment of wheel readings to frames by timestamp (Sec. 3,
"Dataset"), done on one clock instead of through NTP.

Tick count 0 is the route's origin (the recorder starts the wheel at 0).
Frames before the first or after the last wheel sample take the first or
last sample's count (clamping): the wheel cannot say more there.
"""

from __future__ import annotations

import numpy as np

from edge.errors import InputDataError


def positions_from_wheel(
    frame_t: np.ndarray,
    wheel_t: np.ndarray,
    wheel_ticks: np.ndarray,
    metres_per_tick: float,
) -> np.ndarray:
    """Positions of frames in metres along the route.

    Parameters
    ----------
    frame_t : ``(N,)`` frame times, CLOCK_MONOTONIC seconds.
    wheel_t : ``(M,)`` wheel sample times on the same clock, non-decreasing, ``M >= 1``.
    wheel_ticks : ``(M,)`` cumulative signed tick counts at ``wheel_t``.
    metres_per_tick : wheel calibration, metres per tick (> 0).

    Returns
    -------
    ``(N,) float64`` metres: ``interp(frame_t, wheel_t, wheel_ticks) * metres_per_tick``,
    clamped to the first/last sample outside ``[wheel_t[0], wheel_t[-1]]``.
    Where several samples share one time, the last one (the count after all
    of that instant's edges) is used.

    Raises :class:`~edge.errors.InputDataError` on empty or decreasing wheel
    times, mismatched lengths, or a non-positive calibration.
    """
    frame_t = np.asarray(frame_t, dtype=np.float64)
    wt = np.asarray(wheel_t, dtype=np.float64).ravel()
    wk = np.asarray(wheel_ticks, dtype=np.float64).ravel()
    if wt.shape != wk.shape:
        raise InputDataError(
            f"wheel log has {wt.size} times but {wk.size} tick counts; they must pair up"
        )
    if wt.size == 0:
        raise InputDataError("wheel log is empty: no position can be derived; record wheel edges")
    if not np.all(np.isfinite(wt)) or not np.all(np.isfinite(wk)):
        raise InputDataError("wheel log contains NaN or infinite values")
    steps = np.diff(wt)
    if np.any(steps < 0):
        bad = int(np.argmax(steps < 0)) + 1
        raise InputDataError(
            f"wheel sample {bad}: time {float(wt[bad])!r} is before the previous sample's "
            f"{float(wt[bad - 1])!r}; wheel times must not decrease"
        )
    if not (np.isfinite(metres_per_tick) and metres_per_tick > 0):
        raise InputDataError(
            f"metres_per_tick={metres_per_tick!r}: expected a positive wheel calibration"
        )
    if wt.size > 1:
        last = np.append(steps > 0, True)  # keep the last sample of each equal-time run
        wt, wk = wt[last], wk[last]
    return np.interp(frame_t, wt, wk) * float(metres_per_tick)
