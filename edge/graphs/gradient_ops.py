"""Graph pieces shared by the gradient-based descriptor graphs (dense SIFT, HOG3D, LW_COLOR).

Each function appends nodes to a :class:`~edge.graphs.builder.GraphBuilder` and
returns the name of the tensor it made.  They mirror, operation for operation,
the NumPy references in :mod:`edge.descriptors`, so that float32 rounding agrees
wherever it matters (the greyscale conversion is rounded to integers, so it
uses the same elementwise order as :func:`edge.frames.to_grey`).

Tensors are NCHW float32 unless said otherwise.
"""

from __future__ import annotations

import numpy as np

from edge.frames import LUMA_WEIGHTS


def _f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)


def ints(g, values) -> str:
    """An int64 constant (shapes, axes, pads)."""
    return g.const(np.asarray(values, dtype=np.int64), "i64")


def scalar(g, value) -> str:
    """A float32 scalar constant."""
    return g.const(_f32(value), "c")


def rgb_float(g, frames: str) -> str:
    """``(T, H, W, 3) uint8`` -> ``(T, 3, H, W) float32`` in 0..255."""
    from onnx import TensorProto

    f = g.op("Cast", [frames], to=TensorProto.FLOAT)
    return g.op("Transpose", [f], perm=[0, 3, 1, 2])


def grey(g, frames: str) -> str:
    """``(T, H, W, 3) uint8`` -> ``(T, 1, H, W) float32``: ITU-R 601 luma rounded to integers.

    Same arithmetic as :func:`edge.frames.to_grey`: ``(r*R + g*G) + b*B`` in float32,
    then round half to even.
    """
    # channel planes first: elementwise ops on (T, 1, H, W) planes are far faster in
    # onnxruntime than on the (T, H, W, 1) slices of the interleaved image
    chans = g.op("Split", [rgb_float(g, frames), ints(g, [1, 1, 1])], outputs=3, axis=1)
    terms = [g.op("Mul", [c, scalar(g, w)]) for c, w in zip(chans, LUMA_WEIGHTS, strict=True)]
    y = g.op("Add", [g.op("Add", [terms[0], terms[1]]), terms[2]])
    return g.op("Round", [y])


def pad_edge(g, x: str, top: int, bottom: int, left: int, right: int) -> str:
    """Replicate the border of an NCHW tensor (``np.pad(mode="edge")`` on H and W)."""
    if not (top or bottom or left or right):
        return x
    pads = ints(g, [0, 0, top, left, 0, 0, bottom, right])
    return g.op("Pad", [x, pads], mode="edge")


def separable_smooth(g, x: str, taps: np.ndarray) -> str:
    """Convolve ``(N, 1, H, W)`` with ``taps`` along H then W, border replicated.

    ``taps`` is an odd-length symmetric kernel (``Conv`` correlates; for a symmetric
    kernel that is the convolution); the result has the input's shape.
    """
    taps = _f32(taps)
    p = len(taps) // 2
    kh = g.const(taps.reshape(1, 1, -1, 1), "smooth_h")
    kw = g.const(taps.reshape(1, 1, 1, -1), "smooth_w")
    y = g.op("Conv", [pad_edge(g, x, p, p, 0, 0), kh])
    return g.op("Conv", [pad_edge(g, y, 0, 0, p, p), kw])


def central_difference(g, x: str, axis: int, length: int) -> str:
    """``np.gradient`` along ``axis`` of ``x``: ``(x[i+1] - x[i-1]) / 2`` inside,
    one-sided differences ``x[1] - x[0]`` and ``x[n-1] - x[n-2]`` at the two ends.

    ``length`` is the (static) size of that axis, at least 2; the result has ``x``'s shape.
    """
    pads = [0] * 8
    rank = 4
    pads[axis], pads[axis + rank] = 1, 1
    padded = g.op("Pad", [x, ints(g, pads)], mode="edge")
    ax = ints(g, [axis])
    hi = g.op("Slice", [padded, ints(g, [2]), ints(g, [length + 2]), ax])
    lo = g.op("Slice", [padded, ints(g, [0]), ints(g, [length]), ax])
    half = g.op("Div", [g.op("Sub", [hi, lo]), scalar(g, 2.0)])
    shape = [1] * rank
    shape[axis] = length
    ends = np.ones(shape, np.float32)
    index = [slice(None)] * rank
    index[axis] = 0
    ends[tuple(index)] = 2.0
    index[axis] = length - 1
    ends[tuple(index)] = 2.0
    return g.op("Mul", [half, g.const(ends, "ends")])


def channels_to_rows(g, x: str, shape: tuple[int, ...], order: tuple[int, ...], n: int) -> str:
    """``(B, C, rows, cols)`` feature maps -> ``(n = rows * cols, prod(shape))`` descriptors.

    The maps' leading ``B * C`` channels are indexed by ``shape`` (row-major); the
    descriptor's columns are those axes permuted by ``order``.  Done as a ``Gather`` of
    whole channel planes and one 2-D ``Transpose`` (much cheaper than a many-axis one).
    """
    dim = int(np.prod(shape))
    perm = np.arange(dim).reshape(shape).transpose(order).ravel().astype(np.int64)
    y = g.op("Reshape", [x, ints(g, [dim, n])])
    y = g.op("Gather", [y, g.const(perm, "layout")], axis=0)
    return g.op("Transpose", [y], perm=[1, 0])


def l2_normalise(g, x: str, eps: float, axis: int = 1) -> str:
    """``x / (||x||_2 + eps)`` along ``axis`` (rows of an ``(N, D)`` matrix by default)."""
    sq = g.op("Mul", [x, x])
    norm = g.op("Sqrt", [g.op("ReduceSum", [sq, ints(g, [axis])], keepdims=1)])
    return g.op("Div", [x, g.op("Add", [norm, scalar(g, eps)])])
