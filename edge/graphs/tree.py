"""The vocabulary-tree hard assignment ("ha_tree") as an ONNX graph stage.

Computes :func:`edge.vocab.tree.tree_encode`: each descriptor descends the
tree (:mod:`edge.vocab.tree`) choosing at every level the child with the
largest dot product, and the histogram of the leaves is the encoding
``(b ** L,) float32`` of raw counts, scored with chi2 like the flat HA.

Graph, per level ``l`` (``N`` descriptors ``(N, D)``, branching ``b``):

- level 0: ``MatMul`` with the root's ``b`` children ``(D, b)``, ``ArgMax``;
- level ``l >= 1``, ``strategy="gather"``: ``Gather`` the chosen node's
  children, stored transposed ``(b ** l, D, b)``, per descriptor
  (``(N, D, b)``), a batched ``MatMul`` ``(N, 1, D) @ (N, D, b)``, ``ArgMax``;
  ``strategy="dense"`` computes level 1 against all ``b ** 2`` centres with
  one ``MatMul`` and picks the chosen node's ``b`` scores with
  ``GatherElements`` (deeper levels always gather);
- the word ``node * b + child`` (int64), then ``ScatterElements(add)`` of
  one vote per non-zero descriptor into ``b ** L`` zeros.

A residual vocabulary (``kind="residual"``, :mod:`edge.vocab.tree`) needs
no gathered children: level 0 is ``MatMul`` with the unit coarse centres and
``ArgMax``; each later level ``Gather``s the chosen ``(D,)`` centre per
descriptor, subtracts it, and takes the ``ArgMax`` of ``MatMul`` with the
level's codebook minus half its squared norms (Euclidean nearest).  At 256 x
16 words that is 2 x 2275 x 272 x 136 = 0.17 GFLOP, all in dense ``MatMul``s.

Measured on one x86 core with onnxruntime (``tools/bench/bench_realtime.py``):
the gathered tree levels are slow (about 4 ms each: a batched ``MatMul`` of
2275 products of ``1 x 136 x 16``), the residual stages about 2 ms in all.

Cost of a tree at 16 x 16 x 16 and 2275 x 136 descriptors: about 3 x 2 x 2275 x 16 x
136 = 30 MFLOP of dot products (flat HA-4000: 2.5 GFLOP) plus moving the
gathered children, ``N * b * D * 4`` bytes (20 MB) per gathered level.

:func:`tree_model` is the stand-alone stage (input ``descriptors (N, D)``,
output ``encoding``); :func:`build_tree_model` joins it to a method's
descriptor graph with the metadata of :func:`edge.graphs.build.build_model`
(``edge.encoding`` = ``"ha_tree"``, ``edge.scoring`` = ``"chi2"``, and
``edge.tree`` = ``{"branching", "depth"}``), so :func:`edge.graphs.runtime.load_encoder`,
the index and the live pipeline take it as they take an HA model.
"""

from __future__ import annotations

import json

import numpy as np

from edge.errors import ConfigError, ModelError
from edge.vocab.tree import check_levels, levels_kind, n_words

ENCODING = "ha_tree"
SCORING = "chi2"
STRATEGIES = ("gather", "dense")


def _i64(values) -> np.ndarray:
    return np.asarray(values, dtype=np.int64)


def add_tree_ha(g, descriptors: str, levels, count_zero: bool = False,
                strategy: str = "gather") -> str:
    """Append the tree HA stage to builder ``g``.

    ``descriptors`` names an ``(N, D) float32`` tensor; returns the name of
    the ``(b ** L,) float32`` histogram of raw counts.
    """

    if strategy not in STRATEGIES:
        raise ConfigError(f"unknown tree strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")
    levels = check_levels(levels)
    if levels_kind(levels) == "residual":
        return add_residual_ha(g, descriptors, levels, count_zero)
    b, dim = levels[0].shape[1], levels[0].shape[2]
    root = np.ascontiguousarray(levels[0][0].T)  # (D, b)
    s = g.op("MatMul", [descriptors, g.const(root, "tree_l0")], name="tree_s0")
    node = g.op("ArgMax", [s], axis=1, keepdims=0, name="tree_n0")  # (N,) int64
    x3 = g.op("Unsqueeze", [descriptors, g.const(_i64([1]), "axis1")], name="tree_x3")  # (N,1,D)
    b_const = g.const(np.int64(b), "tree_b")
    for lv in range(1, len(levels)):
        cent = levels[lv]  # (b**lv, b, D)
        if strategy == "dense" and lv == 1:
            flat = np.ascontiguousarray(cent.reshape(-1, dim).T)  # (D, b*b)
            sc = g.op("MatMul", [descriptors, g.const(flat, "tree_l1_all")], name="tree_s1_all")
            sc = g.op("Reshape", [sc, g.const(_i64([-1, cent.shape[0], b]), "tree_shape")])
            idx = g.op("Unsqueeze", [node, g.const(_i64([1, 2]), "axes12")], name="tree_idx")
            idx = g.op("Expand", [idx, g.const(_i64([1, 1, b]), "tree_expand")])
            sc = g.op("GatherElements", [sc, idx], axis=1, name="tree_s1")  # (N, 1, b)
        else:
            table = g.const(np.ascontiguousarray(cent.transpose(0, 2, 1)), f"tree_l{lv}")
            kids = g.op("Gather", [table, node], axis=0, name=f"tree_kids{lv}")  # (N, D, b)
            sc = g.op("MatMul", [x3, kids], name=f"tree_s{lv}")  # (N, 1, b)
        child = g.op("ArgMax", [sc], axis=2, keepdims=0)  # (N, 1)
        child = g.op("Squeeze", [child, g.const(_i64([1]), "axis1")])
        node = g.op("Add", [g.op("Mul", [node, b_const]), child], name=f"tree_n{lv}")
    return _histogram(g, descriptors, node, n_words(levels), count_zero)


def add_residual_ha(g, descriptors: str, levels, count_zero: bool = False) -> str:
    """Append the residual-vocabulary HA stage (module docstring) to builder ``g``.

    ``descriptors`` names ``(N, D) float32``; returns the ``(K,) float32`` histogram.
    """
    from edge.vocab.tree import _unit

    levels = check_levels(levels)
    coarse = np.ascontiguousarray(_unit(levels[0]).T)  # (D, K_0)
    s = g.op("MatMul", [descriptors, g.const(coarse, "res_l0")], name="res_s0")
    c = g.op("ArgMax", [s], axis=1, keepdims=0, name="res_c0")
    word = c
    r = g.op("Sub", [descriptors, g.op("Gather", [g.const(levels[0], "res_c0_table"), c], axis=0)],
             name="res_r1")
    for lv in range(1, len(levels)):
        book = levels[lv]
        bias = (-0.5 * np.einsum("ij,ij->i", book, book)).astype(np.float32)
        s = g.op("MatMul", [r, g.const(np.ascontiguousarray(book.T), f"res_l{lv}")])
        s = g.op("Add", [s, g.const(bias, f"res_bias{lv}")], name=f"res_s{lv}")
        c = g.op("ArgMax", [s], axis=1, keepdims=0, name=f"res_c{lv}")
        word = g.op("Add", [g.op("Mul", [word, g.const(np.int64(len(book)), "res_k")]), c],
                    name=f"res_w{lv}")
        if lv + 1 < len(levels):
            table = g.const(book, f"res_c{lv}_table")
            r = g.op("Sub", [r, g.op("Gather", [table, c], axis=0)], name=f"res_r{lv + 1}")
    return _histogram(g, descriptors, word, n_words(levels), count_zero)


def add_cells_ha(g, descriptors: str, cells, count_zero: bool = False) -> str:
    """Append the two-stage search over a flat vocabulary's cells to builder ``g``.

    ``cells`` is an :class:`edge.vocab.tree.WordCells`.  ``MatMul`` with the
    ``C`` unit cell centres and ``ArgMax`` give each descriptor's cell; then,
    unrolled for every cell (no ``Loop``: onnxruntime's per-iteration cost
    was 15-20 % of the stage), the descriptors routed to it (``Equal``,
    ``NonZero``, ``Gather``) are scored against that cell's own words only
    (home and spilled, a ``(D, S_c)`` initialiser each), and the best
    column's word id is looked up (``ArgMax``, ``Gather``).  The words of
    all cells, concatenated, vote into the histogram (``ScatterElements``
    with ``reduction="add"``; zero-norm descriptors vote 0 unless
    ``count_zero``).  About ``2 * N * D * (C + S)`` FLOP, ``S`` the mean
    size of the descriptors' cells (0.17 GFLOP at 2275 x 136, K = 4000,
    C = 32, S = 270).  Returns the ``(K,) float32`` histogram.
    """
    from onnx import TensorProto, helper

    words, first, ids = cells.tables()
    centres = np.ascontiguousarray(cells.centres.T)  # (D, C)
    s = g.op("MatMul", [descriptors, g.const(centres, "cells_centres")], name="cells_s")
    cell = g.op("ArgMax", [s], axis=1, keepdims=0, name="cells_cell")
    axis0 = g.const(np.array([0], np.int64), "cells_axis0")
    rows, votes_of = [], []
    for c in range(first.size - 1):
        lo, hi = int(first[c]), int(first[c + 1])
        eq = g.op("Equal", [cell, g.const(np.array(c, np.int64), f"cells_c{c}")], name=f"cells_eq{c}")
        idx = g.op("Squeeze", [g.op("NonZero", [eq], name=f"cells_nz{c}"), axis0], name=f"cells_idx{c}")
        x = g.op("Gather", [descriptors, idx], axis=0, name=f"cells_x{c}")
        w = g.const(np.ascontiguousarray(words[:, lo:hi]), f"cells_words{c}")
        local = g.op("ArgMax", [g.op("MatMul", [x, w], name=f"cells_s{c}")], axis=1, keepdims=0,
                     name=f"cells_local{c}")
        votes_of.append(g.op("Gather", [g.const(ids[lo:hi], f"cells_ids{c}"), local], axis=0,
                             name=f"cells_word{c}"))
        rows.append(idx)
    word = g.op("Concat", votes_of, axis=0, name="cells_words")
    if count_zero:
        votes = g.op("ConstantOfShape", [g.op("Shape", [word])],
                     value=helper.make_tensor("one", TensorProto.FLOAT, [1], [1.0]), name="cells_votes")
    else:
        sq = g.op("ReduceSumSquare", [descriptors], axes=[1], keepdims=0, name="desc_sq")
        nz = g.op("Greater", [sq, g.const(np.zeros((), np.float32), "zero")])
        mask = g.op("Cast", [nz], to=TensorProto.FLOAT, name="desc_mask")
        votes = g.op("Gather", [mask, g.op("Concat", rows, axis=0, name="cells_rows")], axis=0,
                     name="cells_votes")
    zeros = g.const(np.zeros(cells.k, np.float32), "tree_zeros")
    return g.op("ScatterElements", [zeros, word, votes], axis=0, reduction="add", name="tree_hist")


def add_stage(g, descriptors: str, tree, count_zero: bool = False,
              strategy: str = "gather") -> str:
    """The HA stage of ``tree``: :class:`~edge.vocab.tree.WordCells`, a
    :class:`~edge.vocab.tree.VocabularyTree`, or bare tree/residual levels."""
    if getattr(tree, "kind", None) == "cells":
        return add_cells_ha(g, descriptors, tree, count_zero)
    levels = getattr(tree, "levels", tree)
    return add_tree_ha(g, descriptors, levels, count_zero, strategy)


def _histogram(g, descriptors: str, word: str, k: int, count_zero: bool) -> str:
    """``(k,)`` counts of ``word`` ``(N,) int64``, zero-norm descriptors left out unless ``count_zero``."""
    from onnx import TensorProto, helper

    node = word
    if count_zero:
        n = g.op("Shape", [node])
        votes = g.op("ConstantOfShape", [n],
                     value=helper.make_tensor("one", TensorProto.FLOAT, [1], [1.0]))
    else:
        sq = g.op("ReduceSumSquare", [descriptors], axes=[1], keepdims=0, name="desc_sq")
        nz = g.op("Greater", [sq, g.const(np.zeros((), np.float32), "zero")])
        votes = g.op("Cast", [nz], to=TensorProto.FLOAT, name="desc_mask")
    zeros = g.const(np.zeros(k, np.float32), "tree_zeros")
    return g.op("ScatterElements", [zeros, node, votes], axis=0, reduction="add", name="tree_hist")


def tree_model(tree, count_zero: bool = False, strategy: str = "gather", opset: int = 17,
               prefix: str = ""):
    """Stand-alone stage: ``descriptors (N, D) float32 -> encoding (K,) float32``.

    ``tree``: as :func:`add_stage`.  ``prefix`` starts every internal name (not
    the input and output), so the stage can be merged into another graph
    (``onnx.compose.add_prefix`` does not rename a ``Loop`` body's outer-scope
    references).
    """
    from onnx import TensorProto

    from edge.graphs.builder import GraphBuilder

    class _Builder(GraphBuilder):
        def fresh(self, hint: str) -> str:
            return prefix + super().fresh(hint)

    if getattr(tree, "kind", None) == "cells":
        dim, k = tree.dim, tree.k
    else:
        levels = check_levels(getattr(tree, "levels", tree))
        dim, k = levels[0].shape[-1], n_words(levels)
    g = _Builder("encoder_ha_tree", opset=max(int(opset), 16))
    x = g.input("descriptors", TensorProto.FLOAT, ["N", dim])
    y = add_stage(g, x, tree, count_zero, strategy)
    g.output(y, "encoding", TensorProto.FLOAT, [k])
    return g.model(doc="edge vocabulary-tree HA encoder")


def build_tree_model(method: str, tree, count_zero: bool = False, strategy: str = "gather",
                     descriptor=None, temporal_pad: str | None = None):
    """One model ``frames (WINDOW, 117, 208, 3) uint8 -> encoding (b ** L,) float32``.

    ``tree`` is an :class:`edge.vocab.tree.WordCells` or
    :class:`~edge.vocab.tree.VocabularyTree` of ``method``; the
    descriptor graph is built with the tree's parameters (or ``descriptor``,
    a ``ModelProto`` with the same input and output).  The metadata are those
    of :func:`edge.graphs.build.build_model` (``temporal_pad`` as there) with
    ``edge.encoding`` = ``"ha_tree"`` and ``edge.tree``.
    """
    import onnx
    from onnx import compose

    from edge.graphs.build import build_model, canonical_method, descriptor_graph

    method = canonical_method(method)
    if canonical_method(tree.method) != method:
        raise ModelError(f"the vocabulary tree was trained on {tree.method} descriptors, not "
                         f"{method}; train one for {method}")
    desc = descriptor if descriptor is not None else descriptor_graph(method, **tree.params)
    # The flat model gives the checks and the metadata; its HA stage is then replaced
    # by the tree's.
    flat = build_model(method, "ha", tree.vocabulary, count_zero=count_zero, descriptor=desc,
                       temporal_pad=temporal_pad)
    opset = next((o.version for o in desc.opset_import if o.domain in ("", "ai.onnx")), 17)
    enc = tree_model(tree, count_zero, strategy, opset=opset, prefix="enc/")
    enc.ir_version = desc.ir_version
    model = compose.merge_models(desc, enc, io_map=[("descriptors", "descriptors")])
    meta = {p.key: p.value for p in flat.metadata_props}
    meta["edge.encoding"] = ENCODING
    meta["edge.scoring"] = SCORING
    meta["edge.tree"] = json.dumps({"kind": tree.kind, "sizes": tree.sizes,
                                    "strategy": strategy}, sort_keys=True)
    del model.metadata_props[:]
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.graph.name = f"edge_{method}_{ENCODING}"
    model.producer_name = "edge"
    model.doc_string = (f"edge {method} descriptors with {tree.kind} vocabulary HA "
                        f"({' x '.join(map(str, tree.sizes))} words, chi2 scoring)")
    onnx.checker.check_model(model)
    return model
