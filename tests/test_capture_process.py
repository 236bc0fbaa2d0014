"""``edge record`` as a process: SIGINT and SIGTERM end the pass cleanly; status and speed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from edge.capture.status import Speedometer, clock_hms, status_line
from edge.passes import open_pass


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_finishes_the_pass(tmp_path, sig):
    cfg = tmp_path / "r.toml"
    cfg.write_text(f'[output]\ndir = "{tmp_path}/p"\ndurable = false\n[camera]\nbackend = "mock"\n'
                   'width = 64\nheight = 48\n[wheel]\nbackend = "gpio"\npin_factory = "mock"\n'
                   'metres_per_tick = 0.1\n[checks]\nntp = "off"\n')
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    proc = subprocess.Popen([sys.executable, "-m", "edge", "record", "-c", str(cfg)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not list((tmp_path / "p").glob("*.pass/frames.mjpeg")):
        time.sleep(0.05)  # waiting for the recording to start, not timing it
    time.sleep(0.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    (path,) = out.split()
    p = open_pass(path)
    assert p.complete and len(p) >= 5
    assert p.meta["ended_by"] == f"signal {sig.name}"
    assert "Traceback" not in err


@pytest.mark.device  # the signal test above wants real-time frames, too slow under emulation
def test_speedometer_and_status_line():
    s = Speedometer(window_s=2.0)
    for k in range(30):
        s.add(10.0 + 0.1 * k, k)  # 10 ticks/s
    assert s.speed(12.9, 0.1) == pytest.approx(1.0, rel=0.1)
    assert s.speed(20.0, 0.1) == 0.0  # standing still
    line = status_line(elapsed=83.2, frames=2490, fps=29.94, drops=3, distance_m=12.4, speed=1.32,
                       ntp="NTP ok +-12 ms", free_bytes=20_100_000_000, warnings=["wheel_idle"])
    assert line == ("rec 00:01:23  frames 2490  29.9 fps  drops 3  12.40 m  1.32 m/s  NTP ok +-12 ms  "
                    "disk 20.1 GB  [wheel_idle]")
    assert clock_hms(3725) == "01:02:05"
