"""Health checks of a recording: NTP, disk, frame rate, wheel motion.

Each check has a mode from ``[checks]``: ``"warn"`` (an event in the pass
and a warning on the status line), ``"refuse"`` (refuse to start, or stop
the pass cleanly), or ``"off"``.  :meth:`Monitor.preflight` runs the
checks that make sense before recording (NTP, disk); :meth:`Monitor.update`
runs all of them on the live status and reports each problem once when it
appears (and once when it clears).
"""

from __future__ import annotations

import shutil
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from edge.capture.config import ChecksConfig
from edge.errors import HardwareError
from edge.hardware.clock import Clock


@dataclass(frozen=True)
class Finding:
    """A check's change of state: ``active`` (a problem appeared) or cleared."""

    check: str  # "ntp", "disk", "fps", "wheel_idle"
    mode: str  # "warn" or "refuse"
    active: bool
    message: str


def free_bytes(path: Path) -> int:
    """Free bytes on the file system holding ``path`` (or its nearest existing parent)."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free


class Monitor:
    """Evaluates the checks of ``cfg`` on the clock ``clock`` for passes stored in ``passes_dir``."""

    def __init__(self, cfg: ChecksConfig, clock: Clock, passes_dir: Path, disk_free=free_bytes) -> None:
        self.cfg, self.clock, self.passes_dir = cfg, clock, Path(passes_dir)
        self.disk_free = disk_free
        self.active: dict[str, Finding] = {}
        self.stop_reason: str | None = None
        self._frames: deque[float] = deque()
        self._start: float | None = None

    # -- the checks themselves ------------------------------------------------
    def _ntp(self):
        state = self.clock.ntp()
        if state.synchronised:
            return None
        return (f"the clock is not NTP-synchronised ({state.state}); wall times in the pass may be "
                "wrong: let systemd-timesyncd or chrony synchronise it (or set [checks] ntp = "
                "\"warn\" or \"off\" to record anyway)")

    def _disk(self):
        free = self.disk_free(self.passes_dir)
        floor = self.cfg.disk_min_mb * 1e6
        if free >= floor:
            return None
        return (f"only {free / 1e6:.0f} MB free for passes in {self.passes_dir} (floor "
                f"[checks] disk_min_mb = {self.cfg.disk_min_mb:.0f}); free space or lower the floor")

    def _fps(self):
        q = self._frames
        if len(q) < 2 or q[-1] - self._start < self.cfg.fps_window_s:
            return None
        fps = (len(q) - 1) / max(q[-1] - q[0], 1e-9)
        if fps >= self.cfg.fps_floor:
            return None
        return (f"the camera delivers {fps:.1f} fps, below the floor [checks] fps_floor = "
                f"{self.cfg.fps_floor:g}; check light (exposure), USB bandwidth and CPU load")

    def _wheel_idle(self, last_edge):
        now = self.clock.monotonic()
        since = last_edge if last_edge is not None else self._start
        if since is None or now - since < self.cfg.wheel_idle_s:
            return None
        return (f"the wheel has not moved for {now - since:.0f} s ([checks] wheel_idle_s = "
                f"{self.cfg.wheel_idle_s:g}); check the encoder cable")

    # -- running them ---------------------------------------------------------
    def preflight(self) -> list[Finding]:
        """Checks before a pass starts; raises :class:`HardwareError` for a refusing check."""
        out = []
        for name, fn in (("ntp", self._ntp), ("disk", self._disk)):
            mode = getattr(self.cfg, name)
            if mode == "off":
                continue
            message = fn()
            if message is None:
                continue
            if mode == "refuse":
                raise HardwareError(f"refusing to record: {message}")
            out.append(Finding(name, mode, True, message))
        return out

    def start(self) -> None:
        """A pass starts now."""
        self._start = self.clock.monotonic()
        self._frames.clear()
        self.active.clear()
        self.stop_reason = None

    def frame(self, t_mono: float) -> None:
        """Note a delivered frame (for the frame-rate window)."""
        q = self._frames
        q.append(t_mono)
        while q and q[0] < t_mono - self.cfg.fps_window_s:
            q.popleft()

    def fps(self) -> float:
        """Frames per second over the window so far."""
        q = self._frames
        return (len(q) - 1) / (q[-1] - q[0]) if len(q) > 1 and q[-1] > q[0] else 0.0

    def update(self, last_edge_t: float | None, include=("ntp", "disk", "fps", "wheel_idle")) -> list[Finding]:
        """Run the checks on the live state; return the findings that changed."""
        fns = {"ntp": self._ntp, "disk": self._disk, "fps": self._fps,
               "wheel_idle": lambda: self._wheel_idle(last_edge_t)}
        changed = []
        for name in include:
            mode = getattr(self.cfg, name)
            if mode == "off":
                continue
            message = fns[name]()
            was = self.active.get(name)
            if message is not None and was is None:
                f = Finding(name, mode, True, message)
                self.active[name] = f
                changed.append(f)
                if mode == "refuse" and self.stop_reason is None:
                    self.stop_reason = message
            elif message is None and was is not None:
                del self.active[name]
                changed.append(Finding(name, mode, False, f"{name}: back to normal"))
        return changed
