"""The live values the page shows, shared between the device's loop and the HTTP threads.

:class:`LiveState` holds two sections, ``surveyor`` (a recording) and
``wearer`` (a localization), each a flat dict of the fields of
:mod:`edge.serve.schema`, plus a version number that grows with every
change; :meth:`LiveState.wait` blocks an event stream until the next one.
The latest camera frame is kept as is and encoded to JPEG only when the page
asks for the thumbnail.
"""

from __future__ import annotations

import threading
import time


class LiveState:
    """Versioned live values; every method is thread-safe.

    ``mode`` is ``"record"`` or ``"localize"`` (what the page shows first).
    """

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.version = 0
        self.sections: dict[str, dict] = {"surveyor": {}, "wearer": {}}
        self._frame = None           # (version, object with rgb() or an RGB array)
        self._thumb: tuple[int, bytes] | None = None
        self._cond = threading.Condition()
        self.started = time.time()

    def update(self, section: str, **fields) -> int:
        """Set ``fields`` of ``section``; returns the new version."""
        with self._cond:
            self.sections[section].update(fields)
            self.version += 1
            self._cond.notify_all()
            return self.version

    def snapshot(self) -> dict:
        """The whole state as the API's ``/api/state`` object."""
        with self._cond:
            return {"mode": self.mode, "version": self.version,
                    "thumbnail": self._frame is not None,
                    "surveyor": dict(self.sections["surveyor"]),
                    "wearer": dict(self.sections["wearer"])}

    def wait(self, version: int, timeout: float) -> int:
        """Block until the version differs from ``version`` (or ``timeout`` s); returns the version."""
        with self._cond:
            self._cond.wait_for(lambda: self.version != version, timeout=timeout)
            return self.version

    def set_frame(self, frame) -> None:
        """Keep ``frame`` (a camera Frame, or an RGB array) for the next thumbnail."""
        with self._cond:
            self._frame = (self.version, frame)

    def thumbnail_jpeg(self, width: int = 320) -> bytes | None:
        """The latest frame as a JPEG at most ``width`` pixels wide (``None``: no frame yet)."""
        with self._cond:
            held = self._frame
            cached = self._thumb
        if held is None:
            return None
        if cached is not None and cached[0] == id(held[1]):
            return cached[1]
        import cv2
        import numpy as np

        frame = held[1]
        rgb = frame.rgb() if hasattr(frame, "rgb") else np.asarray(frame)
        h, w = rgb.shape[:2]
        if w > width:
            rgb = cv2.resize(rgb, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 80])
        data = jpeg.tobytes() if ok else None
        with self._cond:
            self._thumb = (id(frame), data)
        return data
