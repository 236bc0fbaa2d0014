"""Clocks: the monotonic and wall clocks a recording is timestamped with.

:class:`SystemClock` reads the kernel's clocks; :class:`ManualClock` is
advanced by hand (tests, the synthetic world), so no test sleeps and timing
is exact.  Both offer ``monotonic()`` and ``wall()`` in seconds.
"""

from __future__ import annotations

import time


class Clock:
    """Interface: ``monotonic()`` (CLOCK_MONOTONIC seconds) and ``wall()`` (epoch seconds)."""

    def monotonic(self) -> float:
        raise NotImplementedError

    def wall(self) -> float:
        raise NotImplementedError

    def sleep(self, seconds: float) -> None:
        raise NotImplementedError


class SystemClock(Clock):
    """The kernel's CLOCK_MONOTONIC and CLOCK_REALTIME."""

    def monotonic(self) -> float:
        return time.clock_gettime(time.CLOCK_MONOTONIC)

    def wall(self) -> float:
        return time.clock_gettime(time.CLOCK_REALTIME)

    def sleep(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds))


class ManualClock(Clock):
    """A clock that moves only when told to.

    ``wall() = monotonic() + offset``; :meth:`step_wall` simulates an NTP step.
    """

    def __init__(self, start: float = 1000.0, wall_offset: float = 1.7e9) -> None:
        self._mono = float(start)
        self.wall_offset = float(wall_offset)

    def monotonic(self) -> float:
        return self._mono

    def wall(self) -> float:
        return self._mono + self.wall_offset

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (must be >= 0)."""
        if seconds < 0:
            raise ValueError(f"ManualClock cannot go backwards (advance by {seconds})")
        self._mono += seconds

    def set(self, t_mono: float) -> None:
        """Move the monotonic time to ``t_mono`` (not earlier than now)."""
        self.advance(t_mono - self._mono)

    def sleep(self, seconds: float) -> None:
        self.advance(max(0.0, seconds))

    def step_wall(self, seconds: float) -> None:
        """Step the wall clock by ``seconds`` (as NTP would), leaving monotonic time alone."""
        self.wall_offset += seconds
