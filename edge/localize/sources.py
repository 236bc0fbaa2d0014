"""Frame sources for ``edge localize --camera SPEC``.

:func:`open_source` turns a ``--camera`` value into an iterator of
``(t_mono seconds, (117, 208, 3) uint8 RGB thumbnail)``:

==========================  ==================================================
``/dev/video0``, ``0``      a V4L2 camera (:class:`edge.hardware.camera_v4l2.V4L2Camera`:
                            MJPG, kernel buffer timestamps on CLOCK_MONOTONIC,
                            a two-buffer queue so frames are fresh)
``walk.mp4``, ``frames/``   a video file or a folder of images
                            (:class:`edge.hardware.camera_file.FileCamera`;
                            times from the container, ``timestamps.csv`` or ``fps``),
                            as fast as possible or, with ``pace``, in real time
``C1_P03.pass``             a recorded pass's thumbnails and frame times
``synthetic:C2``            a walk along corridor ``C2`` of the synthetic world
                            (``synthetic:C2:P07`` for another pass, ``:seed=N``)
==========================  ==================================================

The cameras are the recorder's own backends (``edge/hardware``), so the
device is opened, timestamped and checked exactly as ``edge record`` does.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from edge.errors import ConfigError
from edge.frames import to_thumbnail


def _camera_frames(camera) -> Iterator[tuple[float, np.ndarray]]:
    """Frames of an :class:`edge.hardware.base.Camera` until its stream ends."""
    with camera:
        while True:
            frame = camera.read()
            if frame is None:
                return
            yield frame.t_mono, to_thumbnail(frame.rgb())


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


def open_source(spec: str, fps: float = 15.0, pace: bool = False,
                size: tuple[int, int] = (640, 480)) -> Iterator[tuple[float, np.ndarray]]:
    """Frames of the ``--camera`` value ``spec`` as ``(t_mono, thumbnail)`` pairs.

    ``fps`` is the rate asked of a camera (and of image folders and synthetic
    walks); ``pace`` plays files in real time; ``size`` is the ``(width,
    height)`` asked of a V4L2 camera (frames are reduced to 208 x 117 anyway).
    """
    if fps <= 0:
        raise ConfigError(f"--fps must be positive, got {fps}")
    if spec.startswith("synthetic:"):
        return _synthetic_frames(spec, fps)
    if re.fullmatch(r"\d+|/dev/\S+", spec):
        from edge.hardware.camera_v4l2 import V4L2Camera

        device = int(spec) if spec.isdigit() else spec
        return _camera_frames(V4L2Camera(device, size[0], size[1], fps))
    path = Path(spec)
    if not path.exists():
        raise ConfigError(
            f"camera {spec!r} is neither a device (/dev/videoN), a video file, an image folder, "
            f"a pass (.pass) nor synthetic:ROUTE"
        )
    if path.is_dir() and path.suffix == ".pass":
        return _pass_frames(path)
    from edge.hardware.camera_file import FileCamera

    return _camera_frames(FileCamera(path, fps, pace=pace))
