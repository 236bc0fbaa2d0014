"""Cutting descriptor windows out of a pass: what happens at its first and last frames.

A space-time descriptor of frame ``i`` reads ``WINDOW`` frames centred on it,
``i - WINDOW // 2 .. i - WINDOW // 2 + WINDOW - 1`` (19 for ST_GABOR, 21 for
ST_GAUSS).  Near the ends of a pass some of them do not exist; they are
filled by folding the index back into the pass:

- ``"symmetric"`` (default): mirror with the edge frame repeated, as the
  spatial borders (MATLAB ``'symmetric'``): for a pass of frames 0..9, a
  5-frame window at 0 is ``1, 0, 0, 1, 2``;
- ``"replicate"``: repeat the edge frame, ``0, 0, 0, 1, 2``.

Encoding every frame of a pass through :func:`pad_window` therefore equals
filtering the whole pass once after padding its frame sequence by
``WINDOW // 2`` frames at each end in that mode (before any temporal filter;
not padding each temporal stage separately).  A live stream (see
``edge.graphs.runtime.StreamEncoder``) encodes frame ``i`` once frame
``i + WINDOW // 2`` has arrived, and uses the same rule at both ends.
"""

from __future__ import annotations

import numpy as np

from edge.descriptors.lobes import symmetric_indices
from edge.errors import ConfigError, InputDataError

PAD_MODES = ("symmetric", "replicate")


#: Not a padding of the device's windows but an evaluation's choice for sparse image
#: sequences (``edge evaluate --window-policy still``): every position of the window is the
#: encoded frame itself, as if the camera had stood still.
STILL = "still"


def window_indices(n_frames: int, index: int, window: int, mode: str = "symmetric") -> np.ndarray:
    """``(window,) int64`` frame indices of the window centred on ``index``.

    The encoded frame is at position ``window // 2``; indices outside
    ``0..n_frames-1`` are folded by ``mode`` (:data:`PAD_MODES`); ``mode``
    :data:`STILL` repeats the encoded frame ``window`` times.
    """
    if mode not in PAD_MODES and mode != STILL:
        raise ConfigError(f"temporal padding mode {mode!r}; choose one of {', '.join(PAD_MODES)}")
    if window < 1:
        raise ConfigError(f"descriptor window {window!r} must be >= 1 frame")
    if n_frames < 1:
        raise InputDataError("cannot cut a descriptor window from a pass with no frames")
    if not 0 <= index < n_frames:
        raise InputDataError(
            f"frame index {index} is outside the pass of {n_frames} frames (0..{n_frames - 1})"
        )
    if mode == STILL:
        return np.full(window, index, dtype=np.int64)
    start = index - window // 2
    if mode == "replicate":
        return np.clip(np.arange(start, start + window, dtype=np.int64), 0, n_frames - 1)
    return symmetric_indices(n_frames, start, start + window)


def pad_window(frames_of_pass, index: int, window: int, mode: str = "symmetric") -> np.ndarray:
    """The ``(window, H, W, 3)`` frames a descriptor of frame ``index`` needs.

    Parameters
    ----------
    frames_of_pass : ``(N, H, W, 3)`` array, or any sequence of ``(H, W, 3)``
        frames (a list, a memory map, ...).
    index : the frame to encode, ``0 <= index < N``.
    window : the method's ``WINDOW``.
    mode : ``"symmetric"`` or ``"replicate"`` (module docstring).

    Returns
    -------
    ``(window, H, W, 3)`` array of the same dtype; frame ``index`` is at ``window // 2``.
    """
    idx = window_indices(len(frames_of_pass), index, window, mode)
    if isinstance(frames_of_pass, np.ndarray):
        return frames_of_pass[idx]
    return np.stack([np.asarray(frames_of_pass[int(i)]) for i in idx])
