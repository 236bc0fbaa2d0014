"""The serial wheel bridge: framing, CRC, gaps, offsets, over a real pseudo-terminal."""

from __future__ import annotations

import os
import random
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.errors import HardwareError
from edge.hardware.clock import ManualClock
from edge.hardware.serial_proto import (
    EDGE,
    HEARTBEAT,
    HELLO,
    FrameDecoder,
    Message,
    cobs_decode,
    cobs_encode,
    crc16,
    encode,
)
from edge.hardware.wheel_serial import BridgeTracker, OffsetEstimator, SerialWheel


def test_crc16_check_value():
    assert crc16(b"123456789") == 0x29B1


@given(st.binary(max_size=700))
def test_cobs_round_trip_has_no_zero(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


def _edges(n, seed=0, start_seq=1):
    rng = random.Random(seed)
    t, ticks, out = 5_000_000, 0, []
    for k in range(n):
        t += rng.randint(200, 40_000)
        ticks += rng.choice([1, 1, 1, -1])
        out.append(Message(EDGE, start_seq + k, t, ticks))
    return out


messages = st.lists(
    st.builds(
        Message,
        kind=st.sampled_from([EDGE, HEARTBEAT]),
        seq=st.integers(0, 2**32 - 1),
        t_us=st.integers(0, 2**64 - 1),
        ticks=st.integers(-(2**31), 2**31 - 1),
    ),
    min_size=1,
    max_size=30,
)
corruption = st.sampled_from(["none", "none", "flip", "drop", "garbage"])


@settings(max_examples=150, deadline=None)
@given(messages, st.lists(corruption, min_size=30, max_size=30), st.randoms(use_true_random=False))
def test_parser_recovers_every_intact_message(msgs, faults, rng):
    stream, intact = bytearray(), []
    for msg, fault in zip(msgs, faults, strict=False):
        frame = bytearray(encode(msg))
        if fault == "none":
            intact.append(msg)
        elif fault == "flip":  # one bit of the frame body, delimiters kept
            i = rng.randrange(1, len(frame) - 1)
            frame[i] ^= 1 << rng.randrange(8)
            if frame[i] == 0:  # the flip made a delimiter: the frame splits, never decodes
                pass
        elif fault == "drop":
            del frame[rng.randrange(1, len(frame) - 1)]
        elif fault == "garbage":  # noise between frames, zeros included
            stream += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
            intact.append(msg)
        stream += frame
    dec, out, i = FrameDecoder(), [], 0
    while i < len(stream):  # arbitrary chunking, as serial reads deliver
        n = rng.randrange(1, 50)
        out += dec.feed(bytes(stream[i : i + n]))
        i += n
    assert out == intact


def test_checksum_byte_equal_to_the_delimiter():
    # find messages whose CRC contains a 0x00 byte: COBS must hide it
    found = []
    for seq in range(5000):
        m = Message(EDGE, seq, 123_456, seq)
        payload = encode(m)
        body = cobs_decode(payload[1:-1])
        if 0 in body[-2:]:
            found.append(m)
        if len(found) == 3:
            break
    assert found, "no CRC with a zero byte in 5000 messages"
    stream = b"".join(encode(m) for m in found)
    assert stream.count(0) == 2 * len(found)
    assert FrameDecoder().feed(stream) == found
    # a flip of the zero-CRC frame's bytes: that frame is lost, its neighbours are not
    bad = bytearray(encode(found[0]))
    bad[-2] ^= 0x01
    assert FrameDecoder().feed(bytes(bad) + encode(found[1])) == [found[1]]


def test_oversize_run_is_skipped_to_next_delimiter():
    dec = FrameDecoder(max_frame=64)
    m = Message(EDGE, 1, 10, 1)
    assert dec.feed(b"\x01" * 500 + encode(m)) == [m]
    assert dec.oversize == 1


def test_offset_is_running_minimum_of_receive_minus_device():
    est = OffsetEstimator(window_s=10.0)
    rng = random.Random(1)
    true_offset = 123.25
    delays = []
    for k in range(200):
        t_dev = k * 0.05
        d = 0.001 + rng.expovariate(1 / 0.004)
        delays.append(d)
        est.add(t_dev + true_offset + d, t_dev)
    # window of 10 s holds the last 200 samples (t_dev 0..9.95 s)
    assert est.offset == pytest.approx(true_offset + min(delays))
    # older minima leave the window
    est.add(1000.0 + true_offset + 0.02, 1000.0)
    assert est.offset == pytest.approx(true_offset + 0.02)


def test_tracker_gaps_duplicates_reboot():
    tr = BridgeTracker()
    hello = Message(HELLO, 0, 1_000, 0, boot_id=7, version=1)
    tr.on_message(hello, 50.0)
    edges = _edges(10)
    for m in edges[:3] + edges[5:7] + edges[6:7] + edges[9:]:  # lose 3,4 and 7,8; repeat 6
        tr.on_message(m, 50.0 + m.t_us / 1e6)
    assert (tr.gaps, tr.duplicates) == (4, 1)
    assert tr.ticks == edges[-1].ticks
    out = tr.drain()
    assert [e.ticks for e in out] == [m.ticks for m in edges[:3] + edges[5:7] + edges[9:]]
    # the device restarts: ticks continue from where they were
    before = tr.ticks
    tr.on_message(Message(HELLO, 0, 500, 0, boot_id=8, version=1), 100.0)
    tr.on_message(Message(EDGE, 1, 900, 1), 100.0004)
    assert tr.reboots == 1 and tr.gaps == 4
    assert tr.drain()[-1].ticks == before + 1


# --- over a pseudo-terminal -------------------------------------------------


class Pty:
    """A pseudo-terminal pair whose slave is reachable under a stable symlink (as udev gives)."""

    def __init__(self, link):
        self.link = link
        self.open()

    def open(self):
        self.master, slave = os.openpty()
        self.slave_name = os.ttyname(slave)
        os.close(slave)
        if os.path.lexists(self.link):
            os.unlink(self.link)
        os.symlink(self.slave_name, self.link)

    def write(self, data: bytes):
        os.write(self.master, data)

    def close(self):
        os.close(self.master)


def pump_until(wheel, n_bytes, timeout=5.0):
    got, deadline = 0, time.monotonic() + timeout
    while got < n_bytes and time.monotonic() < deadline:
        got += wheel.pump(timeout=0.05)
    return got


@pytest.fixture
def link(tmp_path):
    pty = Pty(str(tmp_path / "edge-wheel"))
    clock = ManualClock(start=200.0)
    wheel = SerialWheel(pty.link, clock=clock, threaded=False, reconnect_s=0.5)
    wheel.start()
    yield pty, wheel, clock
    wheel.stop()
    try:
        pty.close()
    except OSError:
        pass


def test_pty_garbage_gaps_flips_duplicates(link):
    pty, wheel, clock = link
    edges = _edges(60, seed=3)
    stream = bytearray(b"\xff\x13boot noise\x00\x00\x07" + encode(Message(HELLO, 0, 4_000_000, 0, 9, 1)))
    lost = {5, 6, 17, 30, 44}  # dropped on the line
    flipped = {11, 25}  # bit flips: lost too, as they fail the CRC
    for k, m in enumerate(edges):
        if k in lost:
            continue
        f = bytearray(encode(m))
        if k in flipped:
            f[len(f) // 2] ^= 0x10
        stream += f
        if k == 20:
            stream += encode(m)  # sent twice
        if k == 40:
            stream += bytes(range(1, 40))  # noise: the next frame's leading 0x00 isolates it
    pty.write(bytes(stream))
    assert pump_until(wheel, len(stream)) == len(stream)
    got = wheel.poll()
    delivered = [m for k, m in enumerate(edges) if k not in lost | flipped]
    # an edge is a change of the cumulative count: lost messages can hide a back-and-forth
    want = [m.ticks for k, m in enumerate(delivered) if k == 0 or m.ticks != delivered[k - 1].ticks]
    assert [e.ticks for e in got] == want
    c = wheel.counters()
    assert c["gaps"] == len(lost | flipped)
    assert c["duplicates"] == 1
    assert c["crc_errors"] + c["malformed"] >= len(flipped) + 1
    assert wheel.ticks == edges[-1].ticks
    times = [e.t_mono for e in got]
    assert times == sorted(times)


def test_pty_reconnect_mid_message(link):
    pty, wheel, clock = link
    edges = _edges(30, seed=4)
    first = b"".join(encode(m) for m in edges[:10])
    half = encode(edges[10])[:9]
    pty.write(first + half)
    assert pump_until(wheel, len(first + half)) == len(first + half)
    pty.close()  # the cable is pulled mid-message
    for _ in range(3):
        wheel.pump(timeout=0.05)
    assert not wheel.connected and wheel.disconnects == 1
    pty.open()  # replugged: udev points the same name at the new device
    clock.advance(0.6)
    rest = encode(edges[10])[9:] + b"".join(encode(m) for m in edges[14:])
    wheel.pump(timeout=0.05)  # reopens
    assert wheel.connected
    pty.write(rest)
    pump_until(wheel, len(rest))
    got = wheel.poll()
    want = edges[:10] + edges[14:]
    want = [m.ticks for k, m in enumerate(want) if k == 0 or m.ticks != want[k - 1].ticks]
    assert [e.ticks for e in got] == want
    assert wheel.counters()["gaps"] == 4  # 10 (split by the reconnect) and 11..13


def test_pty_edges_mapped_to_host_clock(link):
    pty, wheel, clock = link
    # device clock starts at 4 s; the host is at 200 s: offset 196 s, plus a 2 ms USB delay
    for m in [Message(HELLO, 0, 4_000_000, 0, 1, 1)] + [
        Message(EDGE, k, 4_000_000 + 10_000 * k, k) for k in range(1, 6)
    ]:
        clock.set(m.t_us / 1e6 + 196.0 + 0.002)
        data = encode(m)
        pty.write(data)
        pump_until(wheel, len(data))
    got = wheel.poll()
    assert [e.t_mono for e in got] == pytest.approx([200.002 + 0.01 * k for k in range(1, 6)])
    assert wheel.counters()["offset_s"] == pytest.approx(196.002)


def test_threaded_reader_delivers(tmp_path):
    pty = Pty(str(tmp_path / "w"))
    wheel = SerialWheel(pty.link, threaded=True)
    with wheel:
        edges = _edges(20, seed=5)
        pty.write(b"".join(encode(m) for m in edges))
        got, deadline = [], time.monotonic() + 5
        while len(got) < 20 and time.monotonic() < deadline:
            got += wheel.poll()
            time.sleep(0.01)  # waiting for I/O, not timing
    pty.close()
    assert [e.ticks for e in got] == [m.ticks for m in edges]


def test_missing_port_is_a_clear_error(tmp_path):
    with pytest.raises(HardwareError, match="edge-nothing"):
        SerialWheel(str(tmp_path / "edge-nothing")).start()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([1, 1, 1, -1, 0]), min_size=1, max_size=80),
       st.lists(st.sampled_from(["ok", "ok", "ok", "lost", "twice"]), min_size=80, max_size=80))
def test_tracker_counts_gaps_exactly_and_never_twice(deltas, fates):
    """Whatever is lost or repeated, gaps = missing sequence numbers and ticks = the device's."""
    tr = BridgeTracker()
    tr.on_message(Message(HELLO, 0, 0, 0, 1, 1), 10.0)
    ticks, sent = 0, []
    for k, d in enumerate(deltas, start=1):
        ticks += d
        kind = EDGE if d else HEARTBEAT
        sent.append(Message(kind, k, 1000 * k, ticks))
    fates = list(fates[: len(sent)])
    fates[-1] = "ok"  # the last message arrives (otherwise nothing can know it was sent)
    delivered = []
    for m, fate in zip(sent, fates, strict=True):
        if fate == "lost":
            continue
        delivered.append(m)
        tr.on_message(m, 10.0 + m.t_us / 1e6)
        if fate == "twice":
            tr.on_message(m, 10.0 + m.t_us / 1e6)
    assert tr.gaps == fates.count("lost")
    assert tr.duplicates == fates.count("twice")
    assert tr.ticks == sent[-1].ticks
    out = [e.ticks for e in tr.drain()]
    changes = [m.ticks for i, m in enumerate(delivered)
               if m.ticks != (delivered[i - 1].ticks if i else 0)]
    assert out == changes


def test_port_in_use_is_a_clear_error(link):
    pty, wheel, clock = link
    with pytest.raises(HardwareError, match="could not be opened"):
        SerialWheel(pty.link, threaded=False).start()
