"""Graph pieces shared by the SF_GABOR, ST_GABOR and ST_GAUSS graphs.

Each piece appends ONNX nodes to a :class:`~edge.graphs.builder.GraphBuilder`
and mirrors one function of the NumPy reference:

- :func:`grey`: ``edge.frames.to_grey`` with the same float32 operation order
  (so rounding ties break the same way);
- :func:`take`: a span of rows or columns, folded symmetrically where it
  leaves the frame (``Slice`` when it stays inside, ``Gather`` otherwise);
  :func:`axis_plan` says which spans a filter-then-pool stage needs, so the
  graphs compute channels only where the pooled grid points can see them;
- :func:`fir`: ``edge.descriptors.filters.fir_valid`` (same pairing of taps);
- :func:`pool`: the 17-lobe pooling sampled on the grid, as one strided
  ``Conv`` (stride = grid stride) with the lobes as output channels and the
  channels moved to the batch axis, then the lobe-major layout;
- :func:`temporal_sum`, :func:`temporal_fir`: temporal filters as one ``MatMul``;
- :func:`separable`: the rank-1 factors of a 2-D kernel, for two :func:`fir` passes;
- :func:`azimuth_channels`, :func:`elevation_channels`: the ``cos^9``
  orientation channels of ``edge.descriptors.filters``, without trigonometry;
- :func:`normalise`: ``edge.descriptors.lobes.normalise_rows``;
- :func:`finish`: output, metadata, checked model;
- :func:`start` and :func:`pooled`: the beginning (input, grey, span) and the
  end (pooling, normalisation, :func:`finish`) that the three graphs share.
"""

from __future__ import annotations

import json
from typing import NamedTuple

import numpy as np

from edge.descriptors.filters import tap_pairs
from edge.descriptors.lobes import (
    LOBE_SIZE,
    grid_axis,
    grid_shape,
    pooling_lobes,
    symmetric_indices,
)
from edge.frames import LUMA_WEIGHTS


def ints(values) -> np.ndarray:
    """``values`` as an int64 array (for shape, axis and index constants)."""
    return np.asarray(values, dtype=np.int64)


def grey(g, frames: str) -> str:
    """``(T, H, W, 3) uint8`` -> ``(T, H, W) float32`` rounded ITU-R 601 luma."""
    from onnx import TensorProto

    x = g.op("Cast", [frames], to=TensorProto.FLOAT)
    parts = g.op("Split", [x, g.const(ints([1, 1, 1]), "split3")], outputs=3, axis=3)
    # squeeze before the arithmetic: onnxruntime broadcasts slowly over a trailing axis of 1
    r, gr, b = (g.op("Squeeze", [p, g.const(ints([3]), "axis3")]) for p in parts)
    w = [g.const(np.float32(v), "luma") for v in LUMA_WEIGHTS]
    s = g.op("Add", [g.op("Mul", [r, w[0]]), g.op("Mul", [gr, w[1]])])
    s = g.op("Add", [s, g.op("Mul", [b, w[2]])])
    return g.op("Round", [s])


def slice_axis(g, x: str, axis: int, start: int, stop: int) -> str:
    """``x[..., start:stop, ...]`` along ``axis``."""
    return g.op("Slice", [x, g.const(ints([start]), "st"), g.const(ints([stop]), "en"),
                          g.const(ints([axis]), "ax")])


def runs(indices: np.ndarray) -> list[tuple[int, int, int]]:
    """``indices`` as maximal runs of consecutive ascending or descending indices:
    ``[(first, last, step)]``, ``step`` 1 or -1 (1 for a run of one)."""
    out, i, n = [], 0, indices.size
    while i < n:
        j = i
        step = int(indices[i + 1] - indices[i]) if i + 1 < n else 1
        if step in (1, -1):
            while j + 1 < n and indices[j + 1] - indices[j] == step:
                j += 1
        else:
            step = 1
        out.append((int(indices[i]), int(indices[j]), step))
        i = j + 1
    return out


#: Folds of at most this many runs are cut into ``Slice`` s and concatenated; onnxruntime's
#: ``Gather`` along an inner axis moves one element at a time (0.2 ms for a 119 x 211 fold).
MAX_FOLD_RUNS = 6


def take(g, x: str, axis: int, indices: np.ndarray) -> str:
    """``x`` at ``indices`` along ``axis``: one ``Slice`` a run of consecutive indices
    (:func:`runs`; a descending run, as a symmetric fold makes, is a ``Slice`` of step
    -1), concatenated; a ``Gather`` when there are more than :data:`MAX_FOLD_RUNS` runs."""
    indices = ints(indices)
    parts = runs(indices)
    if len(parts) > MAX_FOLD_RUNS:
        return g.op("Gather", [x, g.const(indices, "fold")], axis=axis)
    pieces = []
    for first, last, step in parts:
        if step == 1:
            pieces.append(slice_axis(g, x, axis, first, last + 1))
        else:  # an end before index 0 is written as the most negative index (ONNX Slice)
            end = last - 1 if last > 0 else np.iinfo(np.int64).min
            pieces.append(g.op("Slice", [x, g.const(ints([first]), "st"), g.const(ints([end]), "en"),
                                         g.const(ints([axis]), "ax"), g.const(ints([-1]), "step")]))
    return pieces[0] if len(pieces) == 1 else g.op("Concat", pieces, axis=axis)


def axis_plan(size: int, border: int, stride: int, pool_radius: int, filter_radius: int):
    """Which samples along one axis a filter-then-pool descriptor needs.

    The grid points ``q`` (:func:`~edge.descriptors.lobes.grid_axis`) pool
    channel samples ``q - pool_radius .. q + pool_radius``, folded
    symmetrically into the frame; channels are computed on ``c0..c1`` (the
    folded span's range) from input samples ``c0 - filter_radius ..
    c1 + filter_radius``, folded again.

    Returns
    -------
    ``(input_indices, channel_indices)``: indices into the frame axis for the
        filter's input, and into the computed channel span (``None`` when the
        span is used as it is).
    """
    q = grid_axis(size, border, stride)
    span = symmetric_indices(size, int(q[0]) - pool_radius, int(q[-1]) + pool_radius + 1)
    c0, c1 = int(span.min()), int(span.max())
    inputs = symmetric_indices(size, c0 - filter_radius, c1 + filter_radius + 1)
    rel = span - c0
    chan = None if np.array_equal(rel, np.arange(c1 - c0 + 1)) else rel
    return inputs, chan


def fir(g, x: str, taps: np.ndarray, axis: int, length: int) -> str:
    """Valid 1-D convolution along ``axis`` (output ``length`` samples), as ``fir_valid``."""
    r = len(taps) // 2
    total = None
    for tau, sign, weight in tap_pairs(taps):
        term = slice_axis(g, x, axis, r - tau, r - tau + length)
        if sign != 0:
            other = slice_axis(g, x, axis, r + tau, r + tau + length)
            term = g.op("Add" if sign > 0 else "Sub", [term, other])
        term = g.op("Mul", [term, g.const(np.float32(weight), "tap")])
        total = term if total is None else g.op("Add", [total, term])
    return total


def temporal_sum(g, x: str, taps: np.ndarray) -> str:
    """``sum_t taps[t] x[t]`` over axis 0 of ``(T, ...)`` (a valid FIR with one output), one ``MatMul``."""
    shape = g.op("Shape", [x], start=1)
    flat = g.op("Reshape", [x, g.const(ints([len(taps), -1]), "shape")])
    # convolution: output t = r weighs x[2r - k] by taps[k], i.e. x[t] by taps[::-1][t]
    w = g.const(np.asarray(taps, np.float32)[::-1].reshape(1, -1).copy(), "taps")
    return g.op("Reshape", [g.op("MatMul", [w, flat]), shape])


def temporal_fir(g, x: str, taps: np.ndarray, shape: tuple[int, int, int]) -> str:
    """Valid FIR along axis 0 of ``(T, h, w)`` (``shape``) -> ``(T - 2r, h, w)``, one banded ``MatMul``."""
    t, h, w = shape
    n = len(taps)
    band = np.zeros((t - n + 1, t), np.float32)
    for i in range(t - n + 1):
        band[i, i:i + n] = np.asarray(taps)[::-1]  # output i reads x[i + k] with taps[n - 1 - k]
    flat = g.op("Reshape", [x, g.const(ints([t, h * w]), "shape")])
    out = g.op("MatMul", [g.const(band, "band"), flat])
    return g.op("Reshape", [out, g.const(ints([t - n + 1, h, w]), "shape")])


def separable(kernel: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """``(col, row)`` with ``outer(col, row) == kernel`` (to 1e-12), or None if not rank 1."""
    i, j = np.unravel_index(np.abs(kernel).argmax(), kernel.shape)
    col, row = kernel[:, j] / kernel[i, j], kernel[i, :]
    if np.abs(np.outer(col, row) - kernel).max() > 1e-12 * np.abs(kernel).max():
        return None
    return col, row


def pool(g, channels: str, n_channels: int, lobes: np.ndarray, stride: int,
         chan_rows: np.ndarray | None, chan_cols: np.ndarray | None) -> str:
    """``(C, h, w)`` channels -> ``(N, L * C)`` lobe-pooled grid samples, lobe-major.

    ``chan_rows`` / ``chan_cols`` fold the computed span where the pooling
    reaches past the frame (:func:`axis_plan`).  The pooling is a true
    convolution, so the lobes are flipped for ONNX ``Conv`` (a correlation).
    """
    x = channels
    if chan_rows is not None:
        x = take(g, x, 1, chan_rows)
    if chan_cols is not None:
        x = take(g, x, 2, chan_cols)
    x = g.op("Unsqueeze", [x, g.const(ints([1]), "axis1")])  # (C, 1, h, w)
    k = lobes.shape[-1]
    w = g.const(np.ascontiguousarray(lobes[:, None, ::-1, ::-1], dtype=np.float32), "lobes")
    y = g.op("Conv", [x, w], kernel_shape=[k, k], strides=[stride, stride])  # (C, L, Hg, Wg)
    # (C, L, Hg, Wg) -> (L, C, Hg, Wg) moves whole planes; then one 2-D transpose
    # (ten times faster in onnxruntime than a single 4-D transpose to (Hg, Wg, L, C))
    y = g.op("Transpose", [y], perm=[1, 0, 2, 3])
    y = g.op("Reshape", [y, g.const(ints([lobes.shape[0] * n_channels, -1]), "shape")])
    return g.op("Transpose", [y], perm=[1, 0])


def normalise(g, d: str, eps: float) -> str:
    """Rows divided by their L2 norm; rows with norm < ``eps`` become zeros."""
    from edge.errors import ConfigError

    if not eps > 0:
        raise ConfigError(f"normalisation eps {eps!r} must be > 0")
    norm = g.op("Sqrt", [g.op("ReduceSumSquare", [d], axes=[1], keepdims=1)])
    flat = g.op("Less", [norm, g.const(np.float32(eps), "eps")])
    denom = g.op("Where", [flat, g.const(np.float32(np.inf), "inf"), norm])  # d / inf = 0
    return g.op("Div", [d, denom])


def finish(g, d: str, *, method: str, dim: int, window: int, grid: tuple[int, int],
           params: dict, doc: str):
    """Expose ``d`` as ``descriptors`` ``(rows * cols, dim)`` and return the checked model.

    Metadata: ``method``, ``dim``, ``window``, ``params`` (JSON; exactly the
    keyword arguments of the method's ``describe``, so they can be passed back
    to it) and ``grid`` (JSON ``[rows, cols]``), as the other descriptor graphs.
    """
    from onnx import TensorProto

    g.output(d, "descriptors", TensorProto.FLOAT, [grid[0] * grid[1], dim])
    meta = {
        "method": method,
        "dim": str(dim),
        "window": str(window),
        "params": json.dumps(params, sort_keys=True),
        "grid": json.dumps(list(grid)),
    }
    return g.model(metadata=meta, doc=doc)


# ---------------------------------------------------------------- the shared beginning and end
class Plan(NamedTuple):
    """What :func:`start` worked out for a lobe-pooled graph."""

    grid: tuple[int, int]  #: ``(rows, cols)`` of the dense grid
    lobes: np.ndarray  #: the ``(17, 11, 11)`` pooling lobes
    chan_rows: np.ndarray | None  #: folds of the channel span (:func:`axis_plan`)
    chan_cols: np.ndarray | None
    h: int  #: rows of the channel span (the grey span less the filter's reach)
    w: int  #: its columns


def start(ref, height: int, width: int, *, border: int, stride: int, lobe_form: str,
          filter_radius: int, window: int | None = None):
    """The beginning of the graph of the lobe-pooled method module ``ref``.

    Returns ``(g, x, plan)``: a :class:`~edge.graphs.builder.GraphBuilder`
    with the input ``frames`` ``(ref.WINDOW, height, width, 3) uint8``; ``x``,
    their grey levels ``(WINDOW, plan.h + 2 r, plan.w + 2 r)`` on the span
    the grid's pooling needs, widened by the filter's reach ``r =
    filter_radius`` and folded symmetrically past the frame; and the
    :class:`Plan`.  ``window`` frames instead of ``ref.WINDOW`` make the
    input of a part of the window (the per-frame half of a ring model,
    :mod:`edge.graphs.ring_build`).
    """
    from onnx import TensorProto

    from edge.graphs.builder import GraphBuilder

    grid = grid_shape(height, width, border, stride)
    lobes = pooling_lobes(form=lobe_form)
    in_rows, chan_rows = axis_plan(height, border, stride, LOBE_SIZE // 2, filter_radius)
    in_cols, chan_cols = axis_plan(width, border, stride, LOBE_SIZE // 2, filter_radius)
    g = GraphBuilder(ref.NAME)
    n = ref.WINDOW if window is None else int(window)
    frames = g.input("frames", TensorProto.UINT8, [n, height, width, 3])
    x = grey(g, frames)  # (n, H, W)
    x = take(g, take(g, x, 1, in_rows), 2, in_cols)
    plan = Plan(grid, lobes, chan_rows, chan_cols,
                len(in_rows) - 2 * filter_radius, len(in_cols) - 2 * filter_radius)
    return g, x, plan


def pooled(g, chans: str, ref, plan: Plan, *, stride: int, eps: float, params: dict):
    """The end of the graph: ``(C, h, w)`` channels -> the checked model.

    The lobe pooling (:func:`pool`), the normalisation (:func:`normalise`)
    and :func:`finish` with the module ``ref``'s ``NAME``, ``DIM`` and ``WINDOW``.
    """
    d = pool(g, chans, ref.N_CHANNELS, plan.lobes, stride, plan.chan_rows, plan.chan_cols)
    d = normalise(g, d, eps)
    return finish(g, d, method=ref.NAME, dim=ref.DIM, window=ref.WINDOW, grid=plan.grid,
                  params=params, doc=f"{ref.NAME.upper()} ({ref.__name__})")


# ---------------------------------------------------------------- orientation channels
def unsqueeze(g, x: str, axis: int) -> str:
    return g.op("Unsqueeze", [x, g.const(ints([axis]), "axis")])


def int_power(g, x: str, p: int) -> str:
    """``x ** p`` for an integer ``p >= 1`` by repeated squaring (``Mul`` only)."""
    result, base = None, x
    while p:
        if p & 1:
            result = base if result is None else g.op("Mul", [result, base])
        p >>= 1
        if p:
            base = g.op("Mul", [base, base])
    return result


def _project(g, a: str, b: str, ca: np.ndarray, cb: np.ndarray, shape: tuple[int, int, int]) -> str:
    """``a * ca[k] + b * cb[k]`` for ``k = 0..K-1``: ``(T, h, w)`` pair -> ``(T, K, h, w)``.

    One batched ``MatMul`` of the stacked pair with the ``(K, 2)`` coefficients,
    one pass over memory instead of three.
    """
    t, h, w = shape
    pair = g.op("Concat", [unsqueeze(g, a, 1), unsqueeze(g, b, 1)], axis=1)  # (T, 2, h, w)
    pair = g.op("Reshape", [pair, g.const(ints([t, 2, h * w]), "shape")])
    coef = g.const(np.stack([ca, cb], axis=1).astype(np.float32), "coef")  # (K, 2)
    out = g.op("MatMul", [coef, pair])  # (T, K, h * w)
    return g.op("Reshape", [out, g.const(ints([t, len(ca), h, w]), "shape")])


def _weighted_power(g, u: str, weight: str, power: int) -> str:
    """``u ** power * weight`` (``power >= 2``) as ``u^(power - 1) * (u * weight)``."""
    return g.op("Mul", [int_power(g, u, power - 1), g.op("Mul", [u, weight])])


def azimuth_channels(g, gx: str, gy: str, rho: str, weight: str, shape: tuple[int, int, int],
                     n: int = 8, power: int = 9, undefined: str = "zero") -> list[str]:
    """``(T, h, w)`` inputs (``shape``) -> ``[first, second]``, two ``(T, n / 2, h, w)`` halves.

    Concatenated along axis 1 they are ``filters.azimuth_channels`` (channels
    ``0..n-1``), computed without trigonometry:
    ``cos(az - phi) = (gx cos(phi) + gy sin(phi)) / rho``; the odd power keeps
    the sign, and direction ``phi + 180`` is the negated projection, so only
    ``n / 2`` projections are computed: ``Relu(w u^p)`` then ``Relu(-w u^p)``
    (``w >= 0``).
    """
    half = n // 2
    phi = 2 * np.pi * np.arange(half) / n
    proj = _project(g, gx, gy, np.cos(phi), np.sin(phi), shape)
    rho, weight = unsqueeze(g, rho, 1), unsqueeze(g, weight, 1)
    u = g.op("Div", [proj, g.op("Max", [rho, g.const(np.float32(1e-30), "tiny")])])
    if undefined == "bin0":  # atan2(0, 0) = 0: cos(0 - phi)
        cos_phi = g.const(np.cos(phi).reshape(1, half, 1, 1).astype(np.float32), "cos")
        u = g.op("Where", [g.op("Greater", [rho, g.const(np.float32(0), "zero")]), u, cos_phi])
    v = _weighted_power(g, u, weight, power)
    return [g.op("Relu", [v]), g.op("Relu", [g.op("Neg", [v])])]


def elevation_channels(g, gt: str, rho: str, m: str, shape: tuple[int, int, int], n: int = 5,
                       power: int = 9) -> str:
    """``(T, h, w)`` inputs (``shape``) -> ``(T, n, h, w)``, as ``filters.elevation_channels``.

    ``cos(el - psi) = (gt cos(psi) + rho sin(psi)) / m`` since ``sin(el) = rho / m >= 0``.
    """
    psi = np.pi * np.arange(n) / (n - 1)
    proj = _project(g, gt, rho, np.cos(psi), np.sin(psi), shape)
    m = unsqueeze(g, m, 1)
    q = g.op("Div", [proj, g.op("Max", [m, g.const(np.float32(1e-30), "tiny")])])
    return _weighted_power(g, g.op("Relu", [q]), m, power)


def magnitude(g, *parts: str) -> str:
    """``sqrt(sum(part^2))`` elementwise."""
    total = None
    for p in parts:
        sq = g.op("Mul", [p, p])
        total = sq if total is None else g.op("Add", [total, sq])
    return g.op("Sqrt", [total])
