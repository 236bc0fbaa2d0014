"""One encoding per frame of a stream or a pass, with edge frames replicated.

A method with a temporal window of ``W`` frames encodes frame ``i`` from frames
``i - W//2 .. i - W//2 + W - 1`` (the encoded frame is the centre one,
``W // 2``, as in ``edge.descriptors``).  At the ends of a stream the missing
neighbours are the first or last frame repeated (index clamping,
:func:`window_indices`): a stream of ``N`` frames always gives exactly ``N``
encodings, the same online (:class:`StreamEncoder`) and offline
(:func:`encode_frames`, :func:`encode_pass`).  For spatial methods (``W = 1``)
every frame is encoded alone.

Only NumPy and the standard library: this runs on the device.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from edge.errors import InputDataError
from edge.frames import THUMB_SHAPE
from edge.progress import progress


def window_indices(centre: int, n: int, window: int) -> np.ndarray:
    """Frame indices of the window around ``centre`` in a stream of ``n`` frames.

    ``(window,) int64``: ``centre - window//2 + arange(window)`` clamped to
    ``0 .. n-1`` (edge frames replicated).
    """
    if not 0 <= centre < n:
        raise InputDataError(f"frame index {centre} is outside a stream of {n} frames")
    return np.clip(centre - window // 2 + np.arange(window), 0, n - 1)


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
    the remaining frames with the last frame replicated, and resets the encoder
    for a new stream (indices start again at 0).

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
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next pushed frame is frame 0."""
        self._buffer: deque = deque(maxlen=self.window)
        self._count = 0  # frames pushed
        self._next = 0  # next frame index to encode

    @property
    def pending(self) -> int:
        """Frames pushed but not yet encoded."""
        return self._count - self._next

    def _encode(self, centre: int, last: int) -> tuple[int, np.ndarray]:
        first = self._count - len(self._buffer)  # index of the oldest buffered frame
        idx = np.clip(centre - self._before + np.arange(self.window), 0, last)
        frames = np.stack([self._buffer[i - first] for i in idx])
        return centre, self.encoder.encode(frames)

    def push(self, thumbnail) -> list[tuple[int, np.ndarray]]:
        """Add the next ``(117, 208, 3) uint8`` frame; return the encodings now complete."""
        self._buffer.append(_check_thumbnail(thumbnail))
        self._count += 1
        out = []
        while self._next + self._after <= self._count - 1:
            out.append(self._encode(self._next, self._count - 1))
            self._next += 1
        return out

    def flush(self) -> list[tuple[int, np.ndarray]]:
        """End the stream: encode every pending frame, then reset."""
        out = [self._encode(c, self._count - 1) for c in range(self._next, self._count)]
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
    ``(N, E) float32``; row ``i`` encodes frame ``i`` with its window clamped to the sequence.
    """
    thumbs = np.asarray(thumbnails)
    if thumbs.ndim != 4 or thumbs.shape[1:] != THUMB_SHAPE or thumbs.dtype != np.uint8:
        raise InputDataError(
            f"thumbnails must be an (N, {', '.join(map(str, THUMB_SHAPE))}) uint8 array, got "
            f"{thumbs.shape} {thumbs.dtype}"
        )
    n = len(thumbs)
    out = np.empty((n, encoder.dim), dtype=np.float32)
    items = range(n)
    if show_progress:
        items = progress(items, total=n, desc=desc, unit="frame")
    for i in items:
        out[i] = encoder.encode(thumbs[window_indices(i, n, encoder.window)])
    return out


def encode_pass(encoder, reader, chunk: int = 256, show_progress: bool = True) -> np.ndarray:
    """Encode every frame of a recorded pass, reading thumbnails ``chunk`` frames at a time.

    ``reader`` is a pass reader (``edge.passes.open_pass``) or a pass path.
    Returns ``(N, E) float32``, equal to ``encode_frames(encoder, reader.thumbnails())``.
    """
    if not hasattr(reader, "thumbnails"):
        from edge.passes import open_pass

        reader = open_pass(reader)
    n = len(reader)
    out = np.empty((n, encoder.dim), dtype=np.float32)
    before = encoder.window // 2
    label = str(reader.meta.get("pass_id", "pass")) if hasattr(reader, "meta") else "pass"
    starts = range(0, n, chunk)
    if show_progress:
        starts = progress(starts, total=len(starts), desc=f"encoding {label}", unit="chunk")
    for start in starts:
        stop = min(start + chunk, n)
        lo = max(start - before, 0)
        hi = min(stop - 1 - before + encoder.window - 1, n - 1)
        thumbs = reader.thumbnails(np.arange(lo, hi + 1))
        for i in range(start, stop):
            out[i] = encoder.encode(thumbs[window_indices(i, n, encoder.window) - lo])
    return out
