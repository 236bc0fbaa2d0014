"""A camera read in its own thread, so a slow disk never holds up the capture.

A V4L2 device keeps only a couple of buffers; if the recording loop blocks
(an ``fsync`` of a batch on an SD card can take a few hundred milliseconds)
the kernel has nowhere to put new frames and drops them.  :class:`ThreadedCamera`
reads the wrapped camera continuously into a bounded queue; the recording
loop takes frames from it.  Frames keep their own (kernel) timestamps, so the
queueing delay changes nothing in the pass.  When the queue is full the
oldest frame is discarded and counted in :attr:`dropped`.  An exception in
the reader (the device vanished) is raised by the next :meth:`read` after the
frames queued before it.  A reader stuck inside the driver (no frame and no
error for ``timeout_s`` seconds on ``clock``) makes :meth:`read` raise
:class:`~edge.errors.HardwareError`, so the recorder can restart the camera.
"""

from __future__ import annotations

import queue
import threading

from edge.errors import HardwareError
from edge.hardware.base import Camera, CameraInfo, Frame
from edge.hardware.clock import Clock, SystemClock

_END = object()


class ThreadedCamera(Camera):
    """``camera`` read by a background thread into a queue of ``max_queue`` frames.

    ``timeout_s``: when the driver has given no frame for this long (on
    ``clock``) and none is queued, :meth:`read` raises :class:`HardwareError`
    (``None``: wait as long as the reader lives).
    """

    def __init__(self, camera: Camera, max_queue: int = 60, *, timeout_s: float | None = None,
                 clock: Clock | None = None, name: str = "camera") -> None:
        self.camera = camera
        self.max_queue = max_queue
        self.timeout_s = timeout_s
        self.wait_clock = clock if clock is not None else SystemClock()
        self.name = name
        self._q: queue.Queue = queue.Queue(maxsize=max_queue)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._discarded = 0
        self._done = False
        self._last_frame_t = 0.0

    @property
    def clock(self):
        return getattr(self.camera, "clock", None)

    def open(self) -> CameraInfo:
        info = self.camera.open()
        self._q = queue.Queue(maxsize=self.max_queue)
        self._stop.clear()
        self._done = False
        self._last_frame_t = self.wait_clock.monotonic()
        self._thread = threading.Thread(target=self._run, name="edge-camera", daemon=True)
        self._thread.start()
        return info

    def _put(self, item) -> None:
        keep = item is _END or isinstance(item, BaseException)
        while not self._stop.is_set():
            try:
                if keep:  # never lose the end or an error: wait for room
                    self._q.put(item, timeout=0.1)
                else:
                    self._q.put_nowait(item)
                return
            except queue.Full:
                if keep:
                    continue
                try:
                    self._q.get_nowait()  # the oldest frame makes room for the newest
                    self._discarded += 1
                except queue.Empty:
                    pass

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.camera.read()
            except Exception as exc:  # handed to the consumer, raised there
                self._put(exc)
                return
            if frame is None:
                self._put(_END)
                return
            self._last_frame_t = self.wait_clock.monotonic()
            self._put(frame)

    def read(self) -> Frame | None:
        if self._done:
            return None
        while True:
            try:
                item = self._q.get(timeout=0.05)
                break
            except queue.Empty:
                if self._thread is None or not self._thread.is_alive():
                    if self._q.empty():
                        self._done = True
                        return None
                waited = self.wait_clock.monotonic() - self._last_frame_t
                if self.timeout_s is not None and waited > self.timeout_s:
                    raise HardwareError(
                        f"{self.name} delivered no frame for {waited:.1f} s (stalled in the driver); "
                        "check the cable and power; the recorder reopens it"
                    ) from None
        if item is _END:
            self._done = True
            return None
        if isinstance(item, BaseException):
            raise item
        return item

    @property
    def dropped(self) -> int:
        return self.camera.dropped + self._discarded

    def close(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=5.0)  # a read returns within a frame, or at the read timeout
        self.camera.close()
