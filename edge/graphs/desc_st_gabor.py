"""ST_GABOR as an ONNX graph (opset 17, standard operators only).

Computes :func:`edge.descriptors.st_gabor.describe` for the centre frame of
a 19-frame window:

1. greyscale of the 19 frames, cut to the span the grid needs (at the
   default border 9 no padding: rows 2..112, columns 2..202);
2. ``gt`` on frames 4..14 as the 9-tap odd filter (one banded ``MatMul``
   over the frames), and ``gx``, ``gy`` on the same frames as the 5-tap
   central difference summed in antisymmetric pairs of ``Slice``
   (``h(tau) (I[x - tau] - I[x + tau])``), so equal grey levels give exactly
   zero (the flat-region case of ``undefined_azimuth``);
3. the 13 channels without trigonometry (:func:`lobe_ops.azimuth_channels`,
   :func:`lobe_ops.elevation_channels`);
4. the 11-tap temporal Gaussian over the 11 frames (one ``MatMul``), the
   stride-3 lobe pooling ``Conv`` and the L2 normalisation.

Input ``frames`` ``(19, height, width, 3) uint8``; output ``descriptors``
``(rows * cols, 221) float32`` (2079 x 221 on 117 x 208).  The per-frame
channels of step 3 are recomputed for each window (11 frames per call).

The same computation in two halves, for a stream that keeps each frame's
channels in a ring (:mod:`edge.graphs.ring_build`): :func:`build_frame`,
steps 1-3 for one frame from the :data:`FRAME_SPAN` = 9 frames its
temporal odd Gabor reads, and :func:`build_window`, step 4 over the 11
channel maps of a window.
"""

from __future__ import annotations

from edge.descriptors import st_gabor as ref
from edge.errors import ConfigError
from edge.frames import THUMB_H, THUMB_W
from edge.graphs import lobe_ops as ops
from edge.graphs import ring_build

#: Frames one channel map reads: the 9 taps of the temporal odd Gabor.
FRAME_SPAN = len(ref.temporal_taps())


def build(height: int = THUMB_H, width: int = THUMB_W, *, border: int = ref.BORDER,
          stride: int = ref.STRIDE, eps: float = ref.EPS, lobe_form: str = "reference",
          undefined_azimuth: str = "zero"):
    """The ST_GABOR graph; parameters as :func:`edge.descriptors.st_gabor.describe`.

    Returns
    -------
    ``onnx.ModelProto``: input ``frames`` ``(19, height, width, 3) uint8``, output
        ``descriptors`` ``(N, 221) float32``; metadata ``method`` = ``st_gabor``,
        ``dim``, ``window``, ``params`` (JSON), ``grid`` (``[rows, cols]``).
    """
    _check(undefined_azimuth)
    spatial, temporal, smooth = ref.spatial_taps(), ref.temporal_taps(), ref.smoothing_taps()
    fr = len(spatial) // 2
    g, x, plan = ops.start(ref, height, width, border=border, stride=stride, lobe_form=lobe_form,
                           filter_radius=fr)  # x: (19, h + 4, w + 4)
    h, w = plan.h, plan.w
    n_smooth = len(smooth)
    s, a, c = n_smooth // 2, len(temporal) // 2, ref.WINDOW // 2
    inner = ops.slice_axis(g, ops.slice_axis(g, x, 1, fr, fr + h), 2, fr, fr + w)
    span = ops.slice_axis(g, inner, 0, c - s - a, c + s + a + 1)
    gt = ops.temporal_fir(g, span, temporal, (2 * (s + a) + 1, h, w))  # (11, h, w)
    mid = ops.slice_axis(g, x, 0, c - s, c + s + 1)  # (11, h + 4, w + 4)
    gx = ops.fir(g, ops.slice_axis(g, mid, 1, fr, fr + h), spatial, 2, w)
    gy = ops.fir(g, ops.slice_axis(g, mid, 2, fr, fr + w), spatial, 1, h)
    rho = ops.magnitude(g, gx, gy)
    m = ops.magnitude(g, gx, gy, gt)
    shape = (n_smooth, h, w)
    parts = ops.azimuth_channels(g, gx, gy, rho, m, shape, ref.N_AZIMUTH, ref.POWER,
                                 undefined_azimuth)
    parts.append(ops.elevation_channels(g, gt, rho, m, shape, ref.N_ELEVATION, ref.POWER))
    # the temporal Gaussian over the 11 frames, then the 13 channels side by side
    chans = g.op("Concat", [ops.temporal_sum(g, p, smooth) for p in parts], axis=0)  # (13, h, w)
    params = {"border": border, "stride": stride, "eps": eps,
              "lobe_form": lobe_form, "undefined_azimuth": undefined_azimuth}
    return ops.pooled(g, chans, ref, plan, stride=stride, eps=eps, params=params)


def _check(undefined_azimuth: str) -> None:
    if undefined_azimuth not in ("zero", "bin0"):
        raise ConfigError(f"undefined_azimuth={undefined_azimuth!r}; choose 'zero' or 'bin0'")


def build_frame(height: int = THUMB_H, width: int = THUMB_W, *, border: int = ref.BORDER,
                stride: int = ref.STRIDE, eps: float = ref.EPS, lobe_form: str = "reference",
                undefined_azimuth: str = "zero"):
    """The per-frame half: the 13 channels of the centre of 9 frames (steps 1-3).

    Returns
    -------
    ``onnx.ModelProto``: input ``frames`` ``(9, height, width, 3) uint8`` (window
        frames ``j .. j + 8`` give the channels of window position ``j + 4``), output
        ``channels`` ``(13, h, w) float32`` on the span the grid's pooling needs.
    """
    from onnx import TensorProto

    _check(undefined_azimuth)
    spatial, temporal = ref.spatial_taps(), ref.temporal_taps()
    fr, a = len(spatial) // 2, len(temporal) // 2
    g, x, plan = ops.start(ref, height, width, border=border, stride=stride, lobe_form=lobe_form,
                           filter_radius=fr, window=FRAME_SPAN)  # x: (9, h + 4, w + 4)
    h, w = plan.h, plan.w
    inner = ops.slice_axis(g, ops.slice_axis(g, x, 1, fr, fr + h), 2, fr, fr + w)
    gt = ops.temporal_fir(g, inner, temporal, (FRAME_SPAN, h, w))  # (1, h, w)
    mid = ops.slice_axis(g, x, 0, a, a + 1)  # (1, h + 4, w + 4)
    gx = ops.fir(g, ops.slice_axis(g, mid, 1, fr, fr + h), spatial, 2, w)
    gy = ops.fir(g, ops.slice_axis(g, mid, 2, fr, fr + w), spatial, 1, h)
    rho = ops.magnitude(g, gx, gy)
    m = ops.magnitude(g, gx, gy, gt)
    shape = (1, h, w)
    parts = ops.azimuth_channels(g, gx, gy, rho, m, shape, ref.N_AZIMUTH, ref.POWER,
                                 undefined_azimuth)
    parts.append(ops.elevation_channels(g, gt, rho, m, shape, ref.N_ELEVATION, ref.POWER))
    chans = g.op("Concat", parts, axis=1)  # (1, 13, h, w)
    chans = g.op("Reshape", [chans, g.const(ops.ints([ref.N_CHANNELS, h, w]), "shape")])
    g.output(chans, "channels", TensorProto.FLOAT, [ref.N_CHANNELS, h, w])
    return g.model(doc=f"{ref.NAME.upper()} channels of one frame ({ref.__name__})")


def build_window(height: int = THUMB_H, width: int = THUMB_W, *, border: int = ref.BORDER,
                 stride: int = ref.STRIDE, eps: float = ref.EPS, lobe_form: str = "reference",
                 undefined_azimuth: str = "zero"):
    """The window half: the temporal Gaussian over 11 channel maps, pooling, normalisation.

    Returns
    -------
    ``onnx.ModelProto``: inputs ``ring`` ``(S, 13, h, w) float32`` and ``slots``
        ``(11, S) float32`` (:func:`edge.graphs.ring_build.ring_filter`), output
        ``descriptors`` ``(N, 221) float32``; the metadata of :func:`build`.
    """
    _check(undefined_azimuth)
    fr = len(ref.spatial_taps()) // 2
    _, _, plan = ops.start(ref, height, width, border=border, stride=stride, lobe_form=lobe_form,
                           filter_radius=fr)
    g, chans = ring_build.smoothed_window(ref, plan)
    params = {"border": border, "stride": stride, "eps": eps,
              "lobe_form": lobe_form, "undefined_azimuth": undefined_azimuth}
    return ops.pooled(g, chans, ref, plan, stride=stride, eps=eps, params=params)
