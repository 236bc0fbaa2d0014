"""A camera that plays a video file or a folder of images, with their timestamps.

- A video file (anything OpenCV reads): frames decoded to RGB; frame times
  from ``CAP_PROP_POS_MSEC`` (the container's timestamps).  MJPG videos are
  read as raw packets (``CAP_PROP_FORMAT = -1``), so their JPEG frames pass
  through undecoded, as from an MJPG camera.
- A folder of JPEG/PNG images, sorted by name (``00001.jpg``, ...): JPEG
  files are handed over as bytes, undecoded.  Frame times come from a
  ``timestamps.csv`` beside them (``filename,t`` in seconds, or
  ``filename,t_ms``) when there is one, else from ``fps``.

Times are relative to the first frame and placed on the recording clock at
``open()``.  With ``pace=True`` each read waits on the clock until its
frame's time, so a recording runs at the file's real rate (a
:class:`~edge.hardware.clock.ManualClock` is advanced instead of waiting).
"""

from __future__ import annotations

import csv
from pathlib import Path

from edge.errors import HardwareError, InputDataError
from edge.hardware.base import Camera, CameraInfo, Frame
from edge.hardware.clock import Clock, SystemClock

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def _folder_times(folder: Path, names: list[str], fps: float) -> list[float]:
    csv_path = folder / "timestamps.csv"
    if not csv_path.is_file():
        return [i / fps for i in range(len(names))]
    with csv_path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or len(rows[0]) < 2:
        raise InputDataError(f"{csv_path}: expected a header 'filename,t' (seconds) or 'filename,t_ms'")
    scale = 1e-3 if rows[0][1].strip().lower() in ("t_ms", "ms", "time_ms") else 1.0
    times = {}
    for line, row in enumerate(rows[1:], 2):
        try:
            times[row[0].strip()] = float(row[1]) * scale
        except (IndexError, ValueError):
            raise InputDataError(f"{csv_path} line {line}: {row!r} is not 'filename,time'") from None
    missing = [n for n in names if n not in times]
    if missing:
        raise InputDataError(f"{csv_path}: no time for {missing[0]} ({len(missing)} images without one)")
    out = [times[n] for n in names]
    if any(b <= a for a, b in zip(out, out[1:], strict=False)):
        raise InputDataError(f"{csv_path}: times must increase with the file names")
    return [t - out[0] for t in out]


class FileCamera(Camera):
    """Frames from ``path`` (a video file or a folder of images).

    Parameters
    ----------
    path : the video file or image folder.
    fps : frame rate for folders without ``timestamps.csv`` (and the nominal rate of videos).
    clock : the recording clock.
    pace : wait on the clock for each frame's time (real-time playback).
    loop : start again at the end instead of ending the stream.
    """

    def __init__(self, path, fps: float = 30.0, *, clock: Clock | None = None, pace: bool = True,
                 loop: bool = False) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self.clock = clock if clock is not None else SystemClock()
        self.pace = pace
        self.loop = loop
        self._cap = None
        self._files: list[Path] | None = None
        self._times: list[float] = []
        self._i = 0
        self._seq = 0
        self._t0 = 0.0
        self._offset = 0.0  # added per loop
        self._last_t = 0.0
        self._last_rel = 0.0
        self._raw = False  # MJPG packets passed through

    def open(self) -> CameraInfo:
        import cv2

        if self.path.is_dir():
            files = sorted(p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise InputDataError(f"image folder {self.path} holds no .jpg or .png files")
            self._files = files
            self._times = _folder_times(self.path, [p.name for p in files], self.fps)
            first = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
            if first is None:
                raise InputDataError(f"{files[0]} does not decode as an image")
            height, width = first.shape[:2]
            fps = (len(files) - 1) / self._times[-1] if len(files) > 1 and self._times[-1] > 0 else self.fps
        elif self.path.is_file():
            cap = cv2.VideoCapture(str(self.path))
            if not cap.isOpened():
                raise InputDataError(f"video {self.path} could not be opened by OpenCV")
            fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little")
            if fourcc == b"MJPG":
                raw = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG)
                if raw.isOpened() and raw.set(cv2.CAP_PROP_FORMAT, -1):
                    cap.release()
                    cap = raw
                    self._raw = True
                else:
                    raw.release()
            self._cap = cap
            width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            fps = float(cap.get(cv2.CAP_PROP_FPS)) or self.fps
            self.fps = fps
        else:
            raise HardwareError(f"file camera source {self.path} does not exist; give a video file or an image folder")
        self._t0 = self.clock.monotonic()
        return CameraInfo(width, height, fps, "file", extra={"path": str(self.path)})

    def _next(self):
        """``(relative time, image or None, jpeg or None)`` or ``None`` at the end."""
        import cv2
        import numpy as np

        from edge.frames import read_rgb

        if self._files is not None:
            if self._i >= len(self._files):
                return None
            path, t = self._files[self._i], self._times[self._i]
            self._i += 1
            if path.suffix.lower() in (".jpg", ".jpeg"):
                data = path.read_bytes()
                # the writer stores JPEG bytes as they are: check here that they decode, so a
                # damaged file is named (a reduced decode costs a fraction of a full one)
                try:
                    small = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8) \
                        if data else None
                except cv2.error:
                    small = None
                if small is None:
                    raise InputDataError(f"{path} does not decode as a JPEG image "
                                         f"({len(data)} bytes); replace it or remove it from the folder")
                return t, None, data
            rgb = read_rgb(path)
            if rgb is None:
                raise InputDataError(f"{path} does not decode as an image")
            return t, rgb, None
        ok, data = self._cap.read()
        if not ok:
            return None
        t = self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        if self._i and t <= self._last_rel:
            t = self._last_rel + 1.0 / self.fps  # containers without usable timestamps
        self._i += 1
        self._last_rel = t
        if self._raw:
            packet = data.reshape(-1)
            if packet.size > 2 and packet[0] == 0xFF and packet[1] == 0xD8:
                return t, None, packet.tobytes()
            bgr = cv2.imdecode(packet, cv2.IMREAD_COLOR)
            if bgr is None:
                raise InputDataError(f"video {self.path}: frame {self._i} does not decode")
            return t, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), None
        return t, cv2.cvtColor(data, cv2.COLOR_BGR2RGB), None

    def _rewind(self) -> None:
        import cv2

        self._offset = self._last_t - self._t0 + 1.0 / self.fps
        self._i = 0
        if self._cap is not None:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)

    def read(self) -> Frame | None:
        if self._files is None and self._cap is None:
            raise HardwareError(f"file camera {self.path} is not open; call open() first")
        item = self._next()
        if item is None and self.loop and self._seq:
            self._rewind()
            item = self._next()
        if item is None:
            return None
        rel, image, jpeg = item
        t = self._t0 + self._offset + rel
        if self.pace:
            wait = t - self.clock.monotonic()
            if wait > 0:
                self.clock.sleep(wait)
        else:
            t = max(t, self._last_t + 1e-6) if self._seq else t
        self._last_t = t
        frame = Frame(self._seq, t, t + (self.clock.wall() - self.clock.monotonic()), image=image, jpeg=jpeg)
        self._seq += 1
        return frame

    def close(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()
        self._files = None
