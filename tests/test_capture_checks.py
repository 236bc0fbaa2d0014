"""Recording checks: frame-rate floor, wheel idle, NTP, disk; edge-triggered findings."""

from __future__ import annotations

import pytest

from edge.capture.checks import Monitor
from edge.capture.config import ChecksConfig
from edge.errors import HardwareError
from edge.hardware.clock import ManualClock
from edge.hardware.ntp import NtpState

pytestmark = pytest.mark.device


def _monitor(**kw):
    clock = ManualClock(start=0.0)
    cfg = ChecksConfig(**kw)
    return Monitor(cfg, clock, "/nonexistent/passes", disk_free=lambda p: 10**12), clock


def test_fps_floor_reported_once_and_cleared():
    m, clock = _monitor(fps_floor=20.0, fps_window_s=2.0, wheel_idle="off", ntp="off")
    m.start()
    found = []
    for _ in range(90):  # 3 s at 30 fps, then 3 s at 10 fps, then 30 fps again
        clock.advance(1 / 30)
        m.frame(clock.monotonic())
        found += m.update(clock.monotonic())
    for _ in range(30):
        clock.advance(1 / 10)
        m.frame(clock.monotonic())
        found += m.update(clock.monotonic())
    assert [(f.check, f.active) for f in found] == [("fps", True)]
    assert "below the floor" in found[0].message and m.fps() == pytest.approx(10.0, abs=0.6)
    for _ in range(120):
        clock.advance(1 / 30)
        m.frame(clock.monotonic())
        found += m.update(clock.monotonic())
    assert [(f.check, f.active) for f in found] == [("fps", True), ("fps", False)]
    assert m.stop_reason is None  # warn mode never stops


def test_wheel_idle_refuse_sets_stop_reason():
    m, clock = _monitor(wheel_idle="refuse", wheel_idle_s=60.0, fps="off", ntp="off")
    m.start()
    clock.advance(30)
    assert m.update(last_edge_t=25.0) == []
    clock.advance(100)
    (f,) = m.update(last_edge_t=25.0)
    assert f.check == "wheel_idle" and "not moved for 105 s" in f.message
    assert m.stop_reason == f.message


def test_preflight_ntp_warn_and_refuse():
    m, clock = _monitor(ntp="warn")
    clock.ntp_state = NtpState(False, "TIME_ERROR", 16.0, 16.0, "manual")
    (f,) = m.preflight()
    assert f.check == "ntp" and f.mode == "warn"
    m.cfg.ntp = "refuse"
    with pytest.raises(HardwareError, match="refusing to record: the clock is not NTP-synchronised"):
        m.preflight()
    m.cfg.ntp = "off"
    assert m.preflight() == []


def test_disk_floor():
    clock = ManualClock()
    m = Monitor(ChecksConfig(disk="refuse", disk_min_mb=500), clock, "/x", disk_free=lambda p: 100e6)
    with pytest.raises(HardwareError, match="only 100 MB free"):
        m.preflight()
