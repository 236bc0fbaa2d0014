"""Encoder stages: hard assignment (HA) and VLAD as ONNX graph pieces.

Both stages can be added to any :class:`~edge.graphs.builder.GraphBuilder`
(:func:`add_ha`, :func:`add_vlad`) or built as a stand-alone model with
input ``descriptors`` and output ``encoding`` (:func:`ha_model`,
:func:`vlad_model`); :mod:`edge.graphs.build` joins them to a descriptor
graph so that one graph maps frames to an encoding.  The encodings are
defined, in NumPy, by :mod:`edge.encodings` (``ha_encode``,
``vlad_encode``), which the graphs are tested against.

HA graph: ``MatMul -> ArgMax -> ScatterElements(reduction="add")`` into
``K`` zeros, the words normalised once at build time.  VLAD graph:
``MatMul + bias -> ArgMax -> ScatterElements(reduction="add")`` of the
descriptors and of the counts, minus ``counts * words``.  Zero-norm
descriptors are masked out unless ``count_zero`` (see :mod:`edge.encodings`).
"""

from __future__ import annotations

import numpy as np

from edge.encodings import ENCODINGS, SCORING, check_words, normalised_words

# --------------------------------------------------------------------- graph stages


def _mask(g, x: str, count_zero: bool) -> str | None:
    """``(N,) float`` 1 where a descriptor has non-zero norm, or None when all count."""
    from onnx import TensorProto

    if count_zero:
        return None
    sq = g.op("ReduceSumSquare", [x], axes=[1], keepdims=0, name="desc_sq")
    nz = g.op("Greater", [sq, g.const(np.zeros((), np.float32), "zero")], name="desc_nonzero")
    return g.op("Cast", [nz], to=TensorProto.FLOAT, name="desc_mask")


def _ones_like_rows(g, a: str) -> str:
    from onnx import TensorProto, helper

    n = g.op("Shape", [a], name="n_desc")
    return g.op(
        "ConstantOfShape", [n], value=helper.make_tensor("one", TensorProto.FLOAT, [1], [1.0])
    )


def add_ha(g, descriptors: str, words, count_zero: bool = False) -> str:
    """Append the HA stage to builder ``g``.

    ``descriptors`` names a ``(N, D) float32`` tensor; returns the name of the
    ``(K,) float32`` histogram of raw counts.  ``words`` is ``(K, D)``.
    """
    wn = normalised_words(words)
    k = wn.shape[0]
    scores = g.op("MatMul", [descriptors, g.const(np.ascontiguousarray(wn.T), "ha_words_t")])
    a = g.op("ArgMax", [scores], axis=1, keepdims=0, name="ha_word")
    mask = _mask(g, descriptors, count_zero)
    votes = mask if mask is not None else _ones_like_rows(g, a)
    zeros = g.const(np.zeros(k, np.float32), "ha_zeros")
    return g.op("ScatterElements", [zeros, a, votes], axis=0, reduction="add", name="ha_hist")


def add_vlad(g, descriptors: str, words, count_zero: bool = False) -> str:
    """Append the VLAD stage to builder ``g``.

    ``descriptors`` names a ``(N, D) float32`` tensor; returns the name of the
    ``(K * D,) float32`` globally L2-normalised VLAD vector.
    """
    w = check_words(words)
    k, dim = w.shape
    bias = (-0.5 * np.einsum("ij,ij->i", w, w)).astype(np.float32)
    scores = g.op("MatMul", [descriptors, g.const(np.ascontiguousarray(w.T), "vlad_words_t")])
    scores = g.op("Add", [scores, g.const(bias, "vlad_bias")])
    a = g.op("ArgMax", [scores], axis=1, keepdims=0, name="vlad_word")
    mask = _mask(g, descriptors, count_zero)
    if mask is None:
        updates, votes = descriptors, _ones_like_rows(g, a)
    else:
        col = g.op("Unsqueeze", [mask, g.const(np.array([1], np.int64), "axis1")])
        updates, votes = g.op("Mul", [descriptors, col], name="vlad_kept"), mask
    # ScatterElements, not ScatterND: onnxruntime runs ScatterND's reduction in
    # parallel over the update rows and loses sums on repeated indices (seen with
    # 2 threads in onnxruntime 1.32), while ScatterElements' reduction is serial.
    rows = g.op("Unsqueeze", [a, g.const(np.array([1], np.int64), "axis1")], name="vlad_idx")
    rows = g.op("Expand", [rows, g.op("Shape", [descriptors])], name="vlad_idx_nd")
    sums = g.op(
        "ScatterElements",
        [g.const(np.zeros((k, dim), np.float32), "vlad_zeros"), rows, updates],
        axis=0,
        reduction="add",
        name="vlad_sums",
    )
    counts = g.op(
        "ScatterElements",
        [g.const(np.zeros(k, np.float32), "vlad_zero_counts"), a, votes],
        axis=0,
        reduction="add",
        name="vlad_counts",
    )
    counts = g.op("Unsqueeze", [counts, g.const(np.array([1], np.int64), "axis1")])
    centre = g.op("Mul", [counts, g.const(w, "vlad_words")], name="vlad_centres")
    resid = g.op("Sub", [sums, centre], name="vlad_resid")
    flat = g.op("Reshape", [resid, g.const(np.array([k * dim], np.int64), "vlad_len")])
    sq = g.op("ReduceSumSquare", [flat], keepdims=1, name="vlad_sq")
    norm = g.op("Sqrt", [sq])
    norm = g.op("Max", [norm, g.const(np.array([1e-12], np.float32), "eps")])
    return g.op("Div", [flat, norm], name="vlad")


def add_none(g, descriptors: str, dim: int) -> str:
    """The identity encoding of a one-descriptor method: ``(1, D) -> (D,)``."""
    return g.op("Reshape", [descriptors, g.const(np.array([dim], np.int64), "flat_len")])


def encoder_model(encoding: str, words=None, dim: int | None = None, count_zero: bool = False,
                  opset: int | None = None):
    """A stand-alone encoder ``onnx.ModelProto``: input ``descriptors`` ``(N, D)``,
    output ``encoding`` ``(E,)`` float32.

    ``encoding`` is ``"ha"`` or ``"vlad"`` (with ``words (K, D)``) or ``"none"``
    (with ``dim``; input ``(1, D)``).
    """
    from onnx import TensorProto

    from edge.errors import ConfigError
    from edge.graphs.builder import OPSET, GraphBuilder

    if encoding not in SCORING:
        raise ConfigError(f"unknown encoding {encoding!r}; choose one of {', '.join(ENCODINGS)}")
    g = GraphBuilder(f"encoder_{encoding}", opset=max(opset or OPSET, 16))
    if encoding == "none":
        if not dim:
            raise ConfigError("the 'none' encoding needs the descriptor dimension")
        x = g.input("descriptors", TensorProto.FLOAT, [1, int(dim)])
        y, e = add_none(g, x, int(dim)), int(dim)
    else:
        w = check_words(words)
        x = g.input("descriptors", TensorProto.FLOAT, ["N", w.shape[1]])
        if encoding == "ha":
            y, e = add_ha(g, x, w, count_zero), w.shape[0]
        else:
            y, e = add_vlad(g, x, w, count_zero), w.size
    g.output(y, "encoding", TensorProto.FLOAT, [e])
    return g.model(doc=f"edge {encoding} encoder")


def ha_model(words, count_zero: bool = False):
    """HA encoder model, ``descriptors (N, D) -> encoding (K,)`` raw counts."""
    return encoder_model("ha", words, count_zero=count_zero)


def vlad_model(words, count_zero: bool = False):
    """VLAD encoder model, ``descriptors (N, D) -> encoding (K * D,)`` unit norm."""
    return encoder_model("vlad", words, count_zero=count_zero)
