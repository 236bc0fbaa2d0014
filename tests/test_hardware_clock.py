"""Clocks: NTP state via adjtimex, offset sampling, step detection, scheduled events."""

from __future__ import annotations

import pytest

from edge.hardware.clock import ManualClock, StepDetector, SystemClock, WallMapper, sample_offset
from edge.hardware.ntp import NtpState, read_adjtimex

pytestmark = pytest.mark.device


def test_adjtimex_reads_this_kernel():
    s = read_adjtimex()
    assert s.source in ("adjtimex", "unavailable")
    if s.source == "adjtimex":
        assert s.state in ("TIME_OK", "TIME_INS", "TIME_DEL", "TIME_OOP", "TIME_WAIT", "TIME_ERROR")
        assert s.max_error_s >= 0 and s.est_error_s >= 0
        assert s.synchronised == (s.state != "TIME_ERROR" and s.synchronised)
    assert SystemClock().ntp().source == s.source


def test_ntp_state_describes_itself():
    assert NtpState(True, "TIME_OK", 0.012, 0.001, "adjtimex").describe() == "NTP ok +-12 ms"
    assert NtpState(False, "TIME_ERROR", 16.0, 16.0, "adjtimex").describe() == "NTP unsynchronised"
    assert NtpState(False).describe() == "NTP unknown"


def test_sample_offset_is_tight_on_the_system_clock():
    s = sample_offset(SystemClock())
    assert s.uncertainty < 1e-3
    assert abs(s.offset - (SystemClock().wall() - SystemClock().monotonic())) < 0.05


def test_step_detector_ignores_slew_flags_steps():
    d = StepDetector(threshold=0.1)
    offset = 1e9
    assert d.observe(0.0, offset) is None
    for k in range(1, 100):  # NTP slewing at 500 ppm is not a step
        assert d.observe(k * 1.0, k * 1.0 + offset + 4.9e-4 * k) is None
    step = d.observe(100.0, 100.0 + offset + 10.0)
    assert step is not None and step.step == pytest.approx(10.0 - 4.9e-4 * 99, abs=1e-6)
    assert d.observe(101.0, 101.0 + offset + 10.0) is None
    assert d.observe(102.0, 102.0 + offset - 0.5).step == pytest.approx(-10.5, abs=1e-3)


def test_wall_mapper_refreshes_and_follows_steps():
    c = ManualClock(start=10.0, wall_offset=100.0)
    m = WallMapper(c, refresh=1.0)
    assert m.wall_of(10.5) == 110.5
    c.step_wall(5.0)
    assert m.wall_of(10.5) == 110.5  # not refreshed yet
    c.advance(1.0)
    assert m.wall_of(11.0) == 116.0


def test_manual_clock_runs_events_at_their_times():
    c = ManualClock(start=0.0)
    seen = []

    def tick(k):
        seen.append((k, c.monotonic()))
        if k < 3:
            c.call_at(c.monotonic() + 0.25, lambda: tick(k + 1))

    c.call_at(0.5, lambda: tick(0))
    c.call_at(0.6, lambda: seen.append(("x", c.monotonic())))
    c.advance(2.0)
    assert seen == [(0, 0.5), ("x", 0.6), (1, 0.75), (2, 1.0), (3, 1.25)]
    assert c.monotonic() == 2.0
    with pytest.raises(ValueError):
        c.advance(-1)
