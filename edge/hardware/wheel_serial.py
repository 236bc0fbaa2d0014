"""The wheel through a serial bridge: a microcontroller counts, the host maps times.

The microcontroller (``firmware/pico``) timestamps each edge with its own
microsecond clock and sends framed messages (:mod:`edge.hardware.serial_proto`)
over USB serial.  The host:

- decodes frames, dropping corrupt ones (:class:`~edge.hardware.serial_proto.FrameDecoder`);
- tracks sequence numbers: a jump is a gap (lost messages, counted exactly),
  a repeat or an older number is ignored, so no edge is counted twice; the
  tick count is cumulative, so lost messages lose edge *times*, never ticks;
- estimates the clock offset ``host_monotonic - device_time`` as the running
  minimum of ``t_receive - t_device`` over a sliding window
  (:class:`OffsetEstimator`): transmission delay is never negative, so the
  minimum is the offset plus the smallest delay seen, and the window follows
  the two crystals' drift (tens of ppm);
- survives the port going away (USB replug): it reopens the same path (a
  stable udev name, ``firmware/pi/99-edge.rules``) and resynchronises at the
  next frame delimiter.  A device reboot (a ``HELLO``, or the sequence
  restarting) keeps the host's tick count continuous.
"""

from __future__ import annotations

import threading
from collections import deque

from edge.errors import HardwareError
from edge.hardware.base import WheelEdge, WheelEncoder
from edge.hardware.clock import Clock, SystemClock
from edge.hardware.serial_proto import EDGE, HEARTBEAT, HELLO, FrameDecoder, Message


class OffsetEstimator:
    """Sliding-window minimum of ``t_host - t_device`` (seconds).

    ``add`` is amortised O(1) (a monotonic deque); ``offset`` is ``None``
    until the first sample.
    """

    def __init__(self, window_s: float = 60.0) -> None:
        self.window_s = float(window_s)
        self._q: deque[tuple[float, float]] = deque()

    def reset(self) -> None:
        self._q.clear()

    def add(self, t_host: float, t_device: float) -> None:
        value = t_host - t_device
        q = self._q
        while q and q[-1][1] >= value:
            q.pop()
        q.append((t_host, value))
        while len(q) > 1 and q[0][0] < t_host - self.window_s:
            q.popleft()

    @property
    def offset(self) -> float | None:
        return self._q[0][1] if self._q else None


class BridgeTracker:
    """Turns received messages into wheel edges on the host's monotonic clock.

    Counters: ``messages`` (accepted), ``gaps`` (missing sequence numbers),
    ``duplicates`` (repeated or older sequence numbers, ignored),
    ``reboots`` (device restarts seen).
    """

    def __init__(self, window_s: float = 60.0) -> None:
        self.estimator = OffsetEstimator(window_s)
        self.messages = self.gaps = self.duplicates = self.reboots = 0
        self.boot_id: int | None = None
        self._last_seq: int | None = None
        self._last_t_us = 0
        self._base = 0  # host ticks at the device's boot
        self._device_ticks = 0
        self._pending: list[tuple[int, int]] = []  # (t_us, host ticks)
        self._ready: list[WheelEdge] = []
        self._last_out_t: float | None = None

    @property
    def ticks(self) -> int:
        return self._base + self._device_ticks

    def on_message(self, msg: Message, t_host: float) -> None:
        """Account for ``msg`` received at host monotonic time ``t_host``."""
        rebooted = False
        if msg.kind == HELLO:
            rebooted = self._last_seq is not None
            self.boot_id = msg.boot_id
        elif self._last_seq is not None and msg.seq <= self._last_seq:
            if msg.t_us < self._last_t_us and msg.seq < self._last_seq:
                rebooted = True  # restarted and its HELLO was lost
            else:
                self.duplicates += 1
                return
        if rebooted:
            self._map_pending()  # edges of the previous boot use that boot's offset
            self.reboots += 1
            self._base = self.ticks
            self._device_ticks = 0
            self.estimator.reset()
            self._last_seq = None
        if self._last_seq is not None:
            expected = self._last_seq + 1
        elif msg.kind == HELLO or rebooted:
            expected = 0  # a boot: its sequence starts at 0 with the HELLO
        else:
            expected = msg.seq  # joined a running device: nothing before counts as lost
        if msg.seq > expected:
            self.gaps += msg.seq - expected
        self._last_seq = msg.seq
        self._last_t_us = msg.t_us
        self.messages += 1
        self.estimator.add(t_host, msg.t_us / 1e6)
        if msg.kind in (EDGE, HEARTBEAT) and msg.ticks != self._device_ticks:
            self._device_ticks = msg.ticks
            self._pending.append((msg.t_us, self.ticks))

    def _map_pending(self) -> None:
        offset = self.estimator.offset
        if offset is None:
            return
        for t_us, ticks in self._pending:
            t = t_us / 1e6 + offset
            if self._last_out_t is not None and t < self._last_out_t:
                t = self._last_out_t  # the estimate improved: keep edges in order
            self._last_out_t = t
            self._ready.append(WheelEdge(t, ticks))
        self._pending.clear()

    def drain(self) -> list[WheelEdge]:
        """Edges accepted since the last call, mapped with the current offset estimate."""
        self._map_pending()
        out, self._ready = self._ready, []
        return out


class SerialWheel(WheelEncoder):
    """Wheel encoder behind a USB-serial bridge.

    Parameters
    ----------
    port : device path, e.g. ``/dev/edge-wheel`` (the udev name) or ``/dev/ttyACM0``.
    baudrate : line rate (USB CDC ignores it; real UARTs do not).
    clock : the recording clock; receive times are read from it.
    window_s : offset-estimator window, seconds.
    reconnect_s : seconds between attempts to reopen a vanished port.
    threaded : read in a background thread (the daemon); ``False`` reads only in
        :meth:`pump`, which tests call directly.
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 115200,
        *,
        clock: Clock | None = None,
        window_s: float = 60.0,
        reconnect_s: float = 1.0,
        threaded: bool = True,
        metres_per_tick: float | None = None,
    ) -> None:
        self.port, self.baudrate = port, baudrate
        self.clock = clock if clock is not None else SystemClock()
        self.reconnect_s = reconnect_s
        self.threaded = threaded
        self.metres_per_tick = metres_per_tick
        self.decoder = FrameDecoder()
        self.tracker = BridgeTracker(window_s)
        self.disconnects = 0
        self._ser = None
        self._last_attempt: float | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _open(self):
        import serial

        return serial.Serial(self.port, self.baudrate, timeout=0, exclusive=True)

    def start(self) -> None:
        if self._ser is not None or self._thread is not None:
            return
        try:
            self._ser = self._open()
        except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
            raise HardwareError(
                f"wheel bridge port {self.port!r} could not be opened ({exc}); check the USB cable, "
                "the udev rule in firmware/pi/99-edge.rules and that the user is in group dialout"
            ) from exc
        self._stop.clear()
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="edge-wheel-serial", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.pump(timeout=0.05) == 0 and self._ser is None:
                self._stop.wait(0.05)

    @property
    def connected(self) -> bool:
        return self._ser is not None

    def pump(self, timeout: float = 0.0) -> int:
        """Read what the port has (waiting up to ``timeout`` s); return the bytes read.

        A vanished port is closed and reopened every ``reconnect_s`` seconds.
        """
        ser = self._ser
        if ser is None:
            now = self.clock.monotonic()
            if self._last_attempt is not None and now - self._last_attempt < self.reconnect_s:
                return 0
            self._last_attempt = now
            try:
                ser = self._ser = self._open()
            except (OSError, ValueError):
                return 0
            self.decoder.reset()
        try:
            ser.timeout = timeout
            data = ser.read(max(1, ser.in_waiting))
        except (OSError, ValueError, TypeError):
            self._disconnect()
            return 0
        if not data:
            return 0
        t_host = self.clock.monotonic()
        with self._lock:
            for msg in self.decoder.feed(data):
                self.tracker.on_message(msg, t_host)
        return len(data)

    def _disconnect(self) -> None:
        ser, self._ser = self._ser, None
        self.disconnects += 1
        self._last_attempt = self.clock.monotonic()
        with self._lock:
            self.decoder.reset()
        try:
            ser.close()
        except Exception:
            pass

    def poll(self) -> list[WheelEdge]:
        if not self.threaded and self._ser is not None:
            self.pump()
        with self._lock:
            return self.tracker.drain()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._ser is not None:
            try:
                self._ser.close()
            finally:
                self._ser = None

    @property
    def ticks(self) -> int:
        return self.tracker.ticks

    def counters(self) -> dict:
        """Link statistics for the status line and the pass's metadata."""
        d, t = self.decoder, self.tracker
        return {
            "messages": t.messages,
            "gaps": t.gaps,
            "duplicates": t.duplicates,
            "reboots": t.reboots,
            "crc_errors": d.crc_errors,
            "malformed": d.malformed,
            "oversize": d.oversize,
            "discarded_bytes": d.discarded,
            "disconnects": self.disconnects,
            "offset_s": t.estimator.offset,
        }
