"""Cameras for tests and simulations: a pattern generator, and a wrapper that injects faults.

:class:`MockCamera` produces ``(height, width, 3)`` RGB frames at ``fps`` on
a clock (a :class:`~edge.hardware.clock.ManualClock` is advanced by one frame
period per read, so nothing sleeps).  :class:`FaultyCamera` wraps any camera
and makes it drop frames, stall (frames stop for ``stall_s`` seconds) or
vanish (reads raise :class:`~edge.errors.HardwareError`, as an unplugged
V4L2 device does).
"""

from __future__ import annotations

import numpy as np

from edge.errors import HardwareError
from edge.hardware.base import Camera, CameraInfo, Frame
from edge.hardware.clock import Clock, ManualClock


class MockCamera(Camera):
    """``frames`` frames (``None``: endless) of a moving test pattern at ``fps``.

    Each image encodes its sequence number in its first row (``image[0, :8, 0]``
    holds the bytes of ``seq``), so tests can tell frames apart after a round trip.
    """

    def __init__(self, frames: int | None = 100, fps: float = 30.0, width: int = 320, height: int = 180,
                 *, clock: Clock | None = None) -> None:
        self.frames, self.fps, self.width, self.height = frames, float(fps), int(width), int(height)
        self.clock = clock if clock is not None else ManualClock()
        self._seq = 0
        self._open = False
        self._next_t = 0.0

    def open(self) -> CameraInfo:
        self._open = True
        self._next_t = self.clock.monotonic() + 1.0 / self.fps
        return CameraInfo(self.width, self.height, self.fps, "mock")

    def image(self, seq: int) -> np.ndarray:
        """The pattern of frame ``seq``: ``(height, width, 3) uint8`` RGB."""
        y, x = np.mgrid[0 : self.height, 0 : self.width]
        img = np.empty((self.height, self.width, 3), np.uint8)
        img[..., 0] = (x * 255 // max(1, self.width - 1)).astype(np.uint8)
        img[..., 1] = ((y + 3 * seq) % 256).astype(np.uint8)
        img[..., 2] = ((x + y + 7 * seq) % 256).astype(np.uint8)
        img[0, :8, 0] = np.frombuffer(int(seq).to_bytes(8, "little"), np.uint8)
        return img

    def read(self) -> Frame | None:
        if not self._open:
            raise HardwareError("mock camera is not open; call open() first")
        if self.frames is not None and self._seq >= self.frames:
            return None
        wait = self._next_t - self.clock.monotonic()
        if wait > 0:
            self.clock.sleep(wait)
        t = self.clock.monotonic()
        self._next_t = t + 1.0 / self.fps
        frame = Frame(self._seq, t, self.clock.wall(), image=self.image(self._seq))
        self._seq += 1
        return frame

    def close(self) -> None:
        self._open = False


class FaultyCamera(Camera):
    """Wraps ``inner`` and injects faults, counted in frames read from ``inner``.

    Parameters
    ----------
    vanish_after : after this many frames every read raises ``HardwareError``.
    stall_after, stall_s : after this many frames the clock moves ``stall_s``
        seconds before the next frame arrives (frames in that time are lost).
    drop_every : lose every ``drop_every``-th frame (the sequence number jumps).
    """

    def __init__(self, inner: Camera, *, vanish_after: int | None = None, stall_after: int | None = None,
                 stall_s: float = 0.0, drop_every: int | None = None, clock: Clock | None = None) -> None:
        self.inner = inner
        self.vanish_after, self.stall_after, self.stall_s = vanish_after, stall_after, stall_s
        self.drop_every = drop_every
        self.clock = clock if clock is not None else getattr(inner, "clock", None)
        self._n = 0
        self._dropped = 0
        self._stalled = False

    def open(self) -> CameraInfo:
        return self.inner.open()

    def read(self) -> Frame | None:
        if self.vanish_after is not None and self._n >= self.vanish_after:
            raise HardwareError("camera 'mock' delivered no frame (stalled or unplugged); "
                                "check the cable and power, then restart the recording")
        if self.stall_after is not None and self._n == self.stall_after and not self._stalled:
            self._stalled = True
            self.clock.sleep(self.stall_s)
        frame = self.inner.read()
        self._n += 1
        if frame is not None and self.drop_every and self._n % self.drop_every == 0:
            self._dropped += 1
            frame = self.inner.read()
            self._n += 1
        return frame

    @property
    def dropped(self) -> int:
        return self._dropped + self.inner.dropped

    def close(self) -> None:
        self.inner.close()
