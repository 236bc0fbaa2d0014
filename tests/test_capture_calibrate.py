"""``edge wheel calibrate``: metres per tick from a walked distance, read back by edge record."""

from __future__ import annotations

import pytest

from edge.capture.calibrate import calibrate, write
from edge.capture.config import from_dict
from edge.capture.recorder import read_calibration
from edge.cli import main
from edge.errors import HardwareError
from edge.hardware.clock import ManualClock
from edge.hardware.gpio_mock import ClockedMockFactory, QuadratureDriver
from edge.hardware.wheel_gpio import GpioWheel

pytestmark = pytest.mark.device

FORWARD = (0b01, 0b11, 0b10, 0b00)


def test_calibrate_counts_the_walk_and_round_trips(tmp_path):
    clock = ManualClock()
    factory = ClockedMockFactory(clock)
    wheel = GpioWheel(5, 6, pin_factory=factory, clock=clock, pull="down")
    n = 813  # edges over the walk
    times = [clock.monotonic() + 0.5 + 0.01 * k for k in range(n)]
    driver = QuadratureDriver(clock, factory.pin(5), factory.pin(6), times, [FORWARD[k % 4] for k in range(n)])

    def walk():
        driver.start()
        clock.advance(10.0)

    cal = calibrate(wheel, 10.0, walk, backend="gpio")
    assert cal.ticks == n and cal.metres_per_tick == pytest.approx(10.0 / 813)
    path = write(cal, tmp_path / "cal" / "wheel.toml")
    assert read_calibration(path) == pytest.approx(10.0 / 813)
    cfg = from_dict({"wheel": {"calibration": str(path)}})
    assert cfg.calibration_path() == path


def test_no_ticks_is_a_clear_error():
    clock = ManualClock()
    wheel = GpioWheel(5, 6, pin_factory=ClockedMockFactory(clock), clock=clock)
    with pytest.raises(HardwareError, match="no ticks over the 10 m walk"):
        calibrate(wheel, 10, lambda: clock.advance(5))


def test_cli_calibrate_without_motion_fails_cleanly(tmp_path, capsys):
    cfg = tmp_path / "r.toml"
    cfg.write_text('[wheel]\nbackend = "gpio"\npin_factory = "mock"\n')
    assert main(["wheel", "calibrate", "--distance", "10", "-c", str(cfg), "--seconds", "0.01",
                 "--store", str(tmp_path / "w.toml")]) == 1
    err = capsys.readouterr().err
    assert "edge: error: the wheel counted no ticks" in err
    assert not (tmp_path / "w.toml").exists()


def test_cli_rejects_bad_distance(tmp_path, capsys):
    cfg = tmp_path / "r.toml"
    cfg.write_text('[wheel]\nbackend = "gpio"\npin_factory = "mock"\n')
    assert main(["wheel", "calibrate", "--distance", "-3", "-c", str(cfg), "--seconds", "0"]) == 1
    assert "--distance -3" in capsys.readouterr().err


def test_uncalibrated_recording_is_refused(tmp_path, capsys):
    cfg = tmp_path / "r.toml"
    cfg.write_text(f'[output]\ndir = "{tmp_path}/p"\n[camera]\nbackend = "mock"\n[wheel]\npin_factory = "mock"\n')
    assert main(["record", "-c", str(cfg)]) == 1
    assert "not calibrated" in capsys.readouterr().err
