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

The same computation in two halves, for a stream that keeps each frame's
cell maps in a ring (:mod:`edge.graphs.ring_build`): :func:`build_frame`,
steps 1-3 and the spatial cell sums of step 4 for one support frame from
the :data:`FRAME_SPAN` = 3 frames its temporal difference reads, and
:func:`build_window`, the temporal cell sums over the 6 support frames and
step 5.  The cell sums are linear, so summing space before time gives the
same cells up to float32 rounding.
"""

from __future__ import annotations

import json

import numpy as np

from edge.descriptors import hog3d as ref
from edge.frames import THUMB_H, THUMB_W
from edge.graphs import gradient_ops as ops
from edge.graphs import ring_build
from edge.graphs.builder import GraphBuilder

#: Frames one cell map reads: the support frame and one on each side (the temporal difference).
FRAME_SPAN = 3


def _gradient(g, grey: str, frames: int, h: int, w: int) -> str:
    """``(frames, 1, H, W)`` grey -> ``(frames - 2, 3, H, W)`` (dx, dy, dt) of the inner frames."""
    t_axis = ops.ints(g, [0])

    def frames_between(lo, hi):
        return g.op("Slice", [grey, ops.ints(g, [lo]), ops.ints(g, [hi]), t_axis])

    sup = frames_between(1, frames - 1)
    dx = ops.central_difference(g, sup, axis=3, length=w)
    dy = ops.central_difference(g, sup, axis=2, length=h)
    dt = g.op("Div", [g.op("Sub", [frames_between(2, frames), frames_between(0, frames - 2)]),
                      ops.scalar(g, 2.0)])
    return g.op("Concat", [dx, dy, dt], axis=1)  # (T, 3, H, W)


def _votes(g, grad: str, s: int) -> str:
    """``(T, 3, H, W)`` gradients -> ``(T, 6, Hb, Wb)`` quantised sub-block votes (steps 2-3)."""
    nb = ref.N_BINS
    box = np.full((3, 1, s, s), 1.0 / (s * s), np.float32)
    mean = g.op("Conv", [grad, g.const(box, "subblock_box")], group=3)  # (T, 3, Hb, Wb)

    mag = g.op("Sqrt", [g.op("ReduceSum", [g.op("Mul", [mean, mean]), ops.ints(g, [1])],
                              keepdims=1)])
    axes = g.const(ref.face_axes().reshape(nb, 3, 1, 1), "face_axes")
    proj = g.op("Div", [g.op("Abs", [g.op("Conv", [mean, axes])]),
                        g.op("Add", [mag, ops.scalar(g, ref._EPS)])])
    qp = g.op("Relu", [g.op("Sub", [proj, ops.scalar(g, ref.THRESHOLD)])])
    qn = g.op("Sqrt", [g.op("ReduceSum", [g.op("Mul", [qp, qp]), ops.ints(g, [1])], keepdims=1)])
    return g.op("Div", [g.op("Mul", [mag, qp]), g.op("Add", [qn, ops.scalar(g, ref._EPS)])])


def _cell_sums(g, q: str, s: int) -> str:
    """``(B, 6, Hb, Wb)`` votes -> ``(B, 6, hc, wc)`` sums over each cell's 3 x 3 sub-blocks."""
    nb, sb = ref.N_BINS, ref.SUBBLOCKS
    ones = np.ones((nb, 1, sb, sb), np.float32)
    return g.op("Conv", [q, g.const(ones, "cell_sum")], group=nb, dilations=[s, s])


def _patches(g, cells: str, step: int, subblock_size: int, rows: int, cols: int):
    """``(2, 6, hc, wc)`` cells of the two temporal cells -> the checked descriptor model."""
    from onnx import TensorProto

    nb, nc, s = ref.N_BINS, ref.XY_CELLS, subblock_size
    pick = np.zeros((nb, nc * nc, 1, nc, nc), np.float32)
    for cy in range(nc):
        for cx in range(nc):
            pick[:, cy * nc + cx, 0, cy, cx] = 1.0
    cell = ref.SUBBLOCKS * s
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
    nt, nb = ref.SUPPORT_FRAMES, ref.N_BINS
    g = GraphBuilder("hog3d")
    frames = g.input("frames", TensorProto.UINT8, [ref.WINDOW, h, w, 3])
    q = _votes(g, _gradient(g, ops.grey(g, frames), ref.WINDOW, h, w), s)  # (T, 6, Hb, Wb)
    # sum each temporal cell's frames first (3x less work for the spatial sum that follows)
    hb, wb = h - s + 1, w - s + 1
    q = g.op("Reshape", [q, ops.ints(g, [ref.T_CELLS, nt // ref.T_CELLS, nb, hb, wb])])
    q = g.op("ReduceSum", [q, ops.ints(g, [1])], keepdims=0)  # (ct, bin, Hb, Wb)
    return _patches(g, _cell_sums(g, q, s), step, subblock_size, rows, cols)


def _cell_shape(subblock_size: int) -> tuple[int, int, int]:
    """``(6, hc, wc)``: one frame's cell map on the thumbnail."""
    s = subblock_size
    reach = s - 1 + s * (ref.SUBBLOCKS - 1)
    return ref.N_BINS, THUMB_H - reach, THUMB_W - reach


def build_frame(step: int = ref.STEP, subblock_size: int = ref.SUBBLOCK_SIZE):
    """The per-frame half: one support frame's cell sums (steps 1-3, spatial part of 4).

    Returns
    -------
    ``onnx.ModelProto``: input ``frames`` ``(3, 117, 208, 3) uint8`` (window frames
        ``j .. j + 2`` give support frame ``j + 1``), output ``channels`` ``(6, hc, wc)
        float32``, each sub-block's 3 x 3 spatial cell sum of its votes.
    """
    from onnx import TensorProto

    ref.check_params(step, subblock_size)
    h, w, s = THUMB_H, THUMB_W, subblock_size
    g = GraphBuilder("hog3d")
    frames = g.input("frames", TensorProto.UINT8, [FRAME_SPAN, h, w, 3])
    q = _votes(g, _gradient(g, ops.grey(g, frames), FRAME_SPAN, h, w), s)  # (1, 6, Hb, Wb)
    shape = _cell_shape(s)
    cells = g.op("Reshape", [_cell_sums(g, q, s), ops.ints(g, list(shape))])
    g.output(cells, "channels", TensorProto.FLOAT, list(shape))
    return g.model(doc="HOG3D cell sums of one frame (edge.descriptors.hog3d)")


def build_window(step: int = ref.STEP, subblock_size: int = ref.SUBBLOCK_SIZE):
    """The window half: each temporal cell's 3 frames summed, then the patches (step 5).

    Returns
    -------
    ``onnx.ModelProto``: inputs ``ring`` ``(S, 6, hc, wc) float32`` and ``slots``
        ``(6, S) float32`` (:func:`edge.graphs.ring_build.ring_filter`), output
        ``descriptors`` ``(rows * cols, 192) float32``; the metadata of :func:`build`.
    """
    ref.check_params(step, subblock_size)
    rows, cols = ref.grid_shape(THUMB_H, THUMB_W, step, subblock_size)
    nt, per = ref.SUPPORT_FRAMES, ref.SUPPORT_FRAMES // ref.T_CELLS
    shape = _cell_shape(subblock_size)
    g = GraphBuilder("hog3d")
    ring, slots = ring_build.ring_inputs(g, nt, shape)
    band = np.kron(np.eye(ref.T_CELLS, dtype=np.float32), np.ones((1, per), np.float32))  # (2, 6)
    cells = ring_build.ring_filter(g, ring, slots, band, (ref.T_CELLS, *shape))
    return _patches(g, cells, step, subblock_size, rows, cols)
