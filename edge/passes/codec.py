"""JPEG and thumbnail coding for passes.

- :func:`jpeg_size` reads a JPEG's width and height from its SOF marker
  without decoding it.
- :func:`thumbnail_from_jpeg` makes the ``(117, 208, 3)`` thumbnail of a
  JPEG by decoding it at a reduced scale (libjpeg's DCT scaling, 1/2, 1/4 or
  1/8, picked so the decoded image is still at least 208 x 117) and then
  area-resizing with :func:`edge.frames.to_thumbnail`.  For a 1280 x 720
  frame that decodes at 320 x 180, several times cheaper than a full decode.
- Thumbnails are stored ``raw`` (RGB rows, 73,008 bytes) or as ``png``
  (zlib level 1 with the RLE strategy: on camera-like thumbnails about as
  small as full deflate, and the fastest of the zlib strategies; see
  ``tools/bench/bench_passes.py``).
"""

from __future__ import annotations

import numpy as np

from edge.frames import THUMB_H, THUMB_SHAPE, THUMB_W

THUMB_BYTES = THUMB_H * THUMB_W * 3

_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` of JPEG ``data`` from its SOF marker, or ``None`` if not a JPEG."""
    n = len(data)
    if n < 4 or data[0] != 0xFF or data[1] != 0xD8:
        return None
    i = 2
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        seg = (data[i + 2] << 8) | data[i + 3]
        if marker in _SOF:
            if i + 9 > n:
                return None
            height = (data[i + 5] << 8) | data[i + 6]
            width = (data[i + 7] << 8) | data[i + 8]
            return (width, height) if width and height else None
        if marker == 0xD9 or seg < 2:
            return None
        i += 2 + seg
    return None


def decode_jpeg(data: bytes, reduce: int = 1) -> np.ndarray | None:
    """Decode JPEG ``data`` to ``(H/reduce, W/reduce, 3) uint8`` RGB; ``None`` if it does not decode."""
    import cv2

    flag = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
            8: cv2.IMREAD_REDUCED_COLOR_8}[reduce]
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if bgr is None or bgr.ndim != 3:
        return None
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """Encode ``(H, W, 3) uint8`` RGB as baseline JPEG of ``quality`` (1..100)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
        raise ValueError("OpenCV could not encode the frame as JPEG")
    return buf.tobytes()


def reduction_for(width: int, height: int) -> int:
    """Largest libjpeg scale divisor (1, 2, 4, 8) keeping the image >= 208 x 117."""
    for k in (8, 4, 2):
        if width // k >= THUMB_W and height // k >= THUMB_H:
            return k
    return 1


def thumbnail_from_jpeg(data: bytes, size: tuple[int, int]) -> np.ndarray | None:
    """The ``(117, 208, 3) uint8`` thumbnail of a JPEG of ``size`` = (width, height); ``None`` if corrupt."""
    from edge.frames import to_thumbnail

    rgb = decode_jpeg(data, reduction_for(*size))
    return None if rgb is None else to_thumbnail(rgb)


def encode_thumbnail(thumb: np.ndarray, codec: str) -> bytes:
    """Bytes of a ``(117, 208, 3) uint8`` thumbnail in ``codec`` (``raw`` or ``png``)."""
    if codec == "raw":
        return np.ascontiguousarray(thumb, dtype=np.uint8).tobytes()
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(thumb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_PNG_COMPRESSION, 1,
                            cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE])
    if not ok:  # pragma: no cover
        raise ValueError("OpenCV could not encode the thumbnail as PNG")
    return buf.tobytes()


def decode_thumbnail(data: bytes, codec: str) -> np.ndarray | None:
    """Inverse of :func:`encode_thumbnail`; ``None`` when the bytes are not a thumbnail."""
    if codec == "raw":
        if len(data) != THUMB_BYTES:
            return None
        return np.frombuffer(data, np.uint8).reshape(THUMB_SHAPE).copy()
    import cv2

    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None or bgr.shape != THUMB_SHAPE:
        return None
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
