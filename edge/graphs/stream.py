"""One encoding per frame of a stream or a pass, edge frames filled in at its ends.

A method with a temporal window of ``W`` frames encodes frame ``i`` from frames
``i - W//2 .. i - W//2 + W - 1`` (the encoded frame is the centre one,
``W // 2``, as in ``edge.descriptors``).  At the ends of a stream the missing
neighbours are filled by the rule of :mod:`edge.descriptors.temporal`
(:func:`window_indices`), which the model records as ``edge.temporal_pad``:
``"replicate"`` repeats the first or last frame (HOG3D, LW_COLOR),
``"symmetric"`` mirrors with the edge frame repeated (ST_GABOR, ST_GAUSS, as
their docstrings give for the reference).  A stream of ``N`` frames always
gives exactly ``N`` encodings, the same online (:class:`StreamEncoder`) and
offline (:func:`encode_frames`, :func:`encode_pass`).  For spatial methods
(``W = 1``) every frame is encoded alone.

With a ring model (an encoder whose ``ring`` is not None, built by
:mod:`edge.graphs.ring_build`) the three keep a :class:`edge.graphs.ring.ChannelRing`:
each window position's channel map is computed once, when its last frame
has arrived, and reused by the next windows (ST_GABOR: one 9-frame map a
frame instead of eleven); the encodings are the whole-window model's up to
float32 rounding, at the ends of a stream too.

Only NumPy and the standard library: this runs on the device.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from edge.descriptors.temporal import window_indices
from edge.errors import InputDataError
from edge.frames import THUMB_SHAPE
from edge.graphs.ring import ChannelRing
from edge.progress import progress

__all__ = ["StreamEncoder", "encode_frames", "encode_pass", "window_indices"]


def _pad(encoder) -> str:
    return getattr(encoder, "temporal_pad", "replicate")


def _ring(encoder) -> ChannelRing | None:
    """A fresh ring for a ring encoder, None for any other."""
    return ChannelRing(encoder) if getattr(encoder, "ring", None) else None


def _check_thumbnail(frame) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.shape != THUMB_SHAPE or frame.dtype != np.uint8:
        raise InputDataError(
            f"stream frames must be thumbnails of shape {THUMB_SHAPE} uint8, got {frame.shape} "
            f"{frame.dtype}; make them with edge.frames.to_thumbnail"
        )
    return frame


class StreamEncoder:
    """Ring buffer over a frame stream: one ``(frame_index, encoding)`` per pushed frame.

    ``push`` returns the encodings that became computable (a window of ``W``
    delays them by ``W - 1 - W//2`` frames); ``flush`` ends the stream, encodes
    the remaining frames with the window filled past the last frame, and resets
    the encoder for a new stream (indices start again at 0).  While pushing,
    only the start of the stream can need filling, so the result does not
    depend on where the stream will end.

    Example::

        stream = StreamEncoder(load_encoder("sf_gabor_ha.onnx"))
        for thumb in camera_thumbnails:
            for index, enc in stream.push(thumb):
                ...
        for index, enc in stream.flush():
            ...
    """

    def __init__(self, encoder) -> None:
        self.encoder = encoder
        self.window = int(encoder.window)
        self._before = self.window // 2
        self._after = self.window - 1 - self._before
        self.mode = _pad(encoder)
        self.ring = _ring(encoder)
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next pushed frame is frame 0."""
        if self.ring is not None:
            self.ring.reset()
        self._buffer: deque = deque(maxlen=self.window)
        self._count = 0  # frames pushed
        self._next = 0  # next frame index to encode

    @property
    def pending(self) -> int:
        """Frames pushed but not yet encoded."""
        return self._count - self._next

    def _encode(self, centre: int) -> tuple[int, np.ndarray]:
        first = self._count - len(self._buffer)  # index of the oldest buffered frame
        idx = window_indices(self._count, centre, self.window, self.mode)
        if self.ring is not None:
            return centre, self.ring.encode(idx, lambda i: self._buffer[i - first])
        frames = np.stack([self._buffer[i - first] for i in idx])
        return centre, self.encoder.encode(frames)

    def push(self, thumbnail) -> list[tuple[int, np.ndarray]]:
        """Add the next ``(117, 208, 3) uint8`` frame; return the encodings now complete."""
        # a copy: cameras often hand out the same buffer, refilled, for every frame
        self._buffer.append(np.array(_check_thumbnail(thumbnail), copy=True))
        self._count += 1
        out = []
        while self._next + self._after <= self._count - 1:
            out.append(self._encode(self._next))
            self._next += 1
        return out

    def flush(self) -> list[tuple[int, np.ndarray]]:
        """End the stream: encode every pending frame, then reset."""
        out = [self._encode(c) for c in range(self._next, self._count)]
        self.reset()
        return out


def encode_frames(encoder, thumbnails, show_progress: bool = True, desc: str = "encoding") -> np.ndarray:
    """Encode every frame of a whole sequence offline.

    Parameters
    ----------
    encoder : an :class:`edge.graphs.runtime.Encoder` (``.window``, ``.dim``, ``.encode``).
    thumbnails : ``(N, 117, 208, 3) uint8``.

    Returns
    -------
    ``(N, E) float32``; row ``i`` encodes frame ``i``, its window filled at the
    sequence's ends by the encoder's ``temporal_pad`` rule.
    """
    thumbs = np.asarray(thumbnails)
    if thumbs.ndim != 4 or thumbs.shape[1:] != THUMB_SHAPE or thumbs.dtype != np.uint8:
        raise InputDataError(
            f"thumbnails must be an (N, {', '.join(map(str, THUMB_SHAPE))}) uint8 array, got "
            f"{thumbs.shape} {thumbs.dtype}"
        )
    n, mode = len(thumbs), _pad(encoder)
    out = np.empty((n, encoder.dim), dtype=np.float32)
    items = range(n)
    if show_progress:
        items = progress(items, total=n, desc=desc, unit="frame")
    ring = _ring(encoder)
    for i in items:
        idx = window_indices(n, i, encoder.window, mode)
        out[i] = encoder.encode(thumbs[idx]) if ring is None else ring.encode(idx, thumbs.__getitem__)
    return out


def encode_pass(encoder, reader, chunk: int = 256, show_progress: bool = True) -> np.ndarray:
    """Encode every frame of a recorded pass, reading thumbnails ``chunk`` frames at a time.

    ``reader`` is a pass reader (``edge.passes.open_pass``) or a pass path.
    Returns ``(N, E) float32``, equal to ``encode_frames(encoder, reader.thumbnails())``.
    """
    if not hasattr(reader, "thumbnails"):
        from edge.passes import open_pass

        reader = open_pass(reader)
    n, mode = len(reader), _pad(encoder)
    out = np.empty((n, encoder.dim), dtype=np.float32)
    label = str(reader.meta.get("pass_id", "pass")) if hasattr(reader, "meta") else "pass"
    ring = _ring(encoder)
    starts = range(0, n, chunk)
    if show_progress:
        starts = progress(starts, total=len(starts), desc=f"encoding {label}", unit="chunk")
    for start in starts:
        stop = min(start + chunk, n)
        windows = [window_indices(n, i, encoder.window, mode) for i in range(start, stop)]
        lo = min(int(w.min()) for w in windows)
        hi = max(int(w.max()) for w in windows)
        thumbs = reader.thumbnails(np.arange(lo, hi + 1))
        for i, w in zip(range(start, stop), windows, strict=True):
            if ring is None:
                out[i] = encoder.encode(thumbs[w - lo])
            else:
                out[i] = ring.encode(w, lambda j, thumbs=thumbs, lo=lo: thumbs[j - lo])
    return out
