"""A simulated surveyor's wheel rolling along the walker's true path.

The wheel rolls along the route beside the walker, so the distance it turns
is the walker's true position ``z(t)`` (metres from the start mark) times
``1 + scale_error``: a real wheel's circumference is off by up to +-5 % (the
Silverline wheel of the RSM dataset: 10 cm resolution, +-5 % error).  Its
encoder counts every edge of a two-channel quadrature signal (x4 decoding,
:mod:`edge.hardware.quadrature`), one edge per :data:`METRES_PER_TICK` of
*wheel* distance; the calibration it reports is the nominal 0.1 m per tick,
so ground truth derived from its log is off by the scale error, as for real
data.  Edge ``k`` (1-based) happens at the instant the wheel distance first
reaches ``k * 0.1`` m, found by linear interpolation of the true path, and is
timestamped with microsecond resolution on the recording's clock.

:meth:`SimulatedWheel.poll` returns the edges whose time has come on the
clock (a :class:`~edge.hardware.clock.ManualClock` advanced by the synthetic
camera), preceded, on the first call after :meth:`start`, by the count 0 at
the start time: the recorder's zero reading, which anchors the route origin.
"""

from __future__ import annotations

import numpy as np

from edge.errors import ConfigError
from edge.hardware.base import WheelEdge, WheelEncoder
from edge.hardware.clock import Clock

#: Nominal calibration of the simulated wheel, metres per tick (counted edge).
METRES_PER_TICK = 0.1
#: The wheel's specified scale error bound (fraction).
MAX_SCALE_ERROR = 0.05

#: Quadrature states ``AB`` in forward order (00 -> 01 -> 11 -> 10 -> 00).
FORWARD_STATES = (0b00, 0b01, 0b11, 0b10)


def edge_times(t: np.ndarray, z: np.ndarray, scale: float, metres_per_tick: float) -> np.ndarray:
    """Times ``(K,)`` at which the wheel distance ``scale * (z - z[0])`` crosses ``k * metres_per_tick``, k = 1..K.

    ``t`` ``(M,)`` seconds, increasing; ``z`` ``(M,)`` metres, non-decreasing.
    """
    w = scale * (np.asarray(z, np.float64) - z[0])
    k = np.arange(1, int(np.floor(w[-1] / metres_per_tick + 1e-9)) + 1)
    target = k * metres_per_tick
    j = np.clip(np.searchsorted(w, target, side="left"), 1, len(w) - 1)
    w0, w1 = w[j - 1], w[j]
    frac = np.where(w1 > w0, (target - w0) / np.where(w1 > w0, w1 - w0, 1.0), 1.0)
    return t[j - 1] + np.clip(frac, 0, 1) * (t[j] - t[j - 1])


class SimulatedWheel(WheelEncoder):
    """A wheel whose edges come from a known path.

    Parameters
    ----------
    t, z : ``(M,)`` the walk's times (s, relative to ``t0``) and true positions (m).
    clock : the recording's clock; edges are released when ``clock.monotonic()`` reaches them.
    t0 : monotonic time (s) of the walk's ``t = 0``.
    scale_error : the wheel's circumference error, within +-:data:`MAX_SCALE_ERROR`.
    """

    metres_per_tick = METRES_PER_TICK

    def __init__(self, t, z, clock: Clock, t0: float, scale_error: float = 0.0) -> None:
        if not abs(scale_error) <= MAX_SCALE_ERROR:
            raise ConfigError(
                f"wheel scale_error={scale_error!r}: a surveyor's wheel is within "
                f"+-{MAX_SCALE_ERROR}; pass a value in that range"
            )
        self.clock, self.t0, self.scale_error = clock, float(t0), float(scale_error)
        rel = edge_times(np.asarray(t, np.float64), np.asarray(z, np.float64), 1 + scale_error,
                         METRES_PER_TICK)
        self.edge_t = np.round((self.t0 + rel) * 1e6) / 1e6  # microsecond timestamps
        self._next = 0
        self._started = False
        self._zero_sent = False

    def start(self) -> None:
        self._started = True

    def stop(self) -> None:
        self._started = False

    @property
    def ticks(self) -> int:
        return self._next

    def quadrature(self) -> tuple[np.ndarray, np.ndarray]:
        """The simulated A/B signal: edge times ``(K,)`` and the ``AB`` state after each edge ``(K,)``.

        Feeding these transitions, from state 00, to a x4 quadrature decoder
        reproduces the tick counts this wheel reports.
        """
        states = np.asarray(FORWARD_STATES)[np.arange(1, len(self.edge_t) + 1) % 4]
        return self.edge_t.copy(), states

    def poll(self) -> list[WheelEdge]:
        """Edges up to the clock's current time (see the module docstring)."""
        if not self._started:
            return []
        now = self.clock.monotonic()
        out = []
        if not self._zero_sent:
            out.append(WheelEdge(self.t0, 0))
            self._zero_sent = True
        end = int(np.searchsorted(self.edge_t, now, side="right"))
        for k in range(self._next, end):
            out.append(WheelEdge(float(self.edge_t[k]), k + 1))
        self._next = max(self._next, end)
        return out
