"""Ring models of the space-time methods: each frame's channels once, then the window.

A space-time descriptor of window ``W`` is, in every method here, a
per-frame part and a window part:

- **per-frame** (``build_frame`` of ``edge.graphs.desc_<method>``): the
  channel map of one window position, computed from the ``F`` consecutive
  window frames ``j .. j + F - 1`` (``F`` = the method's ``FRAME_SPAN``:
  ST_GABOR 9, the reach of its temporal odd Gabor; ST_GAUSS 11, its first
  temporal Gaussian; HOG3D 3, its temporal difference);
- **window** (``build_window``): a linear temporal filter over the
  ``R = W - F + 1`` maps of the window (ST_GABOR and ST_GAUSS: the 11-tap
  Gaussian; HOG3D: the sums of each temporal cell), then the spatial
  pooling and the normalisation.

Map ``j`` of a window depends only on frames ``j .. j + F - 1``, so a stream
computes each map once, when its last frame arrives, and keeps the last
maps in a ring (:mod:`edge.graphs.ring`).  The window part reads the ring
in its storage order: input ``slots`` ``(R, S) float32`` is one-hot,
``slots[j, s] = 1`` when window position ``j``'s map is in ring slot ``s``,
and the graph's temporal weights become ``band @ slots`` (a map used at two
positions, as at the ends of a short stream, adds both weights), so no map
is ever copied into window order.

:func:`ring_model` joins both parts and an encoder stage into **one** ONNX
graph with two independent computations:

- input ``frames`` ``(F, H, W, 3) uint8`` -> output ``channels`` ``(C, h, w)
  float32``, the map of the window position whose frames they are;
- inputs ``ring`` ``(S, C, h, w) float32`` and ``slots`` ``(R, S) float32``
  -> output ``encoding`` ``(E,) float32``.

Each input has an empty default (an initialiser of the same name with a
leading dimension of 0), and the halves are the two branches of an ``If``
on whether ``frames`` is empty, so a run computes only the half it was
given the inputs of (``session.run(["channels"], {"frames": ...})``; the
other output is an empty tensor).  The model's metadata add ``edge.ring``
(JSON ``{"span": F, "maps": R, "slots": S, "channels": [C, h, w]}``) to
those of :mod:`edge.graphs.build`.  Standard operators only, so the
device's artifact check (:mod:`edge.graphs.artifact`, which walks ``If``
branches) and onnxruntime take it as any model.
"""

from __future__ import annotations

import json

import numpy as np

from edge.errors import ModelError


def ring_inputs(g, maps: int, channels: tuple[int, ...]) -> tuple[str, str]:
    """Declare the window part's inputs ``ring (S, *channels)`` and ``slots (maps, S)``."""
    from onnx import TensorProto

    ring = g.input("ring", TensorProto.FLOAT, ["S", *channels])
    slots = g.input("slots", TensorProto.FLOAT, [maps, "S"])
    return ring, slots


def ring_filter(g, ring: str, slots: str, band: np.ndarray, out_shape: tuple[int, ...]) -> str:
    """``(S, *channels)`` ring -> ``out_shape``: ``band (T, R)`` over the window's maps.

    Output ``t`` is ``sum_j band[t, j] * map(position j)``, as one small
    ``MatMul`` (``band @ slots``, the weight of every slot) and one
    ``MatMul`` over the ring (``(T, S) @ (S, C h w)``).
    """
    from edge.graphs.lobe_ops import ints

    weights = g.op("MatMul", [g.const(np.asarray(band, np.float32), "band"), slots])  # (T, S)
    flat = g.op("Reshape", [ring, g.const(ints([0, -1]), "shape")])  # (S, C h w)
    out = g.op("MatMul", [weights, flat])
    return g.op("Reshape", [out, g.const(ints(list(out_shape)), "shape")])


def smoothing_band(taps: np.ndarray) -> np.ndarray:
    """``(1, n)`` weights of a valid FIR with one output: position ``j`` weighs ``taps[n - 1 - j]``."""
    return np.asarray(taps, np.float32)[::-1].reshape(1, -1).copy()


def smoothed_window(ref, plan) -> tuple:
    """The start of an ST_* window half: ``(g, channels)``, a new
    :class:`~edge.graphs.builder.GraphBuilder` of ``ref.NAME`` with the ring's inputs
    (:func:`ring_inputs`) and the ``(C, h, w)`` channels of the window's centre frame, the
    maps filtered by ``ref.smoothing_taps()`` (:func:`ring_filter`)."""
    from edge.graphs.builder import GraphBuilder

    smooth = ref.smoothing_taps()
    g = GraphBuilder(ref.NAME)
    shape = (ref.N_CHANNELS, plan.h, plan.w)
    ring, slots = ring_inputs(g, len(smooth), shape)
    return g, ring_filter(g, ring, slots, smoothing_band(smooth), shape)


def _shape(value_info) -> list:
    return [d.dim_value if d.HasField("dim_value") else (d.dim_param or None)
            for d in value_info.type.tensor_type.shape.dim]


def parts(method: str, **params):
    """``(frame, window)`` ModelProtos of ``method``'s ring halves, or None if it has none."""
    import importlib

    module = importlib.import_module(f"edge.graphs.desc_{method}")
    if not hasattr(module, "build_frame"):
        return None
    return module.build_frame(**params), module.build_window(**params)


def _branch(model, name: str, live: str, idle: str, idle_rank: int, live_first: bool):
    """``model``'s graph as an ``If`` branch: no inputs (it reads the outer graph's),
    outputs ``channels, encoding``: ``live`` (its own output) and ``idle``, an empty
    tensor of rank ``idle_rank`` for the other half's."""
    from onnx import TensorProto, helper, numpy_helper

    empty = numpy_helper.from_array(np.zeros([0] * idle_rank, np.float32), idle)
    nodes = [*model.graph.node, helper.make_node("Constant", [], [idle], value=empty)]
    out = [model.graph.output[0], helper.make_tensor_value_info(idle, TensorProto.FLOAT,
                                                                [None] * idle_rank)]
    return helper.make_graph(nodes, name, [], out if live_first else out[::-1],
                             list(model.graph.initializer))


def ring_model(frame, window, enc):
    """Join the two halves and the encoder stage ``enc`` into one model (module docstring).

    The halves are the two branches of one ``If`` on ``Size(frames) > 0``, so a
    run executes only the half whose inputs it was given (onnxruntime runs every
    node of a graph otherwise); each branch gives an empty tensor for the other
    half's output.

    Parameters
    ----------
    frame : ``frames (F, H, W, 3) uint8 -> channels (C, h, w)`` ModelProto.
    window : ``ring (S, C, h, w), slots (R, S) -> descriptors (N, D)`` ModelProto.
    enc : ``descriptors (N, D) -> encoding (E,)`` ModelProto.

    Returns
    -------
    ``(model, ring)``: the joined ``onnx.ModelProto`` (no metadata yet) and the
    ``edge.ring`` dict.
    """
    from onnx import TensorProto, compose, helper, numpy_helper

    f_in, f_out = _shape(frame.graph.input[0]), _shape(frame.graph.output[0])
    r_in = {v.name: _shape(v) for v in window.graph.input}
    if [v.name for v in frame.graph.input] != ["frames"] or [v.name for v in frame.graph.output] != ["channels"]:
        raise ModelError("a ring's per-frame graph maps 'frames' to 'channels'")
    if sorted(r_in) != ["ring", "slots"] or r_in["ring"][1:] != f_out:
        raise ModelError(f"a ring's window graph takes ring (S, {f_out}) and slots; got {r_in}")
    span, maps = int(f_in[0]), int(r_in["slots"][0])
    enc = compose.add_prefix(enc, "enc/", rename_inputs=False, rename_outputs=True)
    enc.ir_version = window.ir_version
    win = compose.add_prefix(window, "win/", rename_inputs=False, rename_outputs=False)
    win = compose.merge_models(win, enc, io_map=[("descriptors", "descriptors")])
    frm = compose.add_prefix(frame, "frame/", rename_inputs=False, rename_outputs=True)
    then_ = _branch(frm, "frame_half", "frame/channels", "frame/no_encoding", 1, True)
    else_ = _branch(win, "window_half", "enc/encoding", "win/no_channels", 3, False)
    e = _shape(win.graph.output[0])
    inputs, defaults = [], []
    for name, elem, dims in (("frames", TensorProto.UINT8, ["F", *f_in[1:]]),
                             ("ring", TensorProto.FLOAT, ["S", *f_out]),
                             ("slots", TensorProto.FLOAT, [maps, "S"])):
        inputs.append(helper.make_tensor_value_info(name, elem, dims))
        empty = np.zeros([d if isinstance(d, int) else 0 for d in dims],
                         np.uint8 if elem == TensorProto.UINT8 else np.float32)
        defaults.append(numpy_helper.from_array(empty, name))
    nodes = [
        helper.make_node("Size", ["frames"], ["frame_count"]),
        helper.make_node("Constant", [], ["zero"], value=numpy_helper.from_array(np.array(0, np.int64))),
        helper.make_node("Greater", ["frame_count", "zero"], ["is_frame"]),
        helper.make_node("If", ["is_frame"], ["channels", "encoding"], then_branch=then_,
                         else_branch=else_),
    ]
    outputs = [helper.make_tensor_value_info("channels", TensorProto.FLOAT, [None] * 3),
               helper.make_tensor_value_info("encoding", TensorProto.FLOAT, [None] * len(e))]
    graph = helper.make_graph(nodes, "ring", inputs, outputs, defaults)
    model = helper.make_model(graph, opset_imports=list(win.opset_import), producer_name="edge")
    model.ir_version = win.ir_version
    ring = {"span": span, "maps": maps, "slots": maps, "channels": [int(d) for d in f_out]}
    return model, ring


def ring_meta(ring: dict) -> str:
    """The ``edge.ring`` metadata value."""
    return json.dumps(ring, sort_keys=True)
