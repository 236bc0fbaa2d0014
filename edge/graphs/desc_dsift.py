"""Dense SIFT (VLFeat ``vl_dsift`` geometry) as an ONNX graph.

The graph computes :func:`edge.descriptors.dsift.describe` with standard
opset-17 operators only:

1. greyscale (:func:`edge.graphs.gradient_ops.grey`), separable Gaussian smoothing
   (``Pad`` edge + two ``Conv``);
2. central-difference gradients (``Pad`` + ``Slice`` + ``Sub``), VLFeat's fast
   ``atan2`` approximation written with ``Abs``/``Div``/``Where``;
3. bilinear orientation binning as ``Relu(1 - circular |nt - k|) * magnitude``
   against the 8 bin centres (one broadcast over a constant ``(1, 8, 1, 1)``);
4. spatial binning as two strided grouped ``Conv``: along rows with the 4
   triangular x Gaussian kernels of the row bins, then along columns with
   those of the column bins (each kernel placed at its bin's offset inside
   one ``3 * bin_size + 2 * bin_size - 1`` tall/wide filter, stride ``step``);
5. ``Gather`` + 2-D ``Transpose`` into VLFeat's bin order, and the normalisations.

Input ``frames`` ``(1, 117, 208, 3) uint8``; output ``descriptors``
``(N, 128) float32`` with ``N = rows * cols`` as in
:func:`edge.descriptors.dsift.grid_shape` (2412 with the defaults).
"""

from __future__ import annotations

import json
import math

import numpy as np

from edge.descriptors import dsift as ref
from edge.frames import THUMB_H, THUMB_W
from edge.graphs import gradient_ops as ops
from edge.graphs.builder import GraphBuilder


def _fast_atan2(g, y: str, x: str) -> str:
    """VLFeat's ``vl_fast_atan2_f(y, x)``, elementwise, as :func:`ref.fast_atan2`."""
    ay = g.op("Add", [g.op("Abs", [y]), ops.scalar(g, ref._EPS_F)])
    pos = g.op("GreaterOrEqual", [x, ops.scalar(g, 0.0)])
    r_pos = g.op("Div", [g.op("Sub", [x, ay]), g.op("Add", [x, ay])])
    r_neg = g.op("Div", [g.op("Add", [x, ay]), g.op("Sub", [ay, x])])
    r = g.op("Where", [pos, r_pos, r_neg])
    base = g.op("Where", [pos, ops.scalar(g, math.pi / 4), ops.scalar(g, 3 * math.pi / 4)])
    poly = g.op("Sub", [g.op("Mul", [g.op("Mul", [ops.scalar(g, ref._FAST_ATAN2_C3), r]), r]),
                        ops.scalar(g, ref._FAST_ATAN2_C1)])
    angle = g.op("Add", [base, g.op("Mul", [poly, r])])
    neg = g.op("Less", [y, ops.scalar(g, 0.0)])
    return g.op("Where", [neg, g.op("Neg", [angle]), angle])


def _orientation_channels(g, grey: str, height: int, width: int) -> str:
    """``(1, 1, H, W)`` -> ``(1, 8, H, W)`` as :func:`ref.orientation_channels`."""
    gy = ops.central_difference(g, grey, axis=2, length=height)
    gx = ops.central_difference(g, grey, axis=3, length=width)
    sq = g.op("Add", [g.op("Mul", [gx, gx]), g.op("Mul", [gy, gy])])
    small = g.op("Less", [sq, ops.scalar(g, 1e-8)])
    mag = g.op("Where", [small, ops.scalar(g, 0.0), g.op("Sqrt", [sq])])
    angle = _fast_atan2(g, gy, gx)
    wrapped = g.op("Where", [g.op("Less", [angle, ops.scalar(g, 0.0)]),
                             g.op("Add", [angle, ops.scalar(g, 2 * math.pi)]), angle])
    nt = g.op("Mul", [wrapped, ops.scalar(g, ref.N_ORIENT / (2 * math.pi))])
    centres = g.const(np.arange(ref.N_ORIENT, dtype=np.float32).reshape(1, -1, 1, 1), "bins")
    dist = g.op("Abs", [g.op("Sub", [nt, centres])])
    dist = g.op("Min", [dist, g.op("Sub", [ops.scalar(g, float(ref.N_ORIENT)), dist])])
    weight = g.op("Relu", [g.op("Sub", [ops.scalar(g, 1.0), dist])])
    return g.op("Mul", [weight, mag])


def _pool_weights(bin_size: int, window_size: float, groups: int) -> np.ndarray:
    """``(groups * 4, 1, span)`` depthwise taps: bin ``b``'s reversed kernel at ``b * bin_size``."""
    ker = ref.bin_kernels(bin_size, window_size)
    taps = ker.shape[1]
    span = (ref.N_BINS - 1) * bin_size + taps
    w = np.zeros((ref.N_BINS, span), np.float32)
    for b in range(ref.N_BINS):
        w[b, b * bin_size:b * bin_size + taps] = ker[b, ::-1]  # Conv correlates: reverse
    return np.tile(w, (groups, 1)).reshape(groups * ref.N_BINS, 1, span)


def build(step: int = ref.STEP, bin_size: int = ref.BIN_SIZE, smooth: float | None = 1.2,
          window_size: float = 2.0, clip: float | None = 0.2, matlab_cap: bool = True,
          min_mass: float = 1e-5):
    """The dense SIFT graph; parameters as :func:`edge.descriptors.dsift.describe`.

    Returns
    -------
    ``onnx.ModelProto`` with input ``frames`` ``(1, 117, 208, 3) uint8`` and output
    ``descriptors`` ``(rows * cols, 128) float32``; metadata ``method`` = ``dsift``,
    ``dim``, ``window``, ``params`` (JSON) and ``grid`` (``[rows, cols]``).
    """
    from onnx import TensorProto

    ref.check_params(step, bin_size, smooth, window_size, clip, min_mass)
    h, w = THUMB_H, THUMB_W
    rows, cols = ref.grid_shape(h, w, step, bin_size)
    g = GraphBuilder("dsift")
    frames = g.input("frames", TensorProto.UINT8, [ref.WINDOW, h, w, 3])
    x = ops.grey(g, frames)
    if smooth:
        x = ops.separable_smooth(g, x, ref.gaussian_taps(smooth))
    chans = _orientation_channels(g, x, h, w)

    p = bin_size - 1
    n_t, n_b = ref.N_ORIENT, ref.N_BINS
    wy = _pool_weights(bin_size, window_size, n_t)
    wy = g.const(wy.reshape(n_t * n_b, 1, -1, 1), "pool_rows")
    y = g.op("Conv", [ops.pad_edge(g, chans, p, p, 0, 0), wy], group=n_t, strides=[step, 1])
    wx = _pool_weights(bin_size, window_size, n_t * n_b)
    wx = g.const(wx.reshape(n_t * n_b * n_b, 1, 1, -1), "pool_cols")
    y = g.op("Conv", [ops.pad_edge(g, y, 0, 0, p, p), wx], group=n_t * n_b, strides=[1, step])
    # channels are (t, by, bx); VLFeat's order is t + 8 * (bx + 4 * by)
    d = ops.channels_to_rows(g, y, (n_t, n_b, n_b), (1, 2, 0), rows * cols)
    if min_mass > 0:
        area = float((bin_size * (n_b - 1) + 1) ** 2)
        mass = g.op("Div", [g.op("ReduceSum", [d, ops.ints(g, [1])], keepdims=1),
                            ops.scalar(g, area)])
        low = g.op("Less", [mass, ops.scalar(g, min_mass)])
        d = g.op("Where", [low, ops.scalar(g, 0.0), d])

    d = ops.l2_normalise(g, d, ref._EPS_F)
    if clip is not None:
        d = ops.l2_normalise(g, g.op("Min", [d, ops.scalar(g, clip)]), ref._EPS_F)
    if matlab_cap:
        d = g.op("Min", [g.op("Mul", [d, ops.scalar(g, 512.0)]), ops.scalar(g, 255.0)])
    d = ops.l2_normalise(g, d, 1e-12)
    g.output(d, "descriptors", TensorProto.FLOAT, [rows * cols, ref.DIM])
    params = {"step": step, "bin_size": bin_size, "smooth": smooth, "window_size": window_size,
              "clip": clip, "matlab_cap": matlab_cap, "min_mass": min_mass}
    meta = {"method": "dsift", "dim": ref.DIM, "window": ref.WINDOW,
            "params": json.dumps(params, sort_keys=True), "grid": json.dumps([rows, cols])}
    return g.model(metadata=meta, doc="Dense SIFT, VLFeat vl_dsift geometry (edge.descriptors.dsift)")
