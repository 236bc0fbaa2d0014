"""The wheel through the kernel's ``rotary-encoder`` driver, read from its evdev node.

With the device-tree overlay of ``firmware/pi/config.txt``
(``dtoverlay=rotary-encoder,...,relative_axis=1,steps-per-period=4``) the
kernel decodes the quadrature signal itself, counting every edge, and
reports each as an ``EV_REL``/``REL_X`` event of +-1 with the kernel's
timestamp (``EV_ABS`` with an absolute count when ``relative_axis`` is not set).

The node is read directly as ``struct input_event`` records (``<linux/input.h>``:
``struct timeval time; __u16 type; __u16 code; __s32 value``), so no Python
evdev package is needed.  ``EVIOCSCLOCKID`` asks the kernel for
CLOCK_MONOTONIC timestamps; where that ioctl is refused the timestamps are
CLOCK_REALTIME and are mapped with the clock's current offset.

If the node goes away (``ENODEV``: the overlay's device removed, a USB
encoder unplugged) the wheel counts a disconnect and reopens the same path
every ``reconnect_s`` seconds; the tick count carries on.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
import struct
import time

from edge.errors import HardwareError
from edge.hardware.base import WheelEdge, WheelEncoder
from edge.hardware.clock import Clock, SystemClock, sample_offset

EVENT = struct.Struct("llHHi")
EV_SYN, EV_REL, EV_ABS = 0x00, 0x02, 0x03
#: ``_IOW('E', 0xa0, int)``
EVIOCSCLOCKID = (1 << 30) | (struct.calcsize("i") << 16) | (ord("E") << 8) | 0xA0


def pack_event(t: float, etype: int, code: int, value: int) -> bytes:
    """One ``struct input_event`` as the kernel writes it (for tests and tools)."""
    sec = int(t // 1)
    return EVENT.pack(sec, int(round((t - sec) * 1e6)), etype, code, value)


class EvdevWheel(WheelEncoder):
    """Wheel on an evdev node such as ``/dev/input/edge-wheel`` (``axis``: the overlay's ``linux_axis``)."""

    def __init__(self, device: str = "/dev/input/edge-wheel", *, axis: int = 0,
                 clock: Clock | None = None, metres_per_tick: float | None = None,
                 reconnect_s: float = 1.0) -> None:
        self.device, self.axis = device, axis
        self.clock = clock if clock is not None else SystemClock()
        self.metres_per_tick = metres_per_tick
        self._fd: int | None = None
        self._buf = b""
        self._ticks = 0
        self._abs_last: int | None = None
        self.timestamps = "monotonic"
        self.reconnect_s = reconnect_s
        self.disconnects = 0
        self._started = False
        self._last_attempt: float | None = None

    def start(self) -> None:
        if self._fd is not None:
            return
        self._open()
        self._started = True

    def _open(self) -> None:
        try:
            fd = os.open(self.device, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError as exc:
            raise HardwareError(
                f"wheel input device {self.device!r} could not be opened ({exc.strerror}); check the "
                "rotary-encoder overlay in config.txt, the udev rule and that the user is in group input"
            ) from exc
        mode = os.fstat(fd).st_mode
        if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
            os.close(fd)
            raise HardwareError(
                f"wheel input device {self.device!r} is a {'directory' if stat.S_ISDIR(mode) else 'regular file'}, "
                "not an input device; set [wheel] device to the encoder's event node "
                "(/dev/input/edge-wheel with the udev rule, or /dev/input/eventN)")
        try:
            fcntl.ioctl(fd, EVIOCSCLOCKID, struct.pack("i", time.CLOCK_MONOTONIC))
            self.timestamps = "monotonic"
        except OSError:
            self.timestamps = "realtime"
        self._fd = fd

    def _read_all(self) -> bytes:
        chunks = []
        while True:
            try:
                data = os.read(self._fd, EVENT.size * 256)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno == errno.EINTR:
                    continue
                self._disconnect()  # ENODEV, EIO: unplugged or driver removed
                break
            if not data:
                break
            chunks.append(data)
        return b"".join(chunks)

    def _disconnect(self) -> None:
        fd, self._fd = self._fd, None
        self.disconnects += 1
        self._abs_last = None
        self._last_attempt = self.clock.monotonic()
        if fd is not None:
            os.close(fd)

    def poll(self) -> list[WheelEdge]:
        if not self._started:
            return []
        if self._fd is None:
            now = self.clock.monotonic()
            if self._last_attempt is not None and now - self._last_attempt < self.reconnect_s:
                return []
            self._last_attempt = now
            try:
                self._open()
            except HardwareError:
                return []
        chunk = self._read_all()
        data = self._buf + chunk
        n = len(data) // EVENT.size * EVENT.size
        # a record cut by a disconnect never completes: drop its first half
        self._buf = data[n:] if self._fd is not None else b""
        out = []
        shift = 0.0
        if self.timestamps == "realtime" and n:
            shift = sample_offset(self.clock).offset
        for off in range(0, n, EVENT.size):
            sec, usec, etype, code, value = EVENT.unpack_from(data, off)
            if code != self.axis or etype not in (EV_REL, EV_ABS):
                continue
            if etype == EV_REL:
                delta = value
            else:
                delta = 0 if self._abs_last is None else value - self._abs_last
                self._abs_last = value
            if delta == 0:
                continue
            self._ticks += delta
            out.append(WheelEdge(sec + usec / 1e6 - shift, self._ticks))
        return out

    def stop(self) -> None:
        self._started = False
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)

    @property
    def ticks(self) -> int:
        return self._ticks
