"""``edge record`` end to end on the synthetic world, mock pins and mock cameras."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from edge.capture.config import from_dict
from edge.capture.devices import Devices
from edge.capture.recorder import Recorder
from edge.cli import main
from edge.hardware.camera_mock import MockCamera
from edge.hardware.clock import ManualClock
from edge.hardware.gpio_mock import ClockedMockFactory
from edge.hardware.wheel_gpio import GpioWheel
from edge.passes import open_pass
from edge.synth import true_positions
from edge.synth.devices import synthetic_devices
from edge.synth.wheel import METRES_PER_TICK

pytestmark = pytest.mark.device


def synthetic_cfg(tmp_path, **extra):
    data = {
        "output": {"dir": str(tmp_path / "passes"), "route": "C1", "durable": False},
        "camera": {"backend": "synthetic"},
        "wheel": {"backend": "gpio", "pin_factory": "mock"},
        "checks": {"fps": "off"},
        "synthetic": {"length_m": 6.0, "seed": 3},
    }
    for k, v in extra.items():
        data.setdefault(k, {}).update(v)
    return from_dict(data)


def synthetic_recorder(cfg, tmp_path):
    """A recorder of the synthetic world, its devices built by edge.synth as edge record builds them."""
    return Recorder(cfg, devices=synthetic_devices(cfg), out=open(tmp_path / "log", "w"))


def test_synthetic_world_through_mock_pins_matches_truth(tmp_path):
    rec = synthetic_recorder(synthetic_cfg(tmp_path), tmp_path)
    (path,) = rec.run()
    p = open_pass(path)
    truth = true_positions(path)
    assert p.complete and len(p) == len(truth) > 10
    gt = p.positions()
    # wheel specification: 0.1 m per tick, so within one tick of the simulated truth
    assert np.abs(gt - truth).max() <= METRES_PER_TICK + 1e-9
    t, ticks = p.wheel()
    assert ticks[0] == 0 and np.all(np.diff(ticks) == 1)  # every edge, once, forward
    assert ticks[-1] == pytest.approx(p.meta["synthetic"]["length_m"] / METRES_PER_TICK, abs=1)
    assert p.meta["wheel_counters"]["errors"] == 0
    assert p.meta["ended_by"] == "end_of_stream"
    assert np.all(np.diff(p.times()) > 0)


def test_ground_truth_within_wheel_specification_with_scale_error(tmp_path):
    # a wheel 4 % large: ground truth is off by at most 5 % of the distance plus one tick
    rec = synthetic_recorder(synthetic_cfg(tmp_path, synthetic={"wheel_scale_error": 0.04}), tmp_path)
    (path,) = rec.run()
    p = open_pass(path)
    truth = true_positions(path)
    err = np.abs(p.positions() - truth)
    assert np.all(err <= 0.05 * truth + METRES_PER_TICK + 1e-9)
    assert err.max() > 0.02 * truth.max()  # the error is really there


def test_bouncing_contacts_do_not_change_ground_truth(tmp_path):
    rec = synthetic_recorder(synthetic_cfg(tmp_path), tmp_path)
    rec.devices.simulation.bounce, rec.devices.simulation.bounce_every = 3, 2  # chatter on every 2nd edge
    (path,) = rec.run()
    p = open_pass(path)
    truth = true_positions(path)
    assert np.abs(p.positions() - truth).max() <= METRES_PER_TICK + 1e-9
    c = p.meta["wheel_counters"]
    assert c["bounces"] > 10 and c["errors"] == 0
    assert np.all(np.diff(p.wheel()[1]) == 1)


def test_cli_record_synthetic(tmp_path, capsys):
    cfg = tmp_path / "record.toml"
    cfg.write_text(f"""
[output]
dir = "{tmp_path / 'passes'}"
route = "C2"
durable = false
[camera]
backend = "synthetic"
[wheel]
backend = "gpio"
pin_factory = "mock"
[synthetic]
length_m = 4.0
""")
    assert main(["record", "-c", str(cfg)]) == 0
    out = capsys.readouterr()
    (line,) = out.out.split()
    assert line.endswith(".pass") and "C2_" in line
    assert "wrote" in out.err and "frames" in out.err
    assert open_pass(line).complete


def test_unknown_key_names_it(tmp_path, capsys):
    cfg = tmp_path / "record.toml"
    cfg.write_text('[camera]\nbackend = "mock"\nframerate = 30\n')
    assert main(["record", "-c", str(cfg)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge: error: ") and "'framerate'" in err and "[camera]" in err and "fps" in err


def _mock_devices(frames=90, fps=30.0, clock=None, imu=False):
    from edge.hardware.imu import open_imu

    clock = clock or ManualClock(start=500.0)
    factory = ClockedMockFactory(clock)
    wheel = GpioWheel(17, 18, pin_factory=factory, clock=clock, pull="down", glitch_s=0.0)
    sensor = open_imu("mpu6050", rate_hz=100, clock=clock, mock=True) if imu else None
    return Devices(clock, MockCamera(frames, fps, 64, 48, clock=clock), wheel, sensor, 0.05), factory


def test_button_starts_and_stops_passes_and_led_shows_state(tmp_path):
    devices, factory = _mock_devices(frames=None)
    clock = devices.clock
    cfg = from_dict({"output": {"dir": str(tmp_path / "p"), "durable": False},
                     "camera": {"backend": "mock"}, "wheel": {"metres_per_tick": 0.05},
                     "control": {"button_pin": 27, "led_pin": 22}})
    rec = Recorder(cfg, devices=devices, pin_factory=factory, out=open(tmp_path / "log", "w"))
    button, led = factory.pin(27), factory.pin(22)
    seen = {}

    def press(t, name):
        def go():
            button.drive_low()
            button.drive_high()
            seen[name] = led.state
        clock.call_at(t, go)

    t0 = clock.monotonic()
    press(t0 + 1.0, "start1")   # led was blinking (ready)
    press(t0 + 3.0, "stop1")    # led on (recording)
    press(t0 + 4.0, "start2")
    press(t0 + 5.0, "stop2")
    clock.call_at(t0 + 6.0, lambda: rec_control_exit(rec))
    passes = rec.run()
    assert len(passes) == 2
    assert seen["stop1"] is True
    assert [len(open_pass(p)) for p in passes] == [pytest.approx(60, abs=2), pytest.approx(30, abs=2)]
    assert all(open_pass(p).meta["ended_by"] == "button" for p in passes)


def rec_control_exit(rec):
    import os
    import signal

    os.kill(os.getpid(), signal.SIGTERM)  # handled by the recorder: finish cleanly


def test_sigterm_finishes_pass_cleanly(tmp_path):
    devices, factory = _mock_devices(frames=None, imu=True)
    cfg = from_dict({"output": {"dir": str(tmp_path / "p"), "durable": False}, "camera": {"backend": "mock"}})
    rec = Recorder(cfg, devices=devices, out=open(tmp_path / "log", "w"))
    devices.clock.call_at(devices.clock.monotonic() + 2.0, lambda: rec_control_exit(rec))
    (path,) = rec.run()
    p = open_pass(path)
    assert p.complete and p.meta["ended_by"] == "signal SIGTERM"
    assert len(p) == pytest.approx(60, abs=2)
    t_imu, accel, _ = p.imu()  # the IMU recorded alongside the frames, 100 Hz for 2 s
    assert len(t_imu) == pytest.approx(200, abs=4) and accel[:, 2].mean() == pytest.approx(9.81, abs=0.01)


def test_sd_notify_ready_status_watchdog(tmp_path):
    sock_path = str(tmp_path / "notify")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(sock_path)
    server.settimeout(5)
    devices, _ = _mock_devices(frames=60)
    cfg = from_dict({"output": {"dir": str(tmp_path / "p"), "durable": False}, "camera": {"backend": "mock"}})
    env = {"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "1000000"}
    Recorder(cfg, devices=devices, environ=env, out=open(tmp_path / "log", "w")).run()
    server.setblocking(False)
    messages = []
    while True:
        try:
            messages.append(server.recv(4096).decode())
        except BlockingIOError:
            break
    server.close()
    assert messages[0].startswith("READY=1")
    feeds = [m for m in messages if m == "WATCHDOG=1"]
    assert len(feeds) in (4, 5)  # 2 s of frames, fed every half period
    assert any(m.startswith("STATUS=rec ") for m in messages)
    assert messages[-1] == "STOPPING=1"


def test_refuses_when_clock_unsynchronised(tmp_path):
    from edge.errors import HardwareError
    from edge.hardware.ntp import NtpState

    devices, _ = _mock_devices()
    devices.clock.ntp_state = NtpState(False, "TIME_ERROR", 16.0, 16.0, "manual")
    cfg = from_dict({"output": {"dir": str(tmp_path / "p")}, "checks": {"ntp": "refuse"}})
    with pytest.raises(HardwareError, match="not NTP-synchronised"):
        Recorder(cfg, devices=devices, out=open(tmp_path / "log", "w")).run()
    assert not list((tmp_path / "p").glob("*.pass"))


def test_low_disk_during_recording_stops_cleanly(tmp_path):
    from edge.errors import HardwareError

    devices, _ = _mock_devices(frames=None)
    cfg = from_dict({"output": {"dir": str(tmp_path / "p"), "durable": False}, "checks": {"disk_min_mb": 100}})
    free = {"bytes": 10**9}
    rec = Recorder(cfg, devices=devices, out=open(tmp_path / "log", "w"), disk_free=lambda p: free["bytes"])
    clock = devices.clock
    clock.call_at(clock.monotonic() + 1.5, lambda: free.update(bytes=10**6))
    with pytest.raises(HardwareError, match="MB free"):
        rec.run()
    (path,) = rec.passes
    p = open_pass(path)
    assert p.complete and p.meta["ended_by"] == "check"
    assert any(kind == "warning" and "MB free" in detail for _, kind, detail in p.events())
