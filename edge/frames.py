"""Frame conventions shared by every stage.

Images in the library are RGB ``uint8`` arrays of shape ``(H, W, 3)``
(cameras that deliver BGR, like OpenCV's, convert at their boundary).  The
pipeline works on *thumbnails* of ``THUMB_W x THUMB_H`` = 208 x 117 pixels,
the frame size of every experiment in the paper.
"""

from __future__ import annotations

import numpy as np

THUMB_W = 208
THUMB_H = 117
THUMB_SHAPE = (THUMB_H, THUMB_W, 3)

#: ITU-R 601 luma weights for R, G, B (docs/METHOD.md, "Frames").
LUMA_WEIGHTS = (0.2989, 0.5870, 0.1140)


def to_thumbnail(rgb: np.ndarray) -> np.ndarray:
    """Resize an RGB image ``(H, W, 3) uint8`` to the pipeline's ``(117, 208, 3) uint8``.

    Uses area interpolation, which is the right filter for downsampling.
    """
    import cv2

    if rgb.shape[:2] == (THUMB_H, THUMB_W):
        return np.ascontiguousarray(rgb)
    return cv2.resize(rgb, (THUMB_W, THUMB_H), interpolation=cv2.INTER_AREA)


def to_grey(rgb: np.ndarray) -> np.ndarray:
    """ITU-R 601 luma of RGB frames, rounded to integers 0..255, as float32.

    Parameters
    ----------
    rgb : ``(..., H, W, 3) uint8`` RGB frames.

    Returns
    -------
    ``(..., H, W) float32`` with integer values in 0..255.
    """
    r, g, b = LUMA_WEIGHTS
    x = rgb.astype(np.float32)
    grey = r * x[..., 0] + g * x[..., 1] + b * x[..., 2]
    return np.round(grey).astype(np.float32)


def read_rgb(path) -> np.ndarray | None:
    """The image file ``path`` (JPEG, PNG, ... as OpenCV reads them) as ``(H, W, 3) uint8`` RGB,
    or ``None`` when it does not decode (the caller names the file in its error)."""
    import cv2

    try:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    except cv2.error:
        return None
    return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
