"""The kernel rotary-encoder wheel: input_event records read from a node (here a FIFO)."""

from __future__ import annotations

import os

import pytest

from edge.errors import HardwareError
from edge.hardware.clock import ManualClock
from edge.hardware.wheel_evdev import EV_ABS, EV_REL, EV_SYN, EvdevWheel, pack_event

pytestmark = pytest.mark.device


@pytest.fixture
def node(tmp_path):
    path = tmp_path / "event0"
    os.mkfifo(path)
    return path


def test_relative_events_counted_with_direction_and_times(node):
    clock = ManualClock(start=50.0, wall_offset=1.7e9)
    wheel = EvdevWheel(str(node), clock=clock)
    wheel.start()
    assert wheel.timestamps == "realtime"  # a FIFO refuses EVIOCSCLOCKID; mapped by the offset
    fd = os.open(node, os.O_WRONLY)
    steps = [+1] * 6 + [-1] * 2 + [+1] * 3
    data = b""
    for k, v in enumerate(steps):
        t = 1.7e9 + 50.0 + 0.01 * (k + 1)
        data += pack_event(t, EV_REL, 0, v) + pack_event(t, EV_SYN, 0, 0)
    data += pack_event(1.7e9 + 51, EV_REL, 1, 5)  # another axis: ignored
    os.write(fd, data[:100])  # a read may end mid-record
    first = wheel.poll()
    os.write(fd, data[100:])
    edges = first + wheel.poll()
    os.close(fd)
    wheel.stop()
    expect, total = [], 0
    for v in steps:
        total += v
        expect.append(total)
    assert [e.ticks for e in edges] == expect
    assert [e.t_mono for e in edges] == pytest.approx([50.0 + 0.01 * (k + 1) for k in range(len(steps))], abs=2e-6)
    assert wheel.ticks == 7


def test_absolute_axis_deltas(node):
    wheel = EvdevWheel(str(node), clock=ManualClock())
    wheel.start()
    fd = os.open(node, os.O_WRONLY)
    os.write(fd, b"".join(pack_event(1.7e9 + 1000 + k, EV_ABS, 0, v) for k, v in enumerate([10, 11, 12, 11, 15])))
    edges = wheel.poll()
    os.close(fd)
    wheel.stop()
    assert [e.ticks for e in edges] == [1, 2, 1, 5]


def test_missing_node_is_clear(tmp_path):
    with pytest.raises(HardwareError, match="edge-wheel.*rotary-encoder overlay"):
        EvdevWheel(str(tmp_path / "edge-wheel")).start()


def test_vanished_node_is_reopened_and_count_continues(node, monkeypatch):
    import errno

    clock = ManualClock(start=50.0, wall_offset=1.7e9)
    wheel = EvdevWheel(str(node), clock=clock, reconnect_s=0.5)
    wheel.start()
    fd = os.open(node, os.O_WRONLY)
    os.write(fd, pack_event(1.7e9 + 50.01, EV_REL, 0, 1) + pack_event(1.7e9 + 50.02, EV_REL, 0, 1)[:10])
    real_read = os.read
    calls = {"n": 0}

    def flaky_read(f, n):
        calls["n"] += 1
        if calls["n"] == 2:  # after the first chunk the device is gone
            raise OSError(errno.ENODEV, "No such device")
        return real_read(f, n)

    monkeypatch.setattr(os, "read", flaky_read)
    assert [e.ticks for e in wheel.poll()] == [1]
    assert wheel.disconnects == 1
    assert wheel.poll() == []  # too soon to reopen
    clock.advance(0.6)
    monkeypatch.setattr(os, "read", real_read)
    assert wheel.poll() == []  # reopened: the node is back
    os.write(fd, pack_event(1.7e9 + 50.7, EV_REL, 0, 1))
    edges = wheel.poll()
    os.close(fd)
    wheel.stop()
    assert [e.ticks for e in edges] == [2]
