"""The synthetic camera and simulated wheel through the shared recording loop."""

from __future__ import annotations

import numpy as np
import pytest

from edge.capture.loop import record
from edge.errors import ConfigError
from edge.hardware.clock import ManualClock
from edge.synth.camera import SyntheticCamera
from edge.synth.site import pass_setup
from edge.synth.wheel import SimulatedWheel


class _Writer:
    """Collects what the recording loop hands a pass writer."""

    def __init__(self):
        self.frames, self.wheel = [], []

    def add_frame(self, image, t_mono, t_wall):
        self.frames.append((image, t_mono, t_wall))

    def add_wheel(self, t_mono, ticks):
        self.wheel.append((t_mono, ticks))


@pytest.fixture(scope="module")
def setup():
    return pass_setup(0, 5.0, 0, "handheld", seed=5)


def _camera(su, clock, stride=3, size=(64, 36)):
    return SyntheticCamera(su.scene, su.trajectory, su.profile, clock, size[0], size[1], su.fps,
                           su.captures, stride, np.random.default_rng(1), t0=su.t0)


def test_camera_delivers_every_kth_capture_on_the_clock(setup):
    su = setup
    clock = ManualClock(start=su.t0, wall_offset=su.wall0 - su.t0)
    cam = _camera(su, clock)
    info = cam.open()
    assert (info.width, info.height, info.backend) == (64, 36, "synthetic")
    assert info.fps == pytest.approx(su.fps / 3) and info.extra["frame_stride"] == 3
    assert info.intrinsics["fx"] == pytest.approx(32 / np.tan(np.radians(su.profile.hfov_deg) / 2))
    frames = []
    while (f := cam.read()) is not None:
        assert clock.monotonic() == f.t_mono and f.t_wall == pytest.approx(f.t_mono + su.wall0 - su.t0)
        assert f.image.shape == (36, 64, 3) and f.image.dtype == np.uint8
        frames.append(f)
    assert [f.seq for f in frames] == list(range(len(su.captures[::3])))
    assert np.allclose([f.t_mono - su.t0 for f in frames], su.captures[::3])
    assert len(cam.true_positions) == len(frames)
    assert clock.monotonic() == pytest.approx(su.t0 + su.trajectory.duration)  # wheel can drain
    cam.close()


def test_record_loop_logs_every_wheel_edge(setup):
    su = setup
    clock = ManualClock(start=su.t0)
    cam = _camera(su, clock, stride=5, size=(32, 18))
    wheel = SimulatedWheel(su.trajectory.t, su.trajectory.z, clock, su.t0, su.scale_error)
    writer = _Writer()
    with cam, wheel:
        status = record(cam, wheel, writer, clock)
    assert status.frames == len(writer.frames) == len(cam.true_positions)
    ticks = [k for _, k in writer.wheel]
    assert ticks == list(range(len(ticks)))  # the zero reading, then every edge once
    assert ticks[-1] == int(5.0 * (1 + su.scale_error) / 0.1 + 1e-9)


def test_camera_rejects_bad_sizes_and_strides(setup):
    su = setup
    with pytest.raises(ConfigError, match="size 8x4"):
        _camera(su, ManualClock(), size=(8, 4))
    with pytest.raises(ConfigError, match="stride=0"):
        _camera(su, ManualClock(), stride=0)
