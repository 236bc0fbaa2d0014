"""Dense SIFT with VLFeat's ``vl_dsift`` geometry, in NumPy.

The reference system smooths the greyscale frame with a Gaussian
(``vl_imsmooth``, sigma 1.2) and runs VLFeat's dense SIFT with step 3 and bin
size 3 (4 x 4 spatial bins x 8 orientations) and its Gaussian window, then
L2-normalises each float descriptor.  This module computes the same numbers
without VLFeat; :mod:`edge.graphs.desc_dsift` computes them again as an ONNX
graph, and ``tests/test_descriptors_dsift.py`` checks both against VLFeat.
"""

from __future__ import annotations

import math

import numpy as np

from edge.descriptors import gradients as shared
from edge.errors import ConfigError
from edge.frames import THUMB_H, THUMB_W, to_grey

NAME = "dsift"
ALIASES = ("sift", "dense_sift")
DIM = 128
WINDOW = 1
#: One frame: nothing to pad (recorded as ``"replicate"``).
TEMPORAL_PAD = "replicate"
#: The grid's step and the spatial bin size, in pixels.
STEP = 3
BIN_SIZE = 3

#: Orientation bins and spatial bins per side (fixed: they define DIM).
N_ORIENT = 8
N_BINS = 4

_FAST_ATAN2_C1 = 0.9675
_FAST_ATAN2_C3 = 0.1821
_EPS_F = float(np.finfo(np.float32).eps)  # VLFeat's VL_EPSILON_F


def check_params(step: int, bin_size: int, smooth: float | None, window_size: float,
                 clip: float | None, min_mass: float = 0.0) -> None:
    """Raise :class:`~edge.errors.ConfigError` naming the first invalid dense SIFT parameter."""
    for name, value in (("step", step), ("bin_size", bin_size)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ConfigError(f"dense SIFT {name} must be a positive integer, got {value!r}")
    if smooth is not None and not (smooth >= 0):
        raise ConfigError(f"dense SIFT smooth must be a sigma >= 0 or None, got {smooth!r}")
    if not window_size > 0:
        raise ConfigError(f"dense SIFT window_size must be > 0 (in bins), got {window_size!r}")
    if clip is not None and not 0 < clip <= 1:
        raise ConfigError(f"dense SIFT clip must be in (0, 1] or None, got {clip!r}")
    if not min_mass >= 0:
        raise ConfigError(f"dense SIFT min_mass must be >= 0, got {min_mass!r}")


def grid_shape(height: int = THUMB_H, width: int = THUMB_W, step: int = STEP,
               bin_size: int = BIN_SIZE) -> tuple[int, int]:
    """``(rows, cols)`` of the descriptor grid: ``(L - bin_size * 3 - 1) // step + 1`` per side."""
    frame = bin_size * (N_BINS - 1) + 1
    what = (f"dense SIFT descriptor ({frame} x {frame} px with bin_size {bin_size}); "
            "use larger frames or a smaller bin size")
    return shared.patch_grid_shape(height, width, step, frame, what)


def grid_points(height: int = THUMB_H, width: int = THUMB_W, step: int = STEP,
                bin_size: int = BIN_SIZE, **_ignored) -> np.ndarray:
    """``(N, 2) float64`` (row, col) descriptor centres, 0-based pixels, row-major order.

    The centre of descriptor (i, j) is ``(step * i + 1.5 * bin_size, step * j + 1.5 * bin_size)``
    (VLFeat's keypoint ``x``, ``y`` swapped into (row, col)).
    """
    rows, cols = grid_shape(height, width, step, bin_size)
    return shared.patch_grid_points(rows, cols, step, bin_size * (N_BINS - 1) + 1)


def gaussian_taps(sigma: float) -> np.ndarray:
    """``vl_imsmooth``'s normalised Gaussian, ``2 * ceil(3 sigma) + 1`` taps, float32."""
    half = int(math.ceil(3.0 * sigma))
    x = np.arange(-half, half + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    return (g / g.sum()).astype(np.float32)


def bin_kernels(bin_size: int = BIN_SIZE, window_size: float = 2.0) -> np.ndarray:
    """``(N_BINS, 2 * bin_size - 1) float32`` 1-D spatial weights of each bin along one axis.

    Row ``b`` is VLFeat's kernel for bin ``b``: the triangular (bilinear) weight
    ``1 - |x| / bin_size`` times the Gaussian window
    ``exp(-((x - delta_b) / (bin_size * window_size))^2 / 2)`` with
    ``delta_b = bin_size * (b - 1.5)``, for ``x = -(bin_size-1) .. bin_size-1``.  It is applied
    as a convolution (``out[c] = sum_x k[x] g[c - x]``) centred on the bin's centre, so the
    pixel ``c - x`` lies ``delta_b - x`` from the descriptor's centre: the Gaussian is the
    descriptor-centred window (sigma = ``window_size`` bins) and the triangle the bilinear
    spatial weight.
    """
    x = np.arange(-(bin_size - 1), bin_size, dtype=np.float64)
    sigma = bin_size * window_size
    rows = []
    for b in range(N_BINS):
        delta = bin_size * (b - 0.5 * (N_BINS - 1))
        rows.append((1.0 - np.abs(x) / bin_size) * np.exp(-0.5 * ((x - delta) / sigma) ** 2))
    return np.asarray(rows, dtype=np.float32)


def fast_atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """VLFeat's ``vl_fast_atan2_f``: a cubic approximation of ``atan2(y, x)``, float32."""
    y = np.asarray(y, np.float32)
    x = np.asarray(x, np.float32)
    ay = np.abs(y) + np.float32(_EPS_F)
    pos = x >= 0
    with np.errstate(divide="ignore", invalid="ignore"):  # the branch not taken may divide by 0
        r = np.where(pos, (x - ay) / (x + ay), (x + ay) / (ay - x)).astype(np.float32)
    base = np.where(pos, np.float32(math.pi / 4), np.float32(3 * math.pi / 4))
    angle = base + (np.float32(_FAST_ATAN2_C3) * r * r - np.float32(_FAST_ATAN2_C1)) * r
    return np.where(y < 0, -angle, angle).astype(np.float32)


def orientation_channels(grey: np.ndarray) -> np.ndarray:
    """``(8, H, W) float32`` gradient magnitude split bilinearly over 8 orientation bins.

    Gradients are central differences (one-sided on the border), the angle is
    ``atan2(d/drow, d/dcol)`` (VLFeat's y axis points down the rows) mapped to
    ``[0, 2 pi)``; bin ``k`` is centred on ``k * 45`` degrees.  Magnitudes whose square is
    below 1e-8 are zero, as in VLFeat (this drops float round-off in flat regions).
    """
    gy, gx = np.gradient(grey.astype(np.float32))
    gx, gy = gx.astype(np.float32), gy.astype(np.float32)
    sq = gx * gx + gy * gy
    mag = np.where(sq < np.float32(1e-8), np.float32(0), np.sqrt(sq))  # as vl_fast_sqrt_f
    angle = fast_atan2(gy, gx)
    angle = np.where(angle < 0, angle + np.float32(2 * math.pi), angle)
    nt = (angle * np.float32(N_ORIENT / (2 * math.pi))).astype(np.float32)
    k = np.arange(N_ORIENT, dtype=np.float32)[:, None, None]
    dist = np.abs(nt[None] - k)
    dist = np.minimum(dist, np.float32(N_ORIENT) - dist)
    return (np.maximum(np.float32(1) - dist, 0) * mag[None]).astype(np.float32)


def _pool_axis(chan: np.ndarray, kernels: np.ndarray, bin_size: int, step: int, n_out: int,
               axis: int) -> np.ndarray:
    """Convolve ``chan`` along ``axis`` with each bin kernel, sampled on the grid.

    Returns ``chan``'s shape with ``axis`` replaced by ``(N_BINS, n_out)``.
    """
    p = bin_size - 1
    pad = [(0, 0)] * chan.ndim
    pad[axis] = (p, p)
    padded = np.pad(chan, pad, mode="edge")
    moved = np.moveaxis(padded, axis, -1)
    taps = 2 * p + 1
    windows = np.lib.stride_tricks.sliding_window_view(moved, taps, axis=-1)
    outs = []
    for b in range(N_BINS):
        # window starting at padded index c (= original c - p) spans c - p .. c + p
        centres = np.arange(n_out) * step + b * bin_size
        outs.append(windows[..., centres, :] @ kernels[b, ::-1])
    out = np.stack(outs, axis=-2)  # (..., N_BINS, n_out)
    return np.moveaxis(out, (-2, -1), (axis, axis + 1))


def describe(frames: np.ndarray, step: int = STEP, bin_size: int = BIN_SIZE,
             smooth: float | None = 1.2, window_size: float = 2.0, clip: float | None = 0.2,
             matlab_cap: bool = True, min_mass: float = 1e-5) -> np.ndarray:
    """Dense SIFT descriptors of the centre frame, VLFeat ``vl_dsift`` geometry.

    Parameters
    ----------
    frames : ``(1, H, W, 3) uint8`` RGB (``WINDOW`` = 1), normally ``(1, 117, 208, 3)``.
    step : grid step in pixels (3).
    bin_size : spatial bin size in pixels (3); the descriptor spans ``3 * bin_size + 1`` px.
    smooth : sigma of the Gaussian smoothing applied first (1.2, as ``vl_imsmooth``, whose
        kernel has ``2 * ceil(3 sigma) + 1`` taps), or None / 0 for none.
    window_size : sigma of the Gaussian window in bins (VLFeat's default 2).
    clip : ``vl_dsift_process`` L2-normalises, clamps at ``clip`` (0.2) and renormalises;
        None skips the clamp.
    matlab_cap : apply ``min(512 v, 255)`` as VLFeat's MATLAB ``vl_dsift`` does before the
        reference's own L2 normalisation (changes only descriptors dominated by three or
        fewer bins, whose clamped values exceed 255 / 512 after renormalising).
    min_mass : descriptors whose contrast (VLFeat's keypoint ``norm``: the raw sum over
        the 128 bins divided by ``(3 * bin_size + 1) ** 2``) is below this are zero.  The
        default 1e-5 only drops patches whose gradients are float round-off or the far tail
        of the smoothing (real structure starts near 1e-4); 0 keeps VLFeat's behaviour.

    Returns
    -------
    ``(N, 128) float32``, ``N = rows * cols`` with
    ``rows = (H - 3 * bin_size - 1) // step + 1`` and ``cols = (W - 3 * bin_size - 1) // step + 1``
    (36 x 67 = 2412 on 208 x 117), row-major over the grid (:func:`grid_points`).  Bin order is
    VLFeat's C layout, ``t + 8 * (bx + 4 * by)``: orientation fastest, then the column bin,
    then the row bin.  Rows have unit L2 norm, except all-zero rows (flat patches), which
    stay zero, and so do rows below ``min_mass``.

    Algorithm
    ---------
    1. Grey = ITU-R 601 luma rounded to 0..255 (:func:`edge.frames.to_grey`).
    2. Separable Gaussian smoothing, edge-replicated border (:func:`gaussian_taps`).
    3. Central-difference gradients; magnitude split linearly between the two nearest
       of 8 orientation bins (:func:`orientation_channels`).
    4. Each orientation channel is convolved with the separable triangular x Gaussian
       kernel of each of the 4 x 4 bins (:func:`bin_kernels`, border replicated) and
       sampled at the bin centres of every descriptor.
    5. L2-normalise, clamp at ``clip``, L2-normalise (as ``vl_dsift_process``), optionally
       ``min(512 v, 255)``, then L2-normalise (as the reference system).

    Departures from VLFeat / the reference
    --------------------------------------
    - The gradient magnitude is an exact square root; VLFeat's ``vl_fast_sqrt_f`` is a
      two-Newton-step approximation (relative error below 1e-5).  VLFeat's ``vl_fast_atan2_f``
      approximation is reproduced exactly.
    - Descriptors are ordered row-major over the grid (as VLFeat's C API on a row-major
      image).  MATLAB's ``vl_dsift`` sees the image transposed and lists them column-major;
      its per-descriptor bin order, after ``vl_dsift_transpose_descriptor``, equals this one.
    - ``min_mass``: VLFeat normalises every descriptor, so those of flat patches are unit
      vectors made of round-off, which no two implementations agree on; here they are zero.
    - Only VLFeat's Gaussian window is implemented (the reference's choice); the flat-window
      approximation is not.
    - Paper: "scale parameter sigma ~ 1"; docs/METHOD.md and the reference: sigma 1.2.

    References
    ----------
    .. [1] D. G. Lowe, "Distinctive image features from scale-invariant keypoints", IJCV 2004.
    .. [2] A. Vedaldi and B. Fulkerson, "VLFeat: an open and portable library of computer
           vision algorithms", 2008 (``vl/dsift.c``).
    .. [3] J. Rivera-Rubio, I. Alexiou, A. A. Bharath, "Appearance-based indoor localization:
           a comparison of patch descriptor performance", Pattern Recognit. Lett. 2015.
    """
    check_params(step, bin_size, smooth, window_size, clip, min_mass)
    frames = shared.check_window(frames, WINDOW, "dense SIFT",
                                 "pass one RGB thumbnail as frames[None]")
    h, w = frames.shape[1:3]
    rows, cols = grid_shape(h, w, step, bin_size)
    grey = to_grey(frames[WINDOW // 2])
    if smooth:
        g = gaussian_taps(smooth)
        p = len(g) // 2
        grey = np.pad(grey, p, mode="edge")
        grey = np.lib.stride_tricks.sliding_window_view(grey, len(g), axis=0) @ g
        grey = np.lib.stride_tricks.sliding_window_view(grey, len(g), axis=1) @ g
        grey = grey.astype(np.float32)
    chans = orientation_channels(grey)  # (8, H, W)
    ker = bin_kernels(bin_size, window_size)
    pooled = _pool_axis(chans, ker, bin_size, step, rows, axis=1)  # (8, 4, rows, W)
    pooled = _pool_axis(pooled, ker, bin_size, step, cols, axis=3)  # (8, 4by, rows, 4bx, cols)
    desc = pooled.transpose(2, 4, 1, 3, 0).reshape(rows * cols, DIM).astype(np.float32)
    if min_mass > 0:
        mass = desc.sum(axis=1, keepdims=True) / np.float32((bin_size * (N_BINS - 1) + 1) ** 2)
        desc = np.where(mass < np.float32(min_mass), np.float32(0), desc)
    desc = shared.l2_normalise(desc, _EPS_F)
    if clip is not None:
        desc = shared.l2_normalise(np.minimum(desc, np.float32(clip)), _EPS_F)
    if matlab_cap:
        desc = np.minimum(np.float32(512) * desc, np.float32(255))
    return shared.l2_normalise(desc, 1e-12)
