"""A V4L2 camera (USB UVC or CSI through the V4L2 API) through OpenCV.

Opened with ``cv2.CAP_V4L2``; asks for MJPG at ``width x height`` and
``fps`` with a small kernel buffer queue (``CAP_PROP_BUFFERSIZE``, default 2)
so frames are fresh.  With ``CAP_PROP_CONVERT_RGB = 0`` OpenCV hands over the
MJPG buffer undecoded, and the frame keeps the camera's JPEG bytes (nothing
is decoded or re-encoded on the Pi).

Timestamps: OpenCV's V4L2 backend reports the kernel's buffer timestamp,
normally CLOCK_MONOTONIC, as ``CAP_PROP_POS_MSEC``.  If it is missing or not
within ``max_skew_s`` of the monotonic clock (drivers stamping with
another clock), the backend falls back to the host's read time and says so
in ``CameraInfo.extra["timestamps"]``.

Dropped frames: V4L2 sequence numbers are not exposed through OpenCV, so a
drop is inferred from the buffer timestamps: a gap of ``k`` frame periods
(rounded, when over 1.5 periods) counts ``k - 1`` dropped frames.

A read that fails (the select timeout of the driver, about 10 s, or the
device unplugged) raises :class:`~edge.errors.HardwareError` naming the device.
"""

from __future__ import annotations

import os

import numpy as np

from edge.errors import HardwareError
from edge.hardware.base import Camera, CameraInfo, Frame
from edge.hardware.clock import Clock, SystemClock, WallMapper


class DropCounter:
    """Counts frames lost from gaps between consecutive timestamps (seconds)."""

    def __init__(self, fps: float) -> None:
        self.period = 1.0 / fps if fps and fps > 0 else None
        self.dropped = 0
        self._last: float | None = None

    def observe(self, t: float) -> int:
        """Feed one frame time; return the frames lost just before it."""
        last, self._last = self._last, t
        if last is None or self.period is None:
            return 0
        gap = (t - last) / self.period
        lost = int(round(gap)) - 1 if gap > 1.5 else 0
        self.dropped += lost
        return lost


class V4L2Camera(Camera):
    """Camera on a V4L2 device (``/dev/video0``, ``/dev/edge-camera``, or an index).

    Parameters
    ----------
    device : path or index.
    width, height : pixels requested; the driver may choose others (see ``open()``'s result).
    fps : frames per second requested.
    fourcc : pixel format, ``"MJPG"`` (JPEG bytes kept) or ``"YUYV"`` (decoded to RGB).
    buffers : kernel buffer queue length.
    clock : the recording clock.
    read_timeout_s : how long a read may block before the camera counts as stalled.
    capture_factory : callable ``(device, api) -> cv2.VideoCapture``-like object; the
        default is ``cv2.VideoCapture`` (a replacement lets the logic run without a device).
    """

    def __init__(
        self,
        device="/dev/video0",
        width: int = 1280,
        height: int = 720,
        fps: float = 30.0,
        *,
        fourcc: str = "MJPG",
        buffers: int = 2,
        clock: Clock | None = None,
        read_timeout_s: float = 2.0,
        max_skew_s: float = 5.0,
        capture_factory=None,
    ) -> None:
        self.device = device
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.fourcc = fourcc
        self.buffers = int(buffers)
        self.clock = clock if clock is not None else SystemClock()
        self.read_timeout_s = read_timeout_s
        self.max_skew_s = max_skew_s
        self.capture_factory = capture_factory
        self._cap = None
        self._seq = 0
        self._drops = DropCounter(fps)
        self._raw_jpeg = False
        self._host_times = False

    def open(self) -> CameraInfo:
        import cv2

        if self.capture_factory is None and isinstance(self.device, str) and not os.path.exists(self.device):
            raise HardwareError(
                f"camera {self.device!r} does not exist; check that it is plugged in and the udev "
                "rule in firmware/pi/99-edge.rules (edge doctor lists cameras), or set [camera] device"
            )
        factory = self.capture_factory or cv2.VideoCapture
        cap = factory(self.device, cv2.CAP_V4L2)
        if cap is None or not cap.isOpened():
            raise HardwareError(
                f"camera {self.device!r} could not be opened through V4L2; check that it is plugged "
                "in (edge doctor lists cameras), that no other program uses it, and that the user "
                "is in group video"
            )
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*self.fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, self.buffers)
        timeout = getattr(cv2, "CAP_PROP_READ_TIMEOUT_MSEC", None)
        if timeout is not None:
            cap.set(timeout, self.read_timeout_s * 1000.0)
        if self.fourcc == "MJPG":
            self._raw_jpeg = bool(cap.set(cv2.CAP_PROP_CONVERT_RGB, 0))
        self._cap = cap
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) or self.width
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) or self.height
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or self.fps
        self._drops = DropCounter(fps)
        self._mapper = WallMapper(self.clock)
        return CameraInfo(width, height, fps, "v4l2", extra={"device": str(self.device), "fourcc": self.fourcc})

    def read(self) -> Frame | None:
        import cv2

        cap = self._cap
        if cap is None:
            raise HardwareError(f"camera {self.device!r} is not open; call open() first")
        ok, data = cap.read()
        t_read = self.clock.monotonic()
        if not ok or data is None:
            raise HardwareError(
                f"camera {self.device!r} delivered no frame (stalled or unplugged); check the cable "
                "and power, then restart the recording"
            )
        t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        if self._host_times or not (t > 0 and abs(t - t_read) <= self.max_skew_s):
            self._host_times = True
            t = t_read
        self._drops.observe(t)
        seq = self._seq + self._drops.dropped
        self._seq += 1
        wall = self._mapper.wall_of(t)
        if self._raw_jpeg and data.ndim <= 2 and data.dtype == np.uint8 and data.size and data.reshape(-1)[0] == 0xFF:
            return Frame(seq, t, wall, jpeg=data.tobytes())
        if data.ndim == 3:
            return Frame(seq, t, wall, image=cv2.cvtColor(data, cv2.COLOR_BGR2RGB))
        decoded = cv2.imdecode(data.reshape(-1), cv2.IMREAD_COLOR)
        if decoded is None:
            raise HardwareError(f"camera {self.device!r} delivered a frame that does not decode")
        return Frame(seq, t, wall, image=cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB))

    @property
    def timestamps(self) -> str:
        """``"kernel"`` (V4L2 buffer times) or ``"host"`` (read times; the fallback)."""
        return "host" if self._host_times else "kernel"

    @property
    def dropped(self) -> int:
        return self._drops.dropped

    def close(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()
