"""Clocks: the monotonic and wall clocks a recording is timestamped with.

:class:`SystemClock` reads the kernel's clocks; :class:`ManualClock` is
advanced by hand (tests, the synthetic world), so no test sleeps and timing
is exact.  Both offer ``monotonic()`` and ``wall()`` in seconds, and
``ntp()``, the clock's :class:`~edge.hardware.ntp.NtpState`.

Mapping between the two clocks: :func:`sample_offset` reads the wall clock
between two monotonic reads and keeps the tightest bracket;
:class:`WallMapper` refreshes that offset and maps monotonic times to wall
times; :class:`StepDetector` notices when the offset jumps (an NTP step, a
manual ``date -s``), which the recorder flags in the pass as a
``clock_step`` event.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass

from edge.hardware.ntp import NtpState, read_adjtimex


class Clock:
    """Interface: ``monotonic()`` (CLOCK_MONOTONIC seconds) and ``wall()`` (epoch seconds)."""

    def monotonic(self) -> float:
        raise NotImplementedError

    def wall(self) -> float:
        raise NotImplementedError

    def sleep(self, seconds: float) -> None:
        raise NotImplementedError

    def ntp(self) -> NtpState:
        """The NTP state of the wall clock (unknown unless a backend knows better)."""
        return NtpState(False)


class SystemClock(Clock):
    """The kernel's CLOCK_MONOTONIC and CLOCK_REALTIME."""

    def monotonic(self) -> float:
        return time.clock_gettime(time.CLOCK_MONOTONIC)

    def wall(self) -> float:
        return time.clock_gettime(time.CLOCK_REALTIME)

    def sleep(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds))

    def ntp(self) -> NtpState:
        """The kernel's state, from ``adjtimex(2)``."""
        return read_adjtimex()


class ManualClock(Clock):
    """A clock that moves only when told to.

    ``wall() = monotonic() + offset``; :meth:`step_wall` simulates an NTP step.
    """

    def __init__(self, start: float = 1000.0, wall_offset: float = 1.7e9) -> None:
        self._mono = float(start)
        self.wall_offset = float(wall_offset)
        #: what :meth:`ntp` reports; tests set it to simulate an unsynchronised clock.
        self.ntp_state = NtpState(True, "TIME_OK", 0.01, 0.001, "manual")
        self._timers: list[tuple[float, int, object]] = []
        self._timer_seq = 0

    def ntp(self) -> NtpState:
        return self.ntp_state

    def call_at(self, t_mono: float, callback) -> None:
        """Run ``callback()`` when time reaches ``t_mono``, with ``monotonic() == t_mono``.

        Simulated devices (a wheel driving mock pins, a serial bridge) schedule
        their events here, so each happens at its exact time however far the
        clock is advanced in one go.  Callbacks may schedule further ones.
        """

        self._timer_seq += 1
        heapq.heappush(self._timers, (max(float(t_mono), self._mono), self._timer_seq, callback))

    def monotonic(self) -> float:
        return self._mono

    def wall(self) -> float:
        return self._mono + self.wall_offset

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (must be >= 0)."""
        if seconds < 0:
            raise ValueError(f"ManualClock cannot go backwards (advance by {seconds})")
        target = self._mono + seconds
        while self._timers and self._timers[0][0] <= target:
            t, _, callback = heapq.heappop(self._timers)
            self._mono = max(self._mono, t)
            callback()
        self._mono = target

    def set(self, t_mono: float) -> None:
        """Move the monotonic time to ``t_mono`` (not earlier than now)."""
        self.advance(t_mono - self._mono)

    def sleep(self, seconds: float) -> None:
        self.advance(max(0.0, seconds))

    def step_wall(self, seconds: float) -> None:
        """Step the wall clock by ``seconds`` (as NTP would), leaving monotonic time alone."""
        self.wall_offset += seconds


@dataclass(frozen=True)
class OffsetSample:
    """``wall - monotonic`` at monotonic time ``t_mono``, good to +-``uncertainty`` seconds."""

    t_mono: float
    offset: float
    uncertainty: float


def sample_offset(clock: Clock, tries: int = 7) -> OffsetSample:
    """The wall-minus-monotonic offset, read tightly.

    Each try reads monotonic, wall, monotonic; the try with the shortest
    bracket wins, and its midpoint is paired with the wall reading (the
    approach of ``clock_gettime``-based PTP/NTP samplers).
    """
    best = None
    for _ in range(max(1, tries)):
        m1 = clock.monotonic()
        w = clock.wall()
        m2 = clock.monotonic()
        width = m2 - m1
        if best is None or width < best[0]:
            best = (width, (m1 + m2) / 2.0, w)
    width, mid, w = best
    return OffsetSample(mid, w - mid, width / 2.0)


@dataclass(frozen=True)
class ClockStep:
    """The wall clock jumped by ``step`` seconds relative to the monotonic clock at ``t_mono``."""

    t_mono: float
    step: float
    old_offset: float
    new_offset: float

    def detail(self) -> dict:
        return {"step_s": self.step, "old_offset_s": self.old_offset, "new_offset_s": self.new_offset}


class StepDetector:
    """Flags jumps of ``wall - monotonic`` larger than ``threshold`` seconds.

    NTP slews the clock by at most 500 ppm (0.5 ms per second), so between two
    observations ``dt`` seconds apart the offset may legitimately move by
    ``5e-4 * dt``; anything beyond that plus ``threshold`` is a step.
    """

    SLEW_LIMIT = 5e-4

    def __init__(self, threshold: float = 0.1) -> None:
        self.threshold = float(threshold)
        self._last: tuple[float, float] | None = None
        self.steps: list[ClockStep] = []

    def observe(self, t_mono: float, t_wall: float) -> ClockStep | None:
        """Feed one (monotonic, wall) pair; return a :class:`ClockStep` when the offset jumped."""
        offset = t_wall - t_mono
        last = self._last
        self._last = (t_mono, offset)
        if last is None:
            return None
        allowed = self.threshold + self.SLEW_LIMIT * max(0.0, t_mono - last[0])
        if abs(offset - last[1]) <= allowed:
            return None
        step = ClockStep(t_mono, offset - last[1], last[1], offset)
        self.steps.append(step)
        return step


class WallMapper:
    """Maps monotonic times to wall times with an offset refreshed every ``refresh`` seconds.

    Cameras timestamp frames on the monotonic clock (V4L2 buffer times); the
    wall time of a frame is its monotonic time plus the latest offset, so a
    clock step shows at the next refresh, never inside a frame's timestamp
    arithmetic.
    """

    def __init__(self, clock: Clock, refresh: float = 1.0) -> None:
        self.clock = clock
        self.refresh = float(refresh)
        self._sample = sample_offset(clock)

    @property
    def sample(self) -> OffsetSample:
        return self._sample

    def wall_of(self, t_mono: float) -> float:
        """Wall-clock seconds of the monotonic time ``t_mono``."""
        if self.clock.monotonic() - self._sample.t_mono >= self.refresh:
            self._sample = sample_offset(self.clock)
        return t_mono + self._sample.offset
