"""A Raspberry Pi camera module through picamera2 (libcamera), where it is importable.

picamera2 comes from apt on Raspberry Pi OS (``python3-picamera2``), not
from PyPI; a venv sees it with ``--system-site-packages``.  Frames are
captured as ``RGB888`` (which libcamera lays out B, G, R in memory, so the
channels are reversed here).  Timestamps: the request's ``SensorTimestamp``
(nanoseconds, start of exposure).  libcamera stamps with the kernel's
monotonic clock; the first frame is checked against CLOCK_MONOTONIC and
CLOCK_BOOTTIME and the nearer one is used (they differ after a suspend).
Drops are inferred from timestamp gaps, as for V4L2.
"""

from __future__ import annotations

import time

from edge.errors import HardwareError
from edge.hardware.base import Camera, CameraInfo, Frame
from edge.hardware.camera_v4l2 import DropCounter
from edge.hardware.clock import Clock, SystemClock, WallMapper


class Picamera2Camera(Camera):
    """Camera module ``index`` at ``width x height`` and ``fps``, ``buffers`` requests deep."""

    def __init__(self, index: int = 0, width: int = 1280, height: int = 720, fps: float = 30.0, *,
                 buffers: int = 4, clock: Clock | None = None) -> None:
        self.index, self.width, self.height, self.fps = index, int(width), int(height), float(fps)
        self.buffers = buffers
        self.clock = clock if clock is not None else SystemClock()
        self._cam = None
        self._seq = 0
        self._drops = DropCounter(fps)
        self._boot_shift: float | None = None

    def open(self) -> CameraInfo:
        try:
            from picamera2 import Picamera2
        except ImportError as exc:
            raise HardwareError(
                "camera backend 'picamera2' needs picamera2 (sudo apt install python3-picamera2; "
                "create the venv with --system-site-packages), or use backend 'v4l2'"
            ) from exc
        try:
            cam = Picamera2(self.index)
            config = cam.create_video_configuration(
                main={"size": (self.width, self.height), "format": "RGB888"},
                controls={"FrameRate": self.fps},
                buffer_count=self.buffers,
            )
            cam.configure(config)
            cam.start()
        except Exception as exc:  # libcamera raises RuntimeError, IndexError, ...
            raise HardwareError(f"camera module {self.index} could not be started: {exc}") from exc
        self._cam = cam
        self._mapper = WallMapper(self.clock)
        return CameraInfo(self.width, self.height, self.fps, "picamera2", extra={"index": self.index})

    def read(self) -> Frame | None:
        if self._cam is None:
            raise HardwareError("picamera2 camera is not open; call open() first")
        try:
            request = self._cam.capture_request()
            try:
                bgr = request.make_array("main")
                meta = request.get_metadata()
            finally:
                request.release()
        except Exception as exc:
            raise HardwareError(f"camera module {self.index} delivered no frame: {exc}") from exc
        t = meta.get("SensorTimestamp", 0) / 1e9
        if self._boot_shift is None:
            mono = self.clock.monotonic()
            boot = time.clock_gettime(time.CLOCK_BOOTTIME)
            self._boot_shift = (boot - mono) if abs(t - boot) < abs(t - mono) else 0.0
        t -= self._boot_shift
        if t <= 0:
            t = self.clock.monotonic()
        self._drops.observe(t)
        frame = Frame(self._seq + self._drops.dropped, t, self._mapper.wall_of(t), image=bgr[..., ::-1].copy())
        self._seq += 1
        return frame

    @property
    def dropped(self) -> int:
        return self._drops.dropped

    def close(self) -> None:
        cam, self._cam = self._cam, None
        if cam is not None:
            cam.stop()
            cam.close()
