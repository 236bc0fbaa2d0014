"""LW_COLOR as an ONNX graph: one 144-d descriptor from a three-frame window.

Computes :func:`edge.descriptors.lw_color.describe`: central differences along
x, y (``Pad`` edge + ``Slice``) and t (``Slice`` + ``Sub``) of each colour
channel, then one ``MatMul`` of the ``(9, H * W)`` derivative maps with the
``(H * W, 16)`` pooling kernels, and the L2 normalisation.

Input ``frames`` ``(3, 117, 208, 3) uint8``; output ``descriptors`` ``(1, 144) float32``.
"""

from __future__ import annotations

import json

from edge.descriptors import lw_color as ref
from edge.errors import ConfigError
from edge.frames import THUMB_H, THUMB_W
from edge.graphs import gradient_ops as ops
from edge.graphs.builder import GraphBuilder


def build(absolute: bool = False, normalise_kernels: bool = False):
    """The LW_COLOR graph; parameters as :func:`edge.descriptors.lw_color.describe`.

    Returns
    -------
    ``onnx.ModelProto``, input ``frames`` ``(3, 117, 208, 3) uint8``, output ``descriptors``
    ``(1, 144) float32``; metadata ``method`` = ``lw_color``, ``dim``, ``window``, ``params``
    (JSON) and ``metric`` = ``euclidean``.
    """
    from onnx import TensorProto

    if not isinstance(absolute, bool) or not isinstance(normalise_kernels, bool):
        raise ConfigError(
            f"LW_COLOR absolute and normalise_kernels must be True or False, got "
            f"{absolute!r} and {normalise_kernels!r}"
        )
    h, w = THUMB_H, THUMB_W
    g = GraphBuilder("lw_color")
    frames = g.input("frames", TensorProto.UINT8, [ref.WINDOW, h, w, 3])
    f = ops.rgb_float(g, frames)  # (T, colour, H, W)
    t_axis = ops.ints(g, [0])

    def frame(i):
        return g.op("Slice", [f, ops.ints(g, [i]), ops.ints(g, [i + 1]), t_axis])

    centre = frame(1)
    gx = ops.central_difference(g, centre, axis=3, length=w)
    gy = ops.central_difference(g, centre, axis=2, length=h)
    gt = g.op("Div", [g.op("Sub", [frame(2), frame(0)]), ops.scalar(g, 2.0)])
    d = g.op("Concat", [gx, gy, gt], axis=0)  # (derivative, colour, H, W)
    d = g.op("Transpose", [d], perm=[1, 0, 2, 3])
    d = g.op("Reshape", [d, ops.ints(g, [9, h * w])])
    if absolute:
        d = g.op("Abs", [d])
    kernels = ref.pooling_kernels(h, w, normalise_kernels).reshape(16, h * w).T.copy()
    v = g.op("MatMul", [d, g.const(kernels, "pooling")])
    v = g.op("Reshape", [v, ops.ints(g, [1, ref.DIM])])
    v = ops.l2_normalise(g, v, 1e-12)
    g.output(v, "descriptors", TensorProto.FLOAT, [1, ref.DIM])
    meta = {"method": "lw_color", "dim": ref.DIM, "window": ref.WINDOW, "metric": "euclidean",
            "params": json.dumps({"absolute": absolute, "normalise_kernels": normalise_kernels},
                                 sort_keys=True)}
    return g.model(metadata=meta, doc="LW_COLOR whole-frame descriptor (edge.descriptors.lw_color)")
