"""Walking motion, frame times, the simulated wheel and the device profiles."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import ConfigError
from edge.hardware.clock import ManualClock
from edge.hardware.quadrature import QuadratureDecoder
from edge.synth.motion import SPEED_RANGE, frame_times, walk
from edge.synth.profiles import HANDHELD, HEADWORN
from edge.synth.wheel import METRES_PER_TICK, SimulatedWheel


@pytest.mark.parametrize("profile", [HANDHELD, HEADWORN])
def test_walk_starts_and_stops_at_the_marks_at_walking_speed(profile):
    tr = walk(25.0, profile, np.random.default_rng(1))
    assert tr.z[0] == 0 and tr.z[-1] == pytest.approx(25.0)
    assert np.all(np.diff(tr.z) >= 0)
    v = np.gradient(tr.z, tr.t)
    cruise = v[(tr.z > 3) & (tr.z < 22)]
    assert SPEED_RANGE[0] - 0.01 <= cruise.min() and cruise.max() <= SPEED_RANGE[1] + 0.01
    assert cruise.std() > 0.01  # the speed varies
    assert 25.0 / 1.6 < tr.duration < 25.0 / 1.0 + 5
    lo, hi = profile.height_m
    assert lo - 0.05 < tr.y.mean() < hi + 0.05
    bob = tr.y[(tr.z > 3) & (tr.z < 22)]
    assert bob.max() - bob.min() > profile.bob_m  # gait bob is there
    assert np.degrees(np.ptp(tr.yaw)) > 0.5


def test_frame_times_are_irregular_at_the_requested_rate():
    t = frame_times(60.0, 27.0, np.random.default_rng(0))
    dt = np.diff(t)
    assert np.all(dt > 0)
    assert 26.0 < 1 / np.median(dt) < 28.0
    assert dt.std() / dt.mean() > 0.02


def test_wheel_edges_follow_the_path_within_a_tick_and_the_scale_error():
    tr = walk(12.0, HANDHELD, np.random.default_rng(2))
    clock = ManualClock(start=50.0)
    wheel = SimulatedWheel(tr.t, tr.z, clock, 50.0, scale_error=0.04)
    with wheel:
        assert wheel.poll()[0].ticks == 0  # the zero reading at the start
        clock.set(50.0 + tr.duration)
        edges = wheel.poll()
    ticks = np.array([e.ticks for e in edges])
    t = np.array([e.t_mono for e in edges]) - 50.0
    assert np.array_equal(ticks, np.arange(1, len(ticks) + 1))
    assert len(ticks) == int(12.0 * 1.04 / METRES_PER_TICK + 1e-6)
    true = tr.position(t)
    assert np.abs(ticks * METRES_PER_TICK - 1.04 * true).max() < 1e-3
    assert wheel.poll() == []


def test_wheel_releases_edges_only_when_their_time_comes():
    tr = walk(6.0, HANDHELD, np.random.default_rng(3))
    clock = ManualClock(start=0.0)
    wheel = SimulatedWheel(tr.t, tr.z, clock, 0.0)
    wheel.start()
    clock.set(tr.duration / 2)
    first = wheel.poll()
    assert all(e.t_mono <= clock.monotonic() for e in first)
    clock.set(tr.duration)
    rest = wheel.poll()
    assert rest and all(e.t_mono > tr.duration / 2 for e in rest)
    assert rest[-1].ticks == 60


def test_wheel_quadrature_signal_decodes_to_the_same_count():
    tr = walk(5.0, HANDHELD, np.random.default_rng(4))
    wheel = SimulatedWheel(tr.t, tr.z, ManualClock(), 0.0, scale_error=-0.03)
    times, states = wheel.quadrature()
    dec = QuadratureDecoder(initial=0)
    counted = []
    for t, s in zip(times, states, strict=True):
        counted += dec.sample(float(t), int(s))
    assert [k for _, k in counted] == list(range(1, len(times) + 1))
    assert dec.errors == 0


def test_wheel_rejects_an_out_of_spec_scale_error():
    with pytest.raises(ConfigError, match="scale_error"):
        SimulatedWheel([0.0, 1.0], [0.0, 1.0], ManualClock(), 0.0, scale_error=0.2)


def test_profiles_differ_in_every_stage():
    a, b = HANDHELD, HEADWORN
    assert a.hfov_deg != b.hfov_deg and a.height_m != b.height_m
    assert a.colour != b.colour and a.noise != b.noise and a.blur_px != b.blur_px
    assert a.exposure_s != b.exposure_s and a.ev_bias != b.ev_bias
