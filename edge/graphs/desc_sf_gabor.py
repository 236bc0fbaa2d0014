"""SF_GABOR as an ONNX graph (opset 17, standard operators only).

Computes :func:`edge.descriptors.sf_gabor.describe`:

1. greyscale (:func:`edge.graphs.lobe_ops.grey`);
2. the span of the frame the grid needs, folded symmetrically where the
   filters reach past the frame (``Slice`` / ``Gather``; with the default
   border 6 this pads 3 px at the top and left and 1 px at the bottom);
3. one ``Conv`` with the 4 flipped 9 x 9 odd Gabors (a convolution), then
   ``Relu(G)`` and ``Relu(-G)`` concatenated: the 8 channels;
4. the 17-lobe pooling as a stride-3 ``Conv`` over the channels moved to the
   batch axis, which computes only the grid points (about 75 MFLOP; the whole
   graph is about 0.09 GFLOP per frame at the defaults);
5. lobe-major layout and L2 normalisation (flat patches -> zeros).

Input ``frames`` ``(1, height, width, 3) uint8``; output ``descriptors``
``(rows * cols, 136) float32``, ``rows, cols = grid_shape(height, width, border, stride)``
(35 x 65 = 2275 on 117 x 208).
"""

from __future__ import annotations

import numpy as np

from edge.descriptors import sf_gabor as ref
from edge.frames import THUMB_H, THUMB_W
from edge.graphs import lobe_ops as ops


def build(height: int = THUMB_H, width: int = THUMB_W, *, border: int = ref.BORDER,
          stride: int = ref.STRIDE, eps: float = ref.EPS, lobe_form: str = "reference"):
    """The SF_GABOR graph; parameters as :func:`edge.descriptors.sf_gabor.describe`.

    Returns
    -------
    ``onnx.ModelProto``: input ``frames`` ``(1, height, width, 3) uint8``, output
        ``descriptors`` ``(N, 136) float32``; metadata ``method`` = ``sf_gabor``,
        ``dim``, ``window``, ``params`` (JSON), ``grid`` (``[rows, cols]``).
    """
    bank = ref.gabor_bank()
    g, x, plan = ops.start(ref, height, width, border=border, stride=stride, lobe_form=lobe_form,
                           filter_radius=bank.shape[-1] // 2)  # x: (1, h', w')
    x = g.op("Unsqueeze", [x, g.const(np.array([0], np.int64), "axis0")])  # (1, 1, h', w')
    w = g.const(np.ascontiguousarray(bank[:, None, ::-1, ::-1], dtype=np.float32), "gabor")
    resp = g.op("Conv", [x, w], kernel_shape=list(bank.shape[-2:]))  # (1, 4, h, w)
    resp = g.op("Squeeze", [resp, g.const(np.array([0], np.int64), "axis0")])
    chans = g.op("Concat", [g.op("Relu", [resp]), g.op("Relu", [g.op("Neg", [resp])])], axis=0)
    params = {"border": border, "stride": stride, "eps": eps, "lobe_form": lobe_form}
    return ops.pooled(g, chans, ref, plan, stride=stride, eps=eps, params=params)
