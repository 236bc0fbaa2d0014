"""The dense grid and the 17 pooling lobes shared by SF_GABOR, ST_GABOR and ST_GAUSS.

A lobe-pooled descriptor convolves each of its ``C`` orientation channels
with each of the 17 lobes (11 x 11 kernels) and samples the results on a
dense grid; the descriptor of grid point ``p`` is ``d[l * C + c]``, the
response of channel ``c`` pooled by lobe ``l`` (lobe-major), L2-normalised.

Grid
----
Stride 3 px; a 1-based coordinate ``p`` is kept when
``border < p < size - border`` (docs/METHOD.md, "Frames").  In 0-based
coordinates ``q = p - 1``: ``q % stride == 0`` and
``border <= q <= size - border - 2``.  On 208 x 117 this gives 65 x 35 = 2275
points with border 6 (SF_GABOR) and 63 x 33 = 2079 with border 9 (ST_*).
Points are listed row-major: all columns of the first grid row, then the
next row.

Lobes
-----
Built on a ``220 x 220`` grid with coordinates ``x, y = linspace(-1, 1, 220)``
(``x`` along columns, ``y`` along rows, i.e. pointing *down* the image),
``r = sqrt(x^2 + y^2)``, ``theta = atan2(y, x)``:

- lobe 0 (centre): ``exp(-20 * log((1.4143 - r) / 1.41)^4)``;
- lobes ``1 + 8 * n + m`` (``n = 0, 1`` for ``rho = 0.45, 0.6``; ``m = 0..7``
  for the direction ``theta_m = m * 45`` degrees):
  ``exp(-4 * log(r / rho)^4) * exp(-0.4 * |dtheta|^4)``, ``dtheta`` the
  angle difference wrapped to ``(-pi, pi]``;

each resized to ``11 x 11`` with a bilinear filter and L1-normalised.

Departures from the paper and the reference
-------------------------------------------
- ``form="reference"`` (default) uses the reference's 4th powers; the paper's
  Eq. (2), ``exp(-4 [log(r^2 / d^2)]^2 - 0.4 |dtheta|)``, is ``form="paper"``
  (its centre lobe has no formula; both forms use the reference's).
- The resize is the antialiased bilinear filter of MATLAB's ``imresize``
  (a triangle kernel stretched by the 20x reduction, mirrored at the
  edges), which we take to be what "resized bilinearly" means;
  ``antialias=False`` samples bilinearly without prefiltering (OpenCV's
  ``INTER_LINEAR``).
- Pooling is a true convolution, as the paper's ``G * Phi``: the lobe of
  direction ``theta_m`` therefore gathers the channel from the opposite side,
  ``theta_m + 180`` degrees, of the grid point.

What the three methods share
----------------------------
- Output ``(N, 17 * C) float32`` with ``N = n(H) * n(W)``,
  ``n(S) = floor((S - border - 2) / stride) - ceil(border / stride) + 1``
  (:func:`grid_axis`), row-major over the grid (the reference's MATLAB order
  would be column-major; it does not matter to bag-of-words encodings).
- Departures from the paper: lobes with the reference's 4th powers
  (``form="paper"`` gives Eq. 2); flat patches (``||d|| < eps``) give
  all-zero descriptors instead of a division by zero (:func:`normalise_rows`).

References
----------
Rivera-Rubio, Alexiou, Bharath, "Appearance-based indoor localization: a
comparison of patch descriptor performance", Pattern Recognition Letters
(2015), Eq. (1)-(2) and Fig. 3.
"""

from __future__ import annotations

import functools

import numpy as np

from edge.errors import ConfigError, InputDataError

N_LOBES = 17
LOBE_SIZE = 11
LOBE_GRID = 220
RHOS = (0.45, 0.6)
N_DIRECTIONS = 8
ALPHA = 4.0
BETA = 0.4
LOBE_FORMS = ("reference", "paper")


# ---------------------------------------------------------------- the grid
def grid_axis(size: int, border: int, stride: int = 3) -> np.ndarray:
    """0-based grid coordinates along one axis of length ``size``.

    Returns
    -------
    ``(n,) int64``: ``q`` with ``q % stride == 0`` and ``border <= q <= size - border - 2``,
        ``n = (size - border - 2) // stride - ceil(border / stride) + 1``.
    """
    if int(stride) < 1:
        raise ConfigError(f"grid stride {stride!r} must be a positive integer number of pixels")
    if int(border) < 0:
        raise ConfigError(f"grid border {border!r} must be >= 0 pixels")
    stride, border = int(stride), int(border)
    first = -(-border // stride) * stride
    q = np.arange(first, size - border - 1, stride, dtype=np.int64)
    if q.size == 0:
        raise ConfigError(
            f"a dense grid with border {border} and stride {stride} has no point on an axis "
            f"of {size} pixels; use a smaller border or a larger frame"
        )
    return q


def grid_shape(height: int, width: int, border: int, stride: int = 3) -> tuple[int, int]:
    """``(rows, cols)`` of the dense grid; ``N = rows * cols``."""
    return grid_axis(height, border, stride).size, grid_axis(width, border, stride).size


def dense_grid(height: int, width: int, border: int, stride: int = 3) -> np.ndarray:
    """``(N, 2) int64`` (row, col) of the grid points, row-major, 0-based."""
    rows = grid_axis(height, border, stride)
    cols = grid_axis(width, border, stride)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return np.stack([rr.ravel(), cc.ravel()], axis=1)


def grid_points(height: int = 117, width: int = 208, *, border: int, stride: int,
                **_ignored) -> np.ndarray:
    """:func:`dense_grid` as a lobe method's ``grid_points``: takes (and ignores) the
    method's other ``describe`` parameters too, so one parameter set serves both."""
    return dense_grid(height, width, border, stride)


def symmetric_indices(n: int, start: int, stop: int) -> np.ndarray:
    """Indices ``start..stop-1`` folded into ``0..n-1`` by symmetric reflection.

    The edge sample is repeated (MATLAB's ``'symmetric'``, OpenCV's
    ``BORDER_REFLECT``, NumPy's ``np.pad(mode="symmetric")``): for ``n = 4``,
    ``-2, -1, 0, ..., 3, 4, 5`` map to ``1, 0, 0, ..., 3, 3, 2``.  Works for
    any distance outside the range (the reflection repeats with period ``2 n``).
    """
    if n < 1:
        raise ConfigError(f"cannot index an axis of length {n}")
    j = np.mod(np.arange(start, stop, dtype=np.int64), 2 * n)
    return np.where(j >= n, 2 * n - 1 - j, j)


# ---------------------------------------------------------------- the lobes
def _resize_matrix(n_in: int, n_out: int, antialias: bool) -> np.ndarray:
    """``(n_out, n_in)`` weights of a 1-D bilinear resize (MATLAB ``imresize`` geometry)."""
    scale = n_out / n_in
    stretch = scale if (antialias and scale < 1) else 1.0
    width = 2.0 / stretch
    u = np.arange(1, n_out + 1) / scale + 0.5 * (1 - 1 / scale)  # 1-based input coordinate
    left = np.floor(u - width / 2)
    taps = int(np.ceil(width)) + 2
    ind = left[:, None] + np.arange(taps)[None, :]
    w = stretch * np.maximum(0.0, 1.0 - np.abs(stretch * (u[:, None] - ind)))
    w /= w.sum(axis=1, keepdims=True)
    cols = np.mod(ind.astype(np.int64) - 1, 2 * n_in)  # mirror outside 1..n_in, as imresize
    cols = np.where(cols >= n_in, 2 * n_in - 1 - cols, cols)
    out = np.zeros((n_out, n_in))
    np.add.at(out, (np.repeat(np.arange(n_out), taps), cols.ravel()), w.ravel())
    return out


def pooling_lobes(
    size: int = LOBE_SIZE, grid: int = LOBE_GRID, form: str = "reference", antialias: bool = True
) -> np.ndarray:
    """The 17 pooling lobes, each L1-normalised.

    Parameters
    ----------
    size : side of each lobe in pixels (11).
    grid : side of the fine grid the lobes are built on before resizing (220).
    form : ``"reference"`` (4th powers) or ``"paper"`` (Eq. 2); see the module docstring.
    antialias : prefilter when shrinking, as MATLAB's ``imresize`` does.

    Returns
    -------
    ``(17, size, size) float64``, non-negative, each summing to 1; lobe 0 is the
        centre, lobe ``1 + 8 n + m`` the ring ``rho = (0.45, 0.6)[n]`` at
        ``m * 45`` degrees (``y`` pointing down the image).
    """
    return _pooling_lobes(int(size), int(grid), form, bool(antialias)).copy()


@functools.lru_cache(maxsize=8)
def _pooling_lobes(size: int, grid: int, form: str, antialias: bool) -> np.ndarray:
    if form not in LOBE_FORMS:
        raise ConfigError(f"lobe form {form!r} is unknown; choose one of {', '.join(LOBE_FORMS)}")
    if size < 1 or grid < size:
        raise ConfigError(f"lobe size {size} and grid {grid} need 1 <= size <= grid")
    c = np.linspace(-1.0, 1.0, grid)
    y, x = np.meshgrid(c, c, indexing="ij")
    r = np.hypot(x, y)
    theta = np.arctan2(y, x)
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = np.exp(-20.0 * np.log(np.clip(1.4143 - r, 1e-300, None) / 1.41) ** 4)
        fine = [centre]
        for rho in RHOS:
            for m in range(N_DIRECTIONS):
                dtheta = np.angle(np.exp(1j * (theta - m * np.pi / 4)))
                if form == "reference":
                    radial = -ALPHA * np.log(r / rho) ** 4
                    angular = -BETA * np.abs(dtheta) ** 4
                else:
                    radial = -ALPHA * np.log(r**2 / rho**2) ** 2
                    angular = -BETA * np.abs(dtheta)
                fine.append(np.exp(radial + angular))
    resize = _resize_matrix(grid, size, antialias)
    lobes = np.stack([resize @ np.nan_to_num(f) @ resize.T for f in fine])
    lobes = np.maximum(lobes, 0.0)
    return lobes / lobes.sum(axis=(1, 2), keepdims=True)


# ---------------------------------------------------------------- pooling
def pool(channels: np.ndarray, lobes: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Convolve every channel with every lobe (symmetric borders) and sample the grid.

    Parameters
    ----------
    channels : ``(C, H, W)`` channel images.
    lobes : ``(L, k, k)`` pooling kernels, ``k`` odd.
    rows, cols : 0-based grid coordinates (:func:`grid_axis`).

    Returns
    -------
    ``(len(rows) * len(cols), L * C) float64``, row-major over the grid,
        lobe-major within a descriptor (``index = lobe * C + channel``).
    """
    from numpy.lib.stride_tricks import sliding_window_view

    n_chan = channels.shape[0]
    k = lobes.shape[-1]
    r = k // 2
    padded = np.pad(np.asarray(channels, np.float64), ((0, 0), (r, r), (r, r)), mode="symmetric")
    windows = sliding_window_view(padded, (k, k), axis=(1, 2))[:, rows][:, :, cols]
    # window index i covers channel offset i - r; convolution weighs it by lobe[r - (i - r)]
    flipped = np.ascontiguousarray(lobes[:, ::-1, ::-1], dtype=np.float64)
    pooled = np.tensordot(windows, flipped, axes=([3, 4], [1, 2]))  # (C, Hg, Wg, L)
    return pooled.transpose(1, 2, 3, 0).reshape(len(rows) * len(cols), lobes.shape[0] * n_chan)


def normalise_rows(d: np.ndarray, eps: float) -> np.ndarray:
    """``d / ||d||_2`` per row as float32; rows with ``||d||_2 < eps`` become all zeros.

    A flat patch (no structure, e.g. a constant or saturated region) has a
    zero descriptor, which has no direction; it is returned as zeros rather
    than as the NaNs of a division by zero (or the noise direction of a
    float32 round-off), so callers can recognise and skip it.
    """
    if not eps > 0:
        raise ConfigError(f"normalisation eps {eps!r} must be > 0")
    d = np.asarray(d, np.float64)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    out = np.divide(d, norm, out=np.zeros_like(d), where=norm >= eps)
    return out.astype(np.float32)


# ---------------------------------------------------------------- the whole descriptor
def lobe_descriptors(frames, method: str, window: int, channels, *, border: int, stride: int,
                     eps: float, lobe_form: str) -> np.ndarray:
    """The descriptors of the lobe-pooled ``method`` (its name, for messages).

    ``frames`` ``(window, H, W, 3) uint8`` are checked, turned grey
    (``(WINDOW, H, W)`` float64, :func:`edge.frames.to_grey`) and given to
    ``channels``, which returns the ``(C, H, W)`` channels of the encoded
    frame; these are pooled by the 17 lobes on the dense grid and the rows
    L2-normalised (:func:`normalise_rows`).  Returns ``(N, 17 * C) float32``.
    """
    from edge.frames import to_grey

    frames = check_frames(frames, window, method)
    rows = grid_axis(frames.shape[1], border, stride)
    cols = grid_axis(frames.shape[2], border, stride)
    grey = to_grey(frames).astype(np.float64)
    return normalise_rows(pool(channels(grey), pooling_lobes(form=lobe_form), rows, cols), eps)


# ---------------------------------------------------------------- input checks
def check_frames(frames, window: int, method: str) -> np.ndarray:
    """Validate ``frames`` as ``(window, H, W, 3) uint8`` RGB and return it as an array."""
    if not isinstance(frames, np.ndarray):
        raise InputDataError(
            f"{method} frames must be a NumPy array (window, height, width, 3) uint8, "
            f"got {type(frames).__name__}"
        )
    if frames.ndim != 4 or frames.shape[0] != window or frames.shape[3] != 3:
        raise InputDataError(
            f"{method} frames have shape {frames.shape}; expected ({window}, height, width, 3) "
            f"RGB (use edge.descriptors.temporal.pad_window to cut a window from a pass)"
        )
    if frames.dtype != np.uint8:
        raise InputDataError(
            f"{method} frames have dtype {frames.dtype}; expected uint8 RGB (0..255)"
        )
    return frames
