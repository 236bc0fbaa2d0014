"""HOG3D: dense histograms of 3-D gradient orientations (Klaeser et al., BMVC 2008).

The paper uses "the dense HOG 3D option from the implementation of the
authors", about 2000 descriptors per frame, 192-d; the reference system has no
code for it.  edge follows Klaeser's description with one configuration that
gives 192 dimensions: a **dodecahedron with half orientation** (6 bins) and
**4 x 4 x 2 cells** (x, y, t), each cell made of 3 x 3 x 3 sub-blocks.

Mean gradients of the sub-blocks come from the integral video of the partial
derivatives (box filters), are projected onto the polyhedron's face normals,
thresholded so that a gradient aligned with a face votes for that face only,
and rescaled to the gradient's magnitude; each cell sums its sub-blocks' votes.
"""

from __future__ import annotations

import math

import numpy as np

from edge.descriptors import gradients as shared
from edge.errors import ConfigError
from edge.frames import THUMB_H, THUMB_W, to_grey

NAME = "hog3d"
ALIASES: tuple[str, ...] = ()
#: Spatial cells per side, temporal cells, sub-blocks per cell side (Klaeser's M, N, S).
XY_CELLS, T_CELLS, SUBBLOCKS = 4, 2, 3
#: Temporal length of one sub-block in frames.
SUBBLOCK_FRAMES = 1
#: Frames of the descriptor's support: T_CELLS * SUBBLOCKS * SUBBLOCK_FRAMES.
SUPPORT_FRAMES = T_CELLS * SUBBLOCKS * SUBBLOCK_FRAMES
N_BINS = 6
DIM = XY_CELLS * XY_CELLS * T_CELLS * N_BINS  # 192
#: The support plus one frame each side for the temporal central difference.
WINDOW = SUPPORT_FRAMES + 2  # 8
#: The edge frame is repeated at a pass's ends.
TEMPORAL_PAD = "replicate"
#: The grid's step and the sub-block side, in pixels.
STEP = 3
SUBBLOCK_SIZE = 2

_PHI = (1.0 + math.sqrt(5.0)) / 2.0
_EPS = 1e-12


def face_axes() -> np.ndarray:
    """``(6, 3) float32`` unit axes (x, y, t) through opposite face centres of a dodecahedron.

    The 12 face centres of a regular dodecahedron are the icosahedron's vertices
    ``(0, +-1, +-phi)``, ``(+-1, +-phi, 0)``, ``(+-phi, 0, +-1)``; half orientation keeps
    one of each opposite pair.
    """
    axes = np.array([(0, 1, _PHI), (0, -1, _PHI), (1, _PHI, 0), (-1, _PHI, 0),
                     (_PHI, 0, 1), (-_PHI, 0, 1)], dtype=np.float64)
    return (axes / np.linalg.norm(axes, axis=1, keepdims=True)).astype(np.float32)


#: Klaeser's threshold t = p_i . p_j of neighbouring faces: 1 / sqrt(5) for a dodecahedron.
THRESHOLD = 1.0 / math.sqrt(5.0)


def check_params(step: int, subblock_size: int) -> None:
    """Raise :class:`~edge.errors.ConfigError` naming an invalid HOG3D parameter."""
    for name, value in (("step", step), ("subblock_size", subblock_size)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ConfigError(f"HOG3D {name} must be a positive integer (pixels), got {value!r}")


def patch_size(subblock_size: int = SUBBLOCK_SIZE) -> int:
    """Side of the descriptor's spatial support in pixels: ``4 cells * 3 * subblock_size``."""
    return XY_CELLS * SUBBLOCKS * subblock_size


def grid_shape(height: int = THUMB_H, width: int = THUMB_W, step: int = STEP,
               subblock_size: int = SUBBLOCK_SIZE) -> tuple[int, int]:
    """``(rows, cols)`` of the dense grid: ``(L - patch_size) // step + 1`` per side."""
    p = patch_size(subblock_size)
    what = (f"HOG3D patch ({p} x {p} px with subblock_size {subblock_size}); "
            "use larger frames or smaller sub-blocks")
    return shared.patch_grid_shape(height, width, step, p, what)


def grid_points(height: int = THUMB_H, width: int = THUMB_W, step: int = STEP,
                subblock_size: int = SUBBLOCK_SIZE, **_ignored) -> np.ndarray:
    """``(N, 2) float64`` (row, col) patch centres, 0-based, row-major:
    ``(step * i + (patch - 1) / 2, step * j + (patch - 1) / 2)``."""
    rows, cols = grid_shape(height, width, step, subblock_size)
    return shared.patch_grid_points(rows, cols, step, patch_size(subblock_size))


def gradients(grey: np.ndarray) -> np.ndarray:
    """``(WINDOW, H, W)`` grey video -> ``(3, SUPPORT_FRAMES, H, W) float32`` (dx, dy, dt).

    Central differences (one-sided on the spatial border) of the support frames
    ``1 .. WINDOW - 2``; ``dt`` uses the frames on either side.
    """
    sup = grey[1:-1]
    dy, dx = np.gradient(sup, axis=(1, 2))
    dt = (grey[2:] - grey[:-2]) / np.float32(2)
    return np.stack([dx, dy, dt]).astype(np.float32)


def subblock_means(grad: np.ndarray, subblock_size: int) -> np.ndarray:
    """Mean gradient of every ``s x s x 1`` cuboid via the integral video.

    ``(3, T, H, W)`` -> ``(3, T, H - s + 1, W - s + 1)``; element ``[:, t, y, x]`` is the mean
    over rows ``y .. y+s-1``, columns ``x .. x+s-1`` of frame ``t`` (8 look-ups per cuboid,
    Klaeser's Eq. for ``g_b``; float64 sums).
    """
    s, f = subblock_size, SUBBLOCK_FRAMES
    c, t, h, w = grad.shape
    iv = np.zeros((c, t + 1, h + 1, w + 1))
    iv[:, 1:, 1:, 1:] = grad.astype(np.float64).cumsum(1).cumsum(2).cumsum(3)

    def at(t0, y0, x0):
        return iv[:, t0:t0 + t + 1 - f, y0:y0 + h + 1 - s, x0:x0 + w + 1 - s]

    box = (at(f, s, s) - at(f, 0, s) - at(f, s, 0) + at(f, 0, 0)
           - at(0, s, s) + at(0, 0, s) + at(0, s, 0) - at(0, 0, 0))
    return (box / (s * s * f)).astype(np.float32)


def quantise(g: np.ndarray) -> np.ndarray:
    """Klaeser's orientation quantisation: ``(3, ...)`` mean gradients -> ``(6, ...)`` votes.

    ``q^ = |P g| / ||g||`` (half orientation), ``q' = max(q^ - t, 0)`` with
    t = :data:`THRESHOLD`, ``q = ||g|| q' / ||q'||``.
    """
    p = face_axes()
    mag = np.sqrt(np.sum(g * g, axis=0, keepdims=True))
    axes = p.reshape(N_BINS, 3, *([1] * (g.ndim - 1)))
    dot = axes[:, 0] * g[0] + axes[:, 1] * g[1] + axes[:, 2] * g[2]  # P g, one axis per row
    proj = np.abs(dot) / (mag + np.float32(_EPS))
    qp = np.maximum(proj - np.float32(THRESHOLD), 0)
    qn = np.sqrt(np.sum(qp * qp, axis=0, keepdims=True))
    return (mag * qp / (qn + np.float32(_EPS))).astype(np.float32)


def describe(frames: np.ndarray, step: int = STEP,
             subblock_size: int = SUBBLOCK_SIZE) -> np.ndarray:
    """Dense HOG3D descriptors of the centre frame of an 8-frame window.

    Parameters
    ----------
    frames : ``(8, H, W, 3) uint8`` RGB, consecutive frames (normally ``(8, 117, 208, 3)``);
        the encoded frame is ``frames[4]``.  The descriptor's support is frames 1..6
        (the encoded frame ``t`` spans ``t - 3 .. t + 2``); frames 0 and 7 only feed the
        temporal derivative.  At the ends of a pass the caller replicates the first or
        last frame to fill the window (:class:`edge.graphs.runtime.StreamEncoder` does).
    step : grid stride in pixels (3).
    subblock_size : sub-block side in pixels (2): cells are ``3 * subblock_size`` = 6 px,
        patches ``4 * 3 * subblock_size`` = 24 px square and 6 frames long.

    Returns
    -------
    ``(N, 192) float32``, ``N = rows * cols``, ``rows = (H - 12 * subblock_size) // step + 1``,
    ``cols = (W - 12 * subblock_size) // step + 1`` (32 x 62 = 1984 on 208 x 117), row-major
    over :func:`grid_points`.  Index ``((cy * 4 + cx) * 2 + ct) * 6 + bin``: cell row, cell
    column, temporal cell, then the orientation axis of :func:`face_axes`.  Rows have unit
    L2 norm (zero for a patch without gradients).

    Algorithm
    ---------
    1. Grey video (ITU-R 601 luma, :func:`edge.frames.to_grey`); partial derivatives by
       central differences (:func:`gradients`).
    2. Integral video of each derivative; mean gradient of every 2 x 2 x 1 cuboid
       (:func:`subblock_means`).
    3. Projection on the 6 dodecahedron axes, threshold, magnitude (:func:`quantise`).
    4. A cell's histogram is the sum of its 3 x 3 x 3 sub-blocks; a patch concatenates its
       4 x 4 x 2 cells; L2 normalisation.

    Departures from Klaeser et al.
    ------------------------------
    - One scale only (their dense sampling adds scales sigma, tau in steps of sqrt 2);
      sampling is the fixed grid above.
    - Temporal sub-blocks are one frame long; the temporal support (6 frames) is centred
      half a frame before the encoded frame, since an 8-frame window has no centre frame.
    - The paper does not fix the derivative filter; edge uses central differences of the
      grey frames.  Only the L2 normalisation is applied (no clipping and renormalising).
    - Colour is dropped (ITU-R 601 grey), like every other grey method of the reference.

    References
    ----------
    .. [1] A. Klaeser, M. Marszalek, C. Schmid, "A spatio-temporal descriptor based on
           3D-gradients", BMVC 2008.
    .. [2] J. Rivera-Rubio, I. Alexiou, A. A. Bharath, "Appearance-based indoor localization:
           a comparison of patch descriptor performance", Pattern Recognit. Lett. 2015.
    """
    check_params(step, subblock_size)
    frames = shared.check_window(frames, WINDOW, "HOG3D", f"pass {WINDOW} consecutive RGB "
                                 "thumbnails (replicate at pass ends)")
    h, w = frames.shape[1:3]
    rows, cols = grid_shape(h, w, step, subblock_size)
    s = subblock_size
    q = quantise(subblock_means(gradients(to_grey(frames)), s))  # (6, T, Hb, Wb)
    hb, wb = q.shape[2:]
    hc, wc = hb - s * (SUBBLOCKS - 1), wb - s * (SUBBLOCKS - 1)
    # a cell sums its 3 x 3 x 3 sub-blocks: first over its frames, then over space
    q = q.reshape(N_BINS, T_CELLS, SUBBLOCKS * SUBBLOCK_FRAMES, hb, wb).sum(axis=2)
    cells = np.zeros((N_BINS, T_CELLS, hc, wc), np.float32)
    for sy in range(SUBBLOCKS):
        for sx in range(SUBBLOCKS):
            cells += q[:, :, s * sy:s * sy + hc, s * sx:s * sx + wc]
    cell = SUBBLOCKS * s
    out = np.empty((rows, cols, XY_CELLS, XY_CELLS, T_CELLS, N_BINS), np.float32)
    for cy in range(XY_CELLS):  # cell (cy, cx) of patch (i, j) starts at
        for cx in range(XY_CELLS):  # (step * i + cy * cell, step * j + cx * cell)
            block = cells[:, :, cy * cell::step, cx * cell::step][:, :, :rows, :cols]
            out[:, :, cy, cx] = block.transpose(2, 3, 1, 0)
    return shared.l2_normalise(out.reshape(rows * cols, DIM), _EPS)
