"""The wheel bridge's wire protocol: COBS frames with CRC-16, sequence-numbered.

A microcontroller (``firmware/pico``) counts encoder edges and sends one
message per edge, a heartbeat every 100 ms, and a hello after boot.  Each
message is::

    payload = kind (u8) | seq (u32) | t_us (u64) | ticks (i32) | extra   (little-endian)
    frame   = 0x00 | COBS(payload | CRC-16/CCITT-FALSE(payload), big-endian) | 0x00

- ``kind``: ``EDGE`` (1, ``t_us`` is the edge time, ``ticks`` the cumulative
  signed count after it), ``HEARTBEAT`` (2, ``t_us`` now, ``ticks`` current),
  ``HELLO`` (3, after boot; ``extra`` = boot id u32 | protocol version u16).
- ``seq`` counts every message from 0 at boot; a jump means lost messages.
- ``t_us``: the device's microsecond clock since boot.
- COBS (Cheshire and Baker, IEEE/ACM ToN 1999) removes every 0x00 from the
  frame, so 0x00 delimits frames and a receiver resynchronises at the next
  0x00 after any corruption, including a CRC byte that happened to be 0x00
  before encoding.  The leading 0x00 keeps line noise before a frame (a
  device booting, a cable plugged in) from spoiling it.
- CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection; the
  check value of ``b"123456789"`` is 0x29B1.

``firmware/pico/edgeproto.py`` mirrors the encoder in MicroPython; the tests
check both produce the same bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

EDGE, HEARTBEAT, HELLO = 1, 2, 3
KINDS = {EDGE: "edge", HEARTBEAT: "heartbeat", HELLO: "hello"}
PROTOCOL_VERSION = 1
_HEAD = struct.Struct("<BIQi")
_HELLO_EXTRA = struct.Struct("<IH")
#: Longest encoded frame accepted (payload 23 bytes + CRC + COBS overhead, with room).
MAX_FRAME = 64


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data``."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` with no 0x00 bytes (delimiter not added)."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises ``ValueError`` on malformed input."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ValueError("COBS block code 0 inside a frame")
        end = i + code
        if end > n:
            raise ValueError("COBS block runs past the end of the frame")
        out += data[i + 1 : end]
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


@dataclass(frozen=True)
class Message:
    """One decoded bridge message (see the module docstring for the fields)."""

    kind: int
    seq: int
    t_us: int
    ticks: int
    boot_id: int | None = None
    version: int | None = None

    @property
    def name(self) -> str:
        return KINDS.get(self.kind, str(self.kind))


def encode(msg: Message) -> bytes:
    """The frame of ``msg``, both delimiters included."""
    payload = _HEAD.pack(msg.kind, msg.seq & 0xFFFFFFFF, msg.t_us, msg.ticks)
    if msg.kind == HELLO:
        payload += _HELLO_EXTRA.pack(msg.boot_id or 0, msg.version or PROTOCOL_VERSION)
    body = payload + struct.pack(">H", crc16(payload))
    return b"\x00" + cobs_encode(body) + b"\x00"


def parse_payload(payload: bytes) -> Message:
    """A :class:`Message` from a CRC-checked payload; ``ValueError`` if its layout is wrong."""
    if len(payload) < _HEAD.size:
        raise ValueError(f"payload of {len(payload)} bytes is shorter than {_HEAD.size}")
    kind, seq, t_us, ticks = _HEAD.unpack_from(payload)
    rest = payload[_HEAD.size :]
    if kind in (EDGE, HEARTBEAT) and not rest:
        return Message(kind, seq, t_us, ticks)
    if kind == HELLO and len(rest) == _HELLO_EXTRA.size:
        boot_id, version = _HELLO_EXTRA.unpack(rest)
        return Message(kind, seq, t_us, ticks, boot_id, version)
    raise ValueError(f"message kind {kind} with {len(rest)} extra bytes is not in protocol 1")


class FrameDecoder:
    """Streaming decoder: feed bytes as they arrive, get intact messages back.

    Corrupt frames (bad COBS, bad CRC, wrong layout, too long) are dropped and
    counted; decoding resumes after the next 0x00.

    Counters: ``frames`` (intact), ``crc_errors``, ``malformed``, ``oversize``,
    ``discarded`` (bytes thrown away).
    """

    def __init__(self, max_frame: int = MAX_FRAME) -> None:
        self.max_frame = max_frame
        self._buf = bytearray()
        self._skipping = False
        self.frames = self.crc_errors = self.malformed = self.oversize = self.discarded = 0

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect); the next 0x00 starts afresh."""
        self.discarded += len(self._buf)
        self._buf.clear()
        self._skipping = True

    def feed(self, data: bytes) -> list[Message]:
        """Decode ``data``; returns the messages completed by it, in order."""
        out: list[Message] = []
        for chunk_end, chunk in _split_keep(data):
            if not chunk_end:
                if not self._skipping:
                    self._buf += chunk
                    if len(self._buf) > self.max_frame:
                        self.oversize += 1
                        self.discarded += len(self._buf)
                        self._buf.clear()
                        self._skipping = True
                else:
                    self.discarded += len(chunk)
                continue
            if self._skipping:
                self.discarded += len(chunk)
                self._skipping = False
                continue
            self._buf += chunk
            frame = bytes(self._buf)
            self._buf.clear()
            if not frame:
                continue
            if len(frame) > self.max_frame:
                self.oversize += 1
                self.discarded += len(frame)
                continue
            msg = self._decode(frame)
            if msg is not None:
                out.append(msg)
        return out

    def _decode(self, frame: bytes) -> Message | None:
        try:
            body = cobs_decode(frame)
        except ValueError:
            self.malformed += 1
            self.discarded += len(frame)
            return None
        if len(body) < 3 or crc16(body[:-2]) != int.from_bytes(body[-2:], "big"):
            self.crc_errors += 1
            self.discarded += len(frame)
            return None
        try:
            msg = parse_payload(body[:-2])
        except ValueError:
            self.malformed += 1
            self.discarded += len(frame)
            return None
        self.frames += 1
        return msg


def _split_keep(data: bytes):
    """Yield ``(ends_frame, bytes)`` pieces of ``data`` split at 0x00 (the 0x00 dropped)."""
    start = 0
    while True:
        i = data.find(b"\x00", start)
        if i < 0:
            if start < len(data):
                yield False, data[start:]
            return
        yield True, data[start:i]
        start = i + 1
