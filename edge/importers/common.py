"""Pieces shared by the importers: reading image files, and writing one pass safely."""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from edge.errors import InputDataError, PassError
from edge.routes import check_name

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".tif", ".tiff")


def natural_key(path: Path) -> list:
    """Sort key ordering ``img2.png`` before ``img10.png``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def list_images(folder: Path) -> list[Path]:
    """Image files directly in ``folder``, in natural order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputDataError(f"{folder}: image folder not found")
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if not files:
        raise InputDataError(
            f"{folder}: no image files ({', '.join(IMAGE_SUFFIXES)}) in it; check the folder"
        )
    return sorted(files, key=natural_key)


def load_frame(path: Path) -> bytes | np.ndarray:
    """A frame file as the writer takes it: JPEG bytes unchanged, other formats as RGB."""
    import cv2

    from edge.passes.codec import jpeg_size

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputDataError(f"{path}: cannot read it ({exc.strerror})") from None
    if not data:
        raise InputDataError(f"{path}: the image file is empty (0 bytes); copy it again or "
                             "remove it from the folder")
    if jpeg_size(data) is not None:
        return data
    try:
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error:
        bgr = None
    if bgr is None:
        raise InputDataError(f"{path}: not a readable image file ({len(data)} bytes that "
                             "decode as no image); copy it again or remove it from the folder")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def warn(message: str) -> None:
    """An importer's warning, on standard error: ``edge: warning: <message>``."""
    import sys

    print(f"edge: warning: {message}", file=sys.stderr, flush=True)


def check_order(positions: np.ndarray, where, what: str, unit: str, strict: bool = False,
                warn=warn) -> int:
    """Warn where the ground truth ``positions`` go backwards; with ``strict``, refuse them.

    ``where(i)`` names row ``i`` (a file and line).  A pass's positions along
    its route normally never decrease: a decrease is a walker stepping back,
    or rows out of order or mistyped.  Returns the number of decreases.
    """
    positions = np.asarray(positions, np.float64)
    back = np.flatnonzero(np.diff(positions) < 0) + 1
    if not len(back):
        return 0
    i = int(back[0])
    unit = f" {unit}" if unit else ""
    places = "1 place" if len(back) == 1 else f"{len(back)} places"
    message = (f"{what}: the ground-truth position goes backwards at {places}, "
               f"first at {where(i)} ({positions[i]:g}{unit} after {positions[i - 1]:g}{unit})")
    if strict:
        raise InputDataError(f"{message}; correct the ground truth (rows out of order or "
                             "mistyped?), or import without --strict to keep it as it is")
    warn(f"{message}; imported as given (--strict refuses such ground truth)")
    return len(back)


def check_pass_name(what: str, value: str, advice: str) -> str:
    """``value`` if it is a safe route or pass name (:func:`edge.routes.check_name`)."""
    return check_name(what, value, advice)


def write_pass(path: Path, meta: dict, frames: Iterable[tuple[object, float, float, str]],
               positions: np.ndarray | None, *,
               wheel: tuple[np.ndarray, np.ndarray] | None = None, total: int | None = None,
               jpeg_quality: int = 95, desc: str = "import") -> Path:
    """Write one pass from ``frames`` = ``(payload, t_mono, t_wall, source)``; return its path.

    ``source`` names where the frame came from (a file, ``video.avi frame 12``)
    and prefixes any error about that frame.

    ``positions`` (``(N,)``, in ``meta["position_unit"]``) become its ground
    truth.  ``wheel`` = ``(t (M,), ticks (M,))`` is logged as the pass's wheel
    log; without ``positions``, ground truth is derived from it
    (``meta["metres_per_tick"]``).  Importing is re-runnable, so the pass is written without fsyncs;
    if anything fails midway the partial pass directory is removed.
    """
    from edge.passes import PassWriter
    from edge.progress import progress

    path = Path(path)
    if path.exists():
        raise PassError(f"{path} already exists; delete it or choose another --out")
    try:
        with PassWriter(path, meta, jpeg_quality=jpeg_quality, commit_frames=200,
                        commit_interval=5.0, durable=False) as writer:
            for payload, t_mono, t_wall, source in progress(frames, total=total, desc=desc,
                                                            unit="frame"):
                try:
                    writer.add_frame(payload, t_mono, t_wall)
                except InputDataError as exc:
                    raise InputDataError(f"{source}: {exc}") from None
            if positions is not None:
                writer.set_positions(positions)
            if wheel is not None:
                for t, ticks in zip(*wheel, strict=True):
                    writer.add_wheel(float(t), int(ticks))
    except BaseException:
        shutil.rmtree(path, ignore_errors=True)
        raise
    return path


def check_fps(fps: float) -> float:
    """A nominal frame rate for synthesized timestamps (> 0)."""
    from edge.errors import ConfigError

    if not (isinstance(fps, int | float) and np.isfinite(fps) and fps > 0):
        raise ConfigError(f"fps={fps!r}: expected a positive frame rate")
    return float(fps)
