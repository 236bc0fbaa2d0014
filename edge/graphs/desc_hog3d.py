"""HOG3D (dodecahedron, half orientation, 4 x 4 x 2 cells) as an ONNX graph.

Computes :func:`edge.descriptors.hog3d.describe` with opset-17 operators, the
time axis of the window as the batch axis:

1. greyscale, central differences along x and y (``Pad`` + ``Slice``) of the six
   support frames and along t (``Slice`` + ``Sub``), concatenated as channels;
2. sub-block mean gradients as a depthwise ``Conv`` with an ``s x s`` box (the
   reference reads the same means from an integral video);
3. projection on the 6 dodecahedron axes as a 1 x 1 ``Conv``, then ``Abs``,
   threshold (``Sub`` + ``Relu``) and rescaling to the gradient magnitude;
4. cell histograms as a ``ReduceSum`` over each cell's 3 frames and a depthwise
   ``Conv`` of ones with dilation ``s`` (3 x 3 sub-blocks);
5. the 4 x 4 cells of every patch gathered exactly by a depthwise one-hot ``Conv``
   with dilation = cell size and stride = grid step, then ``Gather`` + 2-D
   ``Transpose`` into the descriptor's order and the L2 normalisation.

Input ``frames`` ``(8, 117, 208, 3) uint8``; output ``descriptors``
``(rows * cols, 192) float32`` (1984 rows with the defaults).
"""

from __future__ import annotations

import json

import numpy as np

from edge.descriptors import hog3d as ref
from edge.frames import THUMB_H, THUMB_W
from edge.graphs import gradient_ops as ops
from edge.graphs.builder import GraphBuilder


def build(step: int = ref.STEP, subblock_size: int = ref.SUBBLOCK_SIZE):
    """The HOG3D graph; parameters as :func:`edge.descriptors.hog3d.describe`.

    Returns
    -------
    ``onnx.ModelProto``, input ``frames`` ``(8, 117, 208, 3) uint8``, output ``descriptors``
    ``(rows * cols, 192) float32``; metadata ``method`` = ``hog3d``, ``dim``, ``window``,
    ``params`` (JSON) and ``grid`` (``[rows, cols]``).
    """
    from onnx import TensorProto

    ref.check_params(step, subblock_size)
    h, w, s = THUMB_H, THUMB_W, subblock_size
    rows, cols = ref.grid_shape(h, w, step, s)
    nt, nb, nc, sb = ref.SUPPORT_FRAMES, ref.N_BINS, ref.XY_CELLS, ref.SUBBLOCKS
    g = GraphBuilder("hog3d")
    frames = g.input("frames", TensorProto.UINT8, [ref.WINDOW, h, w, 3])
    grey = ops.grey(g, frames)  # (8, 1, H, W)
    t_axis = ops.ints(g, [0])

    def frames_between(lo, hi):
        return g.op("Slice", [grey, ops.ints(g, [lo]), ops.ints(g, [hi]), t_axis])

    sup = frames_between(1, ref.WINDOW - 1)
    dx = ops.central_difference(g, sup, axis=3, length=w)
    dy = ops.central_difference(g, sup, axis=2, length=h)
    dt = g.op("Div", [g.op("Sub", [frames_between(2, ref.WINDOW), frames_between(0, nt)]),
                      ops.scalar(g, 2.0)])
    grad = g.op("Concat", [dx, dy, dt], axis=1)  # (T, 3, H, W)

    box = np.full((3, 1, s, s), 1.0 / (s * s), np.float32)
    mean = g.op("Conv", [grad, g.const(box, "subblock_box")], group=3)  # (T, 3, Hb, Wb)

    mag = g.op("Sqrt", [g.op("ReduceSum", [g.op("Mul", [mean, mean]), ops.ints(g, [1])],
                              keepdims=1)])
    axes = g.const(ref.face_axes().reshape(nb, 3, 1, 1), "face_axes")
    proj = g.op("Div", [g.op("Abs", [g.op("Conv", [mean, axes])]),
                        g.op("Add", [mag, ops.scalar(g, ref._EPS)])])
    qp = g.op("Relu", [g.op("Sub", [proj, ops.scalar(g, ref.THRESHOLD)])])
    qn = g.op("Sqrt", [g.op("ReduceSum", [g.op("Mul", [qp, qp]), ops.ints(g, [1])], keepdims=1)])
    q = g.op("Div", [g.op("Mul", [mag, qp]), g.op("Add", [qn, ops.scalar(g, ref._EPS)])])

    # sum each temporal cell's frames first (3x less work for the spatial sum that follows)
    hb, wb = h - s + 1, w - s + 1
    q = g.op("Reshape", [q, ops.ints(g, [ref.T_CELLS, nt // ref.T_CELLS, nb, hb, wb])])
    q = g.op("ReduceSum", [q, ops.ints(g, [1])], keepdims=0)  # (ct, bin, Hb, Wb)
    ones = np.ones((nb, 1, sb, sb), np.float32)
    cells = g.op("Conv", [q, g.const(ones, "cell_sum")], group=nb, dilations=[s, s])

    pick = np.zeros((nb, nc * nc, 1, nc, nc), np.float32)
    for cy in range(nc):
        for cx in range(nc):
            pick[:, cy * nc + cx, 0, cy, cx] = 1.0
    cell = sb * s
    d = g.op("Conv", [cells, g.const(pick.reshape(nb * nc * nc, 1, nc, nc), "cell_pick")],
             group=nb, dilations=[cell, cell], strides=[step, step])  # (ct, bin*16+cy*4+cx, r, c)
    # channels are (ct, bin, cy, cx); the descriptor's order is (cy, cx, ct, bin)
    d = ops.channels_to_rows(g, d, (ref.T_CELLS, nb, nc, nc), (2, 3, 0, 1), rows * cols)
    d = ops.l2_normalise(g, d, ref._EPS)
    g.output(d, "descriptors", TensorProto.FLOAT, [rows * cols, ref.DIM])
    meta = {"method": "hog3d", "dim": ref.DIM, "window": ref.WINDOW,
            "params": json.dumps({"step": step, "subblock_size": subblock_size}, sort_keys=True),
            "grid": json.dumps([rows, cols]),
            "configuration": "dodecahedron half orientation, 4x4x2 cells, 3x3x3 sub-blocks"}
    return g.model(metadata=meta, doc="HOG3D, Klaeser et al. 2008 (edge.descriptors.hog3d)")
