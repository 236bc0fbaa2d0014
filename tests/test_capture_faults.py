"""Faults during a recording: clock steps, stalled and vanished cameras, out-of-order frames."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.capture.config import from_dict
from edge.capture.devices import Devices
from edge.capture.loop import record
from edge.capture.recorder import Recorder
from edge.errors import HardwareError
from edge.hardware.base import Camera, CameraInfo, Frame
from edge.hardware.camera_mock import FaultyCamera, MockCamera
from edge.hardware.clock import ManualClock
from edge.hardware.gpio_mock import ClockedMockFactory
from edge.hardware.wheel_gpio import GpioWheel
from edge.passes import PassWriter, open_pass

pytestmark = pytest.mark.device


def _devices(camera_factory, clock=None):
    clock = clock or ManualClock(start=300.0)
    wheel = GpioWheel(17, 18, pin_factory=ClockedMockFactory(clock), clock=clock, pull="down")
    return Devices(clock, camera_factory(clock), wheel, None, 0.1)


def _cfg(tmp_path, **camera):
    return from_dict({"output": {"dir": str(tmp_path / "p"), "durable": False},
                      "camera": {"backend": "mock", **camera}, "checks": {"stall_s": 0.5}})


@pytest.mark.parametrize("step", [+10.0, -10.0])
def test_clock_step_mid_pass_is_flagged_and_frames_stay_ordered(tmp_path, step):
    devices = _devices(lambda c: MockCamera(90, 30.0, 64, 48, clock=c))
    clock = devices.clock
    t_step = clock.monotonic() + 1.5
    clock.call_at(t_step, lambda: clock.step_wall(step))
    (path,) = Recorder(_cfg(tmp_path), devices=devices, out=open(tmp_path / "log", "w")).run()
    p = open_pass(path)
    steps = [(t, json.loads(d)) for t, kind, d in p.events() if kind == "clock_step"]
    assert len(steps) == 1
    t, detail = steps[0]
    assert detail["step_s"] == pytest.approx(step)
    assert t == pytest.approx(t_step, abs=1 / 30 + 1e-9)
    mono, wall = p.times(), p.wall_times()
    assert len(p) == 90 and np.all(np.diff(mono) > 0)
    jumps = np.diff(wall - mono)
    assert np.count_nonzero(np.abs(jumps) > 1) == 1
    assert p.meta["clock_steps"] == 1


def test_camera_that_vanishes_keeps_committed_frames_and_errors_clearly(tmp_path):
    devices = _devices(lambda c: FaultyCamera(MockCamera(None, 30.0, 64, 48, clock=c), vanish_after=45))
    rec = Recorder(_cfg(tmp_path, restarts=1), devices=devices, out=open(tmp_path / "log", "w"))
    with pytest.raises(HardwareError, match="no frame.*keeps its 45 frames"):
        rec.run()
    (path,) = rec.passes
    p = open_pass(path)
    assert len(p) == 45 and p.complete
    kinds = [k for _, k, _ in p.events()]
    assert kinds.count("camera_error") == 2 and kinds.count("camera_restart") == 1
    assert p.meta["ended_by"] == "camera_failure"
    assert p.thumbnails().shape == (45, 117, 208, 3)


class Flaky(Camera):
    """Loses its device once after ``fail_at`` frames; reopening brings it back."""

    def __init__(self, clock, fail_at=30, total=90):
        self.inner, self.fail_at, self.total, self.n, self.failed = MockCamera(None, 30.0, 64, 48, clock=clock), fail_at, total, 0, False

    def open(self) -> CameraInfo:
        return self.inner.open()

    def read(self) -> Frame | None:
        if self.n >= self.total:
            return None
        if self.n == self.fail_at and not self.failed:
            self.failed = True
            raise HardwareError("camera 'flaky' delivered no frame (stalled or unplugged)")
        self.n += 1
        return self.inner.read()

    def close(self) -> None:
        self.inner.close()


def test_camera_restart_continues_the_pass(tmp_path):
    devices = _devices(lambda c: Flaky(c))
    (path,) = Recorder(_cfg(tmp_path), devices=devices, out=open(tmp_path / "log", "w")).run()
    p = open_pass(path)
    assert len(p) == 90 and p.meta["ended_by"] == "end_of_stream"
    assert [k for _, k, _ in p.events()].count("camera_restart") == 1


def test_stall_is_logged(tmp_path):
    devices = _devices(lambda c: FaultyCamera(MockCamera(60, 30.0, 64, 48, clock=c), stall_after=20, stall_s=2.0))
    (path,) = Recorder(_cfg(tmp_path), devices=devices, out=open(tmp_path / "log", "w")).run()
    p = open_pass(path)
    stalls = [json.loads(d) for _, k, d in p.events() if k == "camera_stall"]
    assert len(stalls) == 1 and stalls[0]["gap_s"] == pytest.approx(2.0, abs=1e-6)
    assert p.meta["camera_stalls"] == 1 and len(p) == 60


class Backwards(Camera):
    """Frames whose monotonic time goes back once (a driver bug): the loop must skip it."""

    def __init__(self, clock):
        self.clock, self.i = clock, 0
        self.times = [1.0, 1.1, 1.2, 1.15, 1.3, 1.4]

    def open(self):
        return CameraInfo(64, 48, 10.0, "test")

    def read(self):
        if self.i >= len(self.times):
            return None
        t = self.times[self.i]
        self.i += 1
        return Frame(self.i, t, t + 1e9, image=np.full((48, 64, 3), self.i * 20, np.uint8))

    def close(self):
        pass


def test_out_of_order_frame_is_dropped_not_written(tmp_path):
    from edge.hardware.wheel_none import NoWheel

    clock = ManualClock()
    with PassWriter(tmp_path / "x.pass", {"metres_per_tick": 0.1}, durable=False) as w:
        w.add_wheel(0.5, 0)
        status = record(Backwards(clock), NoWheel(), w, clock)
    assert status.frames == 5 and status.out_of_order == 1
    p = open_pass(tmp_path / "x.pass")
    assert list(p.times()) == [1.0, 1.1, 1.2, 1.3, 1.4]
    assert [k for _, k, _ in p.events()] == ["frame_out_of_order"]
