"""Pieces shared by the gradient descriptors: dense SIFT, HOG3D and LW_COLOR.

- The check of a window of frames, ``(WINDOW, H, W, 3) uint8`` RGB.
- The grid of square patches (dense SIFT, HOG3D): patches of ``patch x patch``
  pixels, one every ``step`` pixels from the frame's top-left corner, as many
  as fit, ``(L - patch) // step + 1`` per side; a patch's centre is
  ``(patch - 1) / 2`` from its corner (0-based pixels, row-major order).
- Their L2 normalisation, ``d / (||d||_2 + eps)`` in float32 (an all-zero row
  stays zero).  The lobe-pooled descriptors normalise differently
  (:func:`edge.descriptors.lobes.normalise_rows`).

:mod:`edge.graphs.gradient_ops` holds the same pieces as graph operators.
"""

from __future__ import annotations

import numpy as np

from edge.errors import InputDataError


def check_window(frames, window: int, what: str, advice: str, min_side: int = 0) -> np.ndarray:
    """``frames`` as an array, checked to be ``(window, H, W, 3) uint8`` with ``H, W >= min_side``.

    The InputDataError names the method (``what``), the shape and dtype it
    got, and ends with ``advice``.
    """
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[0] != window or frames.shape[3] != 3 \
            or frames.dtype != np.uint8 or min(frames.shape[1:3]) < min_side:
        sides = f" with H, W >= {min_side}" if min_side else ""
        raise InputDataError(
            f"{what} needs frames of shape ({window}, H, W, 3) uint8{sides}, got "
            f"{frames.shape} {frames.dtype}; {advice}"
        )
    return frames


def patch_grid_shape(height: int, width: int, step: int, patch: int, what: str) -> tuple[int, int]:
    """``(rows, cols)`` of the patch grid on a ``height x width`` frame.

    ``what`` names the patch in the InputDataError raised when not even one
    fits: ``"<kind> (<P> x <P> px with <parameter>); use larger frames or <advice>"``
    follows ``"a H x W frame is smaller than one "``.
    """
    rows, cols = (height - patch) // step + 1, (width - patch) // step + 1
    if rows < 1 or cols < 1:
        raise InputDataError(f"a {height} x {width} frame is smaller than one {what}")
    return rows, cols


def patch_grid_points(rows: int, cols: int, step: int, patch: int) -> np.ndarray:
    """``(rows * cols, 2) float64`` (row, col) patch centres, row-major:
    ``(step * i + (patch - 1) / 2, step * j + (patch - 1) / 2)``."""
    c = (patch - 1) / 2.0
    r, k = np.meshgrid(np.arange(rows) * step + c, np.arange(cols) * step + c, indexing="ij")
    return np.stack([r.ravel(), k.ravel()], axis=1)


def l2_normalise(d: np.ndarray, eps: float) -> np.ndarray:
    """``d / (||d||_2 + eps)`` per row of a float32 ``(N, D)`` array, as float32."""
    norm = np.sqrt(np.sum(d * d, axis=1, keepdims=True, dtype=np.float32))
    return (d / (norm + np.float32(eps))).astype(np.float32)
