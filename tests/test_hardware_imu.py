"""IMU drivers over a mock I2C bus: FIFO draining, units, overflow, wrong chips, and into a pass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edge.capture.loop import record
from edge.errors import HardwareError
from edge.hardware.camera_mock import MockCamera
from edge.hardware.clock import ManualClock
from edge.hardware.imu import Lsm6ds3, Mpu6050, open_imu
from edge.hardware.imu_mock import G, MockI2CBus, MockLsm6ds3, MockMpu6050
from edge.hardware.wheel_none import NoWheel
from edge.passes import PassWriter, open_pass

pytestmark = pytest.mark.device


def swing(t):
    """Turning about Z at 0.5 rad/s with a sideways acceleration."""
    return (0.3 * math.sin(t), 0.0, G), (0.0, 0.0, 0.5)


def test_mpu6050_drains_fifo_at_its_rate_in_si_units():
    clock = ManualClock(start=0.0)
    imu = Mpu6050(MockI2CBus({0x68: MockMpu6050(clock, swing)}), rate_hz=100, clock=clock)
    imu.start()
    samples = []
    for _ in range(30):  # polled at the camera's 30 Hz for 1 s
        clock.advance(1 / 30)
        samples += imu.poll()
    assert len(samples) == pytest.approx(100, abs=1)
    t = np.array([s.t_mono for s in samples])
    assert np.all(np.diff(t) > 0)
    assert np.median(np.diff(t)) == pytest.approx(0.01, abs=1e-6)
    a = np.array([s.accel for s in samples])
    g = np.array([s.gyro for s in samples])
    assert a[:, 2] == pytest.approx(G, abs=2 * G / 16384)
    assert g[:, 2] == pytest.approx(0.5, abs=math.pi / 180 / 131)
    assert np.max(np.abs(a[:, 0] - 0.3 * np.sin(t))) < 0.02  # times line up with the motion


def test_mpu6050_overflow_is_counted_and_recovers():
    clock = ManualClock(start=0.0)
    imu = Mpu6050(MockI2CBus({0x68: MockMpu6050(clock)}), rate_hz=200, clock=clock)
    imu.start()
    clock.advance(2.0)  # 400 samples into a FIFO of 85
    assert imu.poll() == [] and imu.overflows == 1
    clock.advance(0.1)
    assert len(imu.poll()) == pytest.approx(20, abs=1)


def test_lsm6ds3_reads_latest_sample():
    clock = ManualClock(start=0.0)
    imu = Lsm6ds3(MockI2CBus({0x6A: MockLsm6ds3(clock, swing)}), clock=clock)
    imu.start()
    clock.advance(0.02)
    (s,) = imu.poll()
    assert s.accel[2] == pytest.approx(G, abs=0.01) and s.gyro[2] == pytest.approx(0.5, abs=0.01)
    assert imu.poll() == []  # no new sample yet


def test_wrong_chip_and_absent_chip_are_clear():
    clock = ManualClock()
    with pytest.raises(HardwareError, match="WHO_AM_I=0x00.*MPU-6050"):
        Mpu6050(MockI2CBus({0x68: MockLsm6ds3(clock)}), clock=clock).start()
    with pytest.raises(HardwareError, match="0x68"):
        Mpu6050(MockI2CBus({}), clock=clock).start()


def test_imu_samples_recorded_alongside_frames(tmp_path):
    clock = ManualClock(start=10.0)
    imu = open_imu("mpu6050", rate_hz=100, clock=clock, mock=True)
    cam = MockCamera(30, 30.0, 64, 48, clock=clock)
    with PassWriter(tmp_path / "i.pass", {"metres_per_tick": 0.1}, durable=False) as w, cam, imu:
        w.add_wheel(10.0, 0)
        status = record(cam, NoWheel(), w, clock, imu=imu)
    p = open_pass(tmp_path / "i.pass")
    t, accel, gyro = p.imu()
    assert status.imu_samples == len(t) == pytest.approx(100, abs=2)
    assert accel[:, 2] == pytest.approx(G, abs=0.01)
    assert t[0] >= 10.0 and t[-1] <= p.times()[-1] + 1e-9
