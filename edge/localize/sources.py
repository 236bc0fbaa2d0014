"""Frame sources for ``edge localize --camera SPEC``.

:func:`open_source` turns a ``--camera`` value into an iterator of
``(t_mono seconds, (117, 208, 3) uint8 RGB thumbnail)``:

==========================  ==================================================
``/dev/video0``, ``0``      a V4L2 camera through OpenCV; times are the
                            kernel's buffer timestamps (``CAP_PROP_POS_MSEC``,
                            CLOCK_MONOTONIC) where the driver gives them,
                            else the monotonic clock at read
``walk.mp4``                a video file; times from the container
``frames/``                 a folder of ``*.jpg`` / ``*.png`` in name order, at ``fps``
``C1_P03.pass``             a recorded pass's thumbnails and frame times
``synthetic:C2``            a walk along corridor ``C2`` of the synthetic world
                            (``synthetic:C2:P07`` for another pass, ``:seed=N``)
==========================  ==================================================
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from edge.errors import ConfigError, HardwareError
from edge.frames import to_thumbnail

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


def _opencv_frames(cap, name: str, live: bool) -> Iterator[tuple[float, np.ndarray]]:
    import cv2

    start = time.clock_gettime(time.CLOCK_MONOTONIC)
    try:
        while True:
            ok, bgr = cap.read()
            if not ok or bgr is None:
                if live:
                    raise HardwareError(f"camera {name} stopped delivering frames")
                return
            now = time.clock_gettime(time.CLOCK_MONOTONIC)
            pos = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            if live:
                # a V4L2 buffer timestamp is on CLOCK_MONOTONIC; keep it only when plausible
                t = pos if 0 < now - pos < 5.0 else now
            else:
                t = start + pos
            yield t, to_thumbnail(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()


def _folder_frames(folder: Path, fps: float) -> Iterator[tuple[float, np.ndarray]]:
    import cv2

    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ConfigError(f"camera folder {folder} holds no images ({', '.join(IMAGE_SUFFIXES)})")
    start = time.clock_gettime(time.CLOCK_MONOTONIC)
    for i, path in enumerate(files):
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ConfigError(f"image {path} does not decode; remove it from {folder}")
        yield start + i / fps, to_thumbnail(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def _pass_frames(path: Path, chunk: int = 128) -> Iterator[tuple[float, np.ndarray]]:
    from edge.passes import open_pass

    with open_pass(path) as reader:
        times = reader.times()
        for lo in range(0, len(reader), chunk):
            thumbs = reader.thumbnails(np.arange(lo, min(lo + chunk, len(reader))))
            for j, thumb in enumerate(thumbs):
                yield float(times[lo + j]), thumb


def _synthetic_frames(spec: str, fps: float) -> Iterator[tuple[float, np.ndarray]]:
    """``synthetic:C2[:P07][:seed=N]``: render a walk of the synthetic world on the fly."""
    from edge.localize.synthetic import synthetic_walk

    parts = spec.split(":")[1:]
    route = parts[0] if parts and parts[0] else "C1"
    pass_no, seed = 1, 0
    for p in parts[1:]:
        if re.fullmatch(r"P\d+", p):
            pass_no = int(p[1:])
        elif p.startswith("seed="):
            seed = int(p[5:])
        else:
            raise ConfigError(f"camera {spec!r}: unknown part {p!r}; use synthetic:C2[:P07][:seed=N]")
    yield from synthetic_walk(route, pass_no, seed=seed, fps=fps)


def open_source(spec: str, fps: float = 15.0) -> Iterator[tuple[float, np.ndarray]]:
    """Frames of the ``--camera`` value ``spec`` as ``(t_mono, thumbnail)`` pairs."""
    import cv2

    if fps <= 0:
        raise ConfigError(f"--fps must be positive, got {fps}")
    if spec.startswith("synthetic:"):
        return _synthetic_frames(spec, fps)
    live = bool(re.fullmatch(r"\d+|/dev/video\d+", spec))
    if live:
        index = int(spec) if spec.isdigit() else int(spec[len("/dev/video"):])
        cap = cv2.VideoCapture(index, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise HardwareError(
                f"cannot open camera {spec}: no such V4L2 device, or it is busy or not readable "
                f"(is this user in group 'video'?)"
            )
        return _opencv_frames(cap, spec, live=True)
    path = Path(spec)
    if not path.exists():
        raise ConfigError(
            f"camera {spec!r} is neither a device (/dev/videoN), a video file, an image folder, "
            f"a pass (.pass) nor synthetic:ROUTE"
        )
    if path.is_dir():
        if path.suffix == ".pass":
            return _pass_frames(path)
        return _folder_frames(path, fps)
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ConfigError(f"camera file {path} is not a video OpenCV can read")
    return _opencv_frames(cap, str(path), live=False)
