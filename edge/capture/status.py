"""The live status line of ``edge record``.

``rec 00:01:23  frames 2490  29.9 fps  drops 3  12.40 m  1.32 m/s  NTP ok +-12 ms  disk 20.1 GB``
followed by the active warnings.  Speed is the wheel distance over the last
``window_s`` seconds of edges.
"""

from __future__ import annotations

from collections import deque


class Speedometer:
    """Walking speed (m/s) from wheel ticks over a sliding window of ``window_s`` seconds."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._q: deque[tuple[float, int]] = deque()

    def add(self, t: float, ticks: int) -> None:
        self._q.append((t, ticks))
        while len(self._q) > 2 and self._q[0][0] < t - self.window_s:
            self._q.popleft()

    def speed(self, now: float, metres_per_tick: float | None) -> float:
        if not metres_per_tick or len(self._q) < 1:
            return 0.0
        t0, k0 = self._q[0]
        t1, k1 = self._q[-1]
        if now - t1 > self.window_s:  # no edge lately: standing still
            return 0.0
        span = max(now - t0, 1e-9)
        return abs(k1 - k0) * metres_per_tick / span


def clock_hms(seconds: float) -> str:
    s = int(max(0.0, seconds))
    return f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}"


def status_line(*, elapsed: float, frames: int, fps: float, drops: int, distance_m: float | None,
                speed: float, ntp: str, free_bytes: int | None, warnings=()) -> str:
    """One status line (no newline)."""
    dist = f"{distance_m:.2f} m" if distance_m is not None else "-- m"
    disk = f"disk {free_bytes / 1e9:.1f} GB" if free_bytes is not None else "disk ?"
    line = (f"rec {clock_hms(elapsed)}  frames {frames}  {fps:.1f} fps  drops {drops}  {dist}  "
            f"{speed:.2f} m/s  {ntp}  {disk}")
    if warnings:
        line += "  [" + "; ".join(warnings) + "]"
    return line
