"""ST_GAUSS as an ONNX graph (opset 17, standard operators only).

Computes :func:`edge.descriptors.st_gauss.describe` for the centre frame of
a 21-frame window:

1. greyscale of the 21 frames, cut to the span the grid needs (no padding
   at the default border 9);
2. the 11-tap temporal Gaussian as one banded ``MatMul`` over the frames,
   giving frames 5..15;
3. ``gx``, ``gy``: the two 5 x 5 odd Gabors, which are separable, as a row
   pass and a column pass each (:func:`_derivative`);
4. the 8 azimuth channels without trigonometry
   (:func:`lobe_ops.azimuth_channels`, weight ``|(gx, gy)|``);
5. the 11-tap temporal Gaussian again (one ``MatMul``), the stride-3 lobe
   pooling ``Conv`` and the L2 normalisation.

Input ``frames`` ``(21, height, width, 3) uint8``; output ``descriptors``
``(rows * cols, 136) float32`` (2079 x 136 on 117 x 208).

The same computation in two halves, for a stream that keeps each frame's
channels in a ring (:mod:`edge.graphs.ring_build`): :func:`build_frame`,
steps 1-4 for one frame from the :data:`FRAME_SPAN` = 11 frames its first
temporal Gaussian reads, and :func:`build_window`, step 5 over the 11
channel maps of a window.
"""

from __future__ import annotations

import numpy as np

from edge.descriptors import st_gauss as ref
from edge.frames import THUMB_H, THUMB_W
from edge.graphs import lobe_ops as ops
from edge.graphs import ring_build

#: Frames one channel map reads: the 11 taps of the first temporal Gaussian.
FRAME_SPAN = len(ref.smoothing_taps())


def _derivative(g, x: str, kernel: np.ndarray, h: int, w: int) -> str:
    """``(T, h + 2r, w + 2r)`` -> ``(T, h, w)``: valid 2-D convolution with ``kernel``.

    The odd Gabor with a circular Gaussian envelope at 0 (or 90) degrees is
    separable, ``outer(column, row)``: two 1-D passes of :func:`lobe_ops.fir`
    (8 multiply-adds a pixel instead of 25, and no padding of 2 output
    channels to onnxruntime's blocked layout).  Other kernels use ``Conv``.
    """
    factors = ops.separable(kernel)
    if factors is None:
        wk = g.const(np.ascontiguousarray(kernel[None, None, ::-1, ::-1], dtype=np.float32), "k")
        y = g.op("Conv", [ops.unsqueeze(g, x, 1), wk], kernel_shape=list(kernel.shape))
        return g.op("Squeeze", [y, g.const(np.array([1], np.int64), "axis1")])
    col, row = factors
    return ops.fir(g, ops.fir(g, x, row, 2, w), col, 1, h)


def build(height: int = THUMB_H, width: int = THUMB_W, *, border: int = ref.BORDER,
          stride: int = ref.STRIDE, eps: float = ref.EPS, lobe_form: str = "reference"):
    """The ST_GAUSS graph; parameters as :func:`edge.descriptors.st_gauss.describe`.

    Returns
    -------
    ``onnx.ModelProto``: input ``frames`` ``(21, height, width, 3) uint8``, output
        ``descriptors`` ``(N, 136) float32``; metadata ``method`` = ``st_gauss``,
        ``dim``, ``window``, ``params`` (JSON), ``grid`` (``[rows, cols]``).
    """
    kernels = ref.derivative_kernels()
    smooth = ref.smoothing_taps()
    fr = kernels.shape[-1] // 2
    g, x, plan = ops.start(ref, height, width, border=border, stride=stride, lobe_form=lobe_form,
                           filter_radius=fr)  # x: (21, h + 4, w + 4)
    n_smooth = len(smooth)
    h, w = plan.h, plan.w
    x = ops.temporal_fir(g, x, smooth, (ref.WINDOW, h + 2 * fr, w + 2 * fr))  # (11, h+4, w+4)
    gx, gy = (_derivative(g, x, k, h, w) for k in kernels)  # (11, h, w) each
    rho = ops.magnitude(g, gx, gy)
    parts = ops.azimuth_channels(g, gx, gy, rho, rho, (n_smooth, h, w), ref.N_CHANNELS, ref.POWER)
    chans = g.op("Concat", [ops.temporal_sum(g, p, smooth) for p in parts], axis=0)  # (8, h, w)
    params = {"border": border, "stride": stride, "eps": eps, "lobe_form": lobe_form}
    return ops.pooled(g, chans, ref, plan, stride=stride, eps=eps, params=params)


def build_frame(height: int = THUMB_H, width: int = THUMB_W, *, border: int = ref.BORDER,
                stride: int = ref.STRIDE, eps: float = ref.EPS, lobe_form: str = "reference"):
    """The per-frame half: the 8 channels of the centre of 11 frames (steps 1-4).

    Returns
    -------
    ``onnx.ModelProto``: input ``frames`` ``(11, height, width, 3) uint8`` (window
        frames ``j .. j + 10`` give the channels of window position ``j + 5``), output
        ``channels`` ``(8, h, w) float32`` on the span the grid's pooling needs.
    """
    from onnx import TensorProto

    kernels = ref.derivative_kernels()
    smooth = ref.smoothing_taps()
    fr = kernels.shape[-1] // 2
    g, x, plan = ops.start(ref, height, width, border=border, stride=stride, lobe_form=lobe_form,
                           filter_radius=fr, window=FRAME_SPAN)  # x: (11, h + 4, w + 4)
    h, w = plan.h, plan.w
    x = ops.temporal_fir(g, x, smooth, (FRAME_SPAN, h + 2 * fr, w + 2 * fr))  # (1, h+4, w+4)
    gx, gy = (_derivative(g, x, k, h, w) for k in kernels)  # (1, h, w) each
    rho = ops.magnitude(g, gx, gy)
    parts = ops.azimuth_channels(g, gx, gy, rho, rho, (1, h, w), ref.N_CHANNELS, ref.POWER)
    chans = g.op("Concat", parts, axis=1)  # (1, 8, h, w)
    chans = g.op("Reshape", [chans, g.const(ops.ints([ref.N_CHANNELS, h, w]), "shape")])
    g.output(chans, "channels", TensorProto.FLOAT, [ref.N_CHANNELS, h, w])
    return g.model(doc=f"{ref.NAME.upper()} channels of one frame ({ref.__name__})")


def build_window(height: int = THUMB_H, width: int = THUMB_W, *, border: int = ref.BORDER,
                 stride: int = ref.STRIDE, eps: float = ref.EPS, lobe_form: str = "reference"):
    """The window half: the second temporal Gaussian over 11 channel maps, pooling, normalisation.

    Returns
    -------
    ``onnx.ModelProto``: inputs ``ring`` ``(S, 8, h, w) float32`` and ``slots``
        ``(11, S) float32`` (:func:`edge.graphs.ring_build.ring_filter`), output
        ``descriptors`` ``(N, 136) float32``; the metadata of :func:`build`.
    """
    fr = ref.derivative_kernels().shape[-1] // 2
    _, _, plan = ops.start(ref, height, width, border=border, stride=stride, lobe_form=lobe_form,
                           filter_radius=fr)
    g, chans = ring_build.smoothed_window(ref, plan)
    params = {"border": border, "stride": stride, "eps": eps, "lobe_form": lobe_form}
    return ops.pooled(g, chans, ref, plan, stride=stride, eps=eps, params=params)
