"""The fast HA encoder over word cells, as an ONNX graph (``edge graph build --cells``).

The two-stage search of :class:`edge.vocab.cells.WordCells` (best cell,
then best word of that cell) as a graph stage (:func:`add_cells_ha`), as a
stand-alone model ``descriptors (N, D) float32 -> encoding (K,) float32``
(:func:`cells_model`), and joined to a method's descriptor graph
(:func:`build_cells_model`: ``frames (WINDOW, 117, 208, 3) uint8 ->
encoding (K,) float32``, metadata ``edge.encoding`` = :data:`ENCODING`,
``edge.scoring`` = ``"chi2"`` and ``edge.tree`` = ``{"kind": "cells",
"sizes": [C, largest cell]}``), so :func:`edge.graphs.runtime.load_encoder`,
the index and the live pipeline take it as they take an HA model.  A
space-time method's model is a ring model, as :func:`edge.graphs.build.build_model`
makes it (:mod:`edge.graphs.ring_build`).

:func:`build_cells_model` checks what a user gives (``edge graph build
--method M --encoding ha --cells CELLS.npz [--vocab V.npz]``).  The cells
file holds the vocabulary's words and provenance, so the vocabulary itself
is optional; given, it must be the one the cells were made from (same
words).

Measured rejected alternatives (a vocabulary tree and residual levels) are
in docs/REALTIME.md, "Measured and rejected".
"""

from __future__ import annotations

import json

import numpy as np

from edge.errors import ConfigError, ModelError

#: Encoding name of the cells model's histograms (stored in models and the index;
#: models of earlier releases call it "ha_tree", which readers still accept).
ENCODING = "ha_cells"
SCORING = "chi2"


def add_cells_ha(g, descriptors: str, cells, count_zero: bool = False) -> str:
    """Append the two-stage search over a flat vocabulary's cells to builder ``g``.

    ``cells`` is an :class:`edge.vocab.cells.WordCells`.  ``MatMul`` with the
    ``C`` unit cell centres and ``ArgMax`` give each descriptor's cell; then,
    unrolled for every cell (no ``Loop``: onnxruntime's per-iteration cost
    was 15-20 % of the stage), the descriptors routed to it (``Equal``,
    ``Compress``) are scored against that cell's own words only (home and
    spilled, a ``(D, S_c)`` initialiser each), and the best column's word id
    is looked up (``ArgMax``, ``Gather``).  The words of all cells,
    concatenated, vote into the histogram (``ScatterElements`` with
    ``reduction="add"``).  Zero-norm descriptors vote 0 unless
    ``count_zero``: with non-negative words their votes, all for cell 0's
    first word, are taken back by count; with signed words each branch
    gathers its rows by index (``NonZero``, ``Gather``) and masks them.
    About ``2 * N * D * (C + S)`` FLOP, ``S`` the mean size of the
    descriptors' cells (0.17 GFLOP at 2275 x 136, K = 4000, C = 32,
    S = 270; 0.10 GFLOP on the fast model's 4 px grid, N = 1274).
    Returns the ``(K,) float32`` histogram.
    """
    from onnx import TensorProto, helper

    words, first, ids = cells.tables()
    centres = np.ascontiguousarray(cells.centres.T)  # (D, C)
    n_cells = centres.shape[1]
    # Non-negative words are means of non-negative descriptors: a descriptor is then zero
    # exactly when its sum is, which one more column of the centres' product gives
    # (a ReduceSumSquare over every descriptor costs more than the whole product).
    sums = not count_zero and bool(np.all(cells.vocabulary.words >= 0))
    if sums:
        centres = np.ascontiguousarray(np.c_[centres, np.ones(centres.shape[0], np.float32)])
    s = g.op("MatMul", [descriptors, g.const(centres, "cells_centres")], name="cells_s")
    axis1 = g.const(np.array([1], np.int64), "cells_axis1")
    if sums:
        total = g.op("Slice", [s, g.const(np.array([n_cells], np.int64), "cells_sum_at"),
                               g.const(np.array([n_cells + 1], np.int64), "cells_sum_end"), axis1],
                     name="cells_sum")
        s = g.op("Slice", [s, g.const(np.array([0], np.int64), "cells_start"),
                           g.const(np.array([n_cells], np.int64), "cells_end"), axis1],
                 name="cells_scores")
    cell = g.op("ArgMax", [s], axis=1, keepdims=0, name="cells_cell")
    axis0 = g.const(np.array([0], np.int64), "cells_axis0")
    # Every descriptor votes unless zero descriptors must be masked and cannot be told apart
    # by their sum: then each branch keeps its rows' indices for the mask.
    masked = not count_zero and not sums
    rows, votes_of = [], []
    for c in range(first.size - 1):
        lo, hi = int(first[c]), int(first[c + 1])
        eq = g.op("Equal", [cell, g.const(np.array(c, np.int64), f"cells_c{c}")], name=f"cells_eq{c}")
        if masked:
            idx = g.op("Squeeze", [g.op("NonZero", [eq], name=f"cells_nz{c}"), axis0],
                       name=f"cells_idx{c}")
            x = g.op("Gather", [descriptors, idx], axis=0, name=f"cells_x{c}")
            rows.append(idx)
        else:
            x = g.op("Compress", [descriptors, eq], axis=0, name=f"cells_x{c}")
        w = g.const(np.ascontiguousarray(words[:, lo:hi]), f"cells_words{c}")
        local = g.op("ArgMax", [g.op("MatMul", [x, w], name=f"cells_s{c}")], axis=1, keepdims=0,
                     name=f"cells_local{c}")
        votes_of.append(g.op("Gather", [g.const(ids[lo:hi], f"cells_ids{c}"), local], axis=0,
                             name=f"cells_word{c}"))
    word = g.op("Concat", votes_of, axis=0, name="cells_words")
    zeros = g.const(np.zeros(cells.k, np.float32), "cells_zeros")
    if masked:
        sq = g.op("ReduceSumSquare", [descriptors], axes=[1], keepdims=0, name="desc_sq")
        nz = g.op("Greater", [sq, g.const(np.zeros((), np.float32), "zero")])
        mask = g.op("Cast", [nz], to=TensorProto.FLOAT, name="desc_mask")
        votes = g.op("Gather", [mask, g.op("Concat", rows, axis=0, name="cells_rows")], axis=0,
                     name="cells_votes")
        return g.op("ScatterElements", [zeros, word, votes], axis=0, reduction="add",
                    name="cells_hist")
    votes = g.op("ConstantOfShape", [g.op("Shape", [word])],
                 value=helper.make_tensor("one", TensorProto.FLOAT, [1], [1.0]), name="cells_votes")
    hist = g.op("ScatterElements", [zeros, word, votes], axis=0, reduction="add", name="cells_hist")
    if count_zero:
        return hist
    # A zero descriptor scores 0 against every centre and word, so ArgMax (the first of
    # equal maxima) sends it to cell 0 and that cell's first word: take those votes back.
    first_word = np.zeros(cells.k, np.float32)
    first_word[int(ids[int(first[0])])] = 1.0
    n_zero = g.op("ReduceSum", [g.op("Cast", [g.op("Equal", [total, g.const(np.zeros((), np.float32),
                                                                            "zero")])],
                                     to=TensorProto.FLOAT)], keepdims=0, name="cells_n_zero")
    return g.op("Sub", [hist, g.op("Mul", [n_zero, g.const(first_word, "cells_first_word")])],
                name="cells_hist_nonzero")


def check_cells_match(cells, vocabulary, cells_name: str = "the word cells",
                      vocab_name: str = "the vocabulary") -> None:
    """Refuse ``cells`` (:class:`~edge.vocab.cells.WordCells`) not made from ``vocabulary``'s words."""
    a, b = cells.vocabulary.words_sha256(), vocabulary.words_sha256()
    if a != b:
        raise ModelError(
            f"{cells_name} were made from other words ({cells.k} x {cells.dim}, sha256 {a[:12]}) "
            f"than {vocab_name} ({vocabulary.k} x {vocabulary.dim}, sha256 {b[:12]}); make them "
            f"from this vocabulary with 'edge vocab cells --vocab {vocab_name}', or drop --vocab "
            "(the cells file holds its words)"
        )


def build_cells_model(method: str, encoding: str, cells, vocabulary=None,
                      params: dict | None = None, count_zero: bool = False,
                      temporal_pad: str | None = None, cells_name: str = "the word cells",
                      vocab_name: str = "the vocabulary"):
    """The fast ``onnx.ModelProto`` of ``method`` over ``cells`` (module docstring).

    Parameters
    ----------
    method : descriptor method; must be the cells' vocabulary's.
    encoding : must be ``"ha"`` (the cells are a hard-assignment search).
    cells : an :class:`edge.vocab.cells.WordCells`.
    vocabulary : optional :class:`edge.vocab.Vocabulary`; must hold the cells' words.
    params : descriptor parameters; default the vocabulary's; only the grid's spacing
        may differ (:func:`edge.graphs.build.model_params`: a sparser grid is a
        cheaper fast model over the same words).
    count_zero : count zero-norm descriptors.
    temporal_pad : ``"replicate"`` or ``"symmetric"``; default the method's own
        (:func:`edge.descriptors.temporal_pad_for`).
    cells_name, vocab_name : how to name the files in messages.
    """
    from edge.descriptors import canonical_method

    if encoding != "ha":
        raise ConfigError(
            f"--cells are a hard-assignment search over a flat vocabulary's words; they take "
            f"--encoding ha, not {encoding!r} (drop --cells for a {encoding} model)"
        )
    if vocabulary is not None:
        check_cells_match(cells, vocabulary, cells_name, vocab_name)
    from edge.graphs.build import model_params

    method = canonical_method(method)
    if canonical_method(cells.method) != method:
        raise ModelError(f"the word cells' vocabulary was trained on {cells.method} descriptors, "
                         f"not {method}; make cells of a {method} vocabulary")
    params = model_params(method, cells.params, params)
    return _join(method, cells, count_zero, temporal_pad, params=params)


def cells_model(cells, count_zero: bool = False, opset: int = 17, prefix: str = ""):
    """Stand-alone stage: ``descriptors (N, D) float32 -> encoding (K,) float32``.

    ``prefix`` starts every internal name (not the input and output), so the
    stage can be merged into a descriptor graph.
    """
    from onnx import TensorProto

    from edge.graphs.builder import GraphBuilder

    class _Builder(GraphBuilder):
        def fresh(self, hint: str) -> str:
            return prefix + super().fresh(hint)

    g = _Builder("encoder_ha_cells", opset=max(int(opset), 16))
    x = g.input("descriptors", TensorProto.FLOAT, ["N", cells.dim])
    y = add_cells_ha(g, x, cells, count_zero)
    g.output(y, "encoding", TensorProto.FLOAT, [cells.k])
    return g.model(doc="edge word-cells HA encoder")


def _join(method: str, cells, count_zero: bool, temporal_pad: str | None, descriptor=None,
          params: dict | None = None):
    """The descriptor graph of ``method`` (``params``, default the cells' own) followed by
    the cells stage."""
    from onnx import compose

    from edge.graphs import ring_build
    from edge.graphs.build import build_model, descriptor_graph, finish_model

    params = dict(cells.params if params is None else params)
    desc = descriptor if descriptor is not None else descriptor_graph(method, **params)
    # a space-time method becomes a ring model, as build_model makes it
    halves = ring_build.parts(method, **params) if descriptor is None else None
    # The flat model gives the checks and the metadata; its HA stage is then replaced
    # by the cells'.
    flat = build_model(method, "ha", cells.vocabulary, params=params, count_zero=count_zero,
                       descriptor=None if halves else desc, temporal_pad=temporal_pad)
    opset = next((o.version for o in desc.opset_import if o.domain in ("", "ai.onnx")), 17)
    enc = cells_model(cells, count_zero, opset=opset, prefix="enc/")
    enc.ir_version = desc.ir_version
    if halves is not None:
        model, _ = ring_build.ring_model(*halves, enc)
    else:
        model = compose.merge_models(desc, enc, io_map=[("descriptors", "descriptors")])
    meta = {p.key: p.value for p in flat.metadata_props}
    meta["edge.encoding"] = ENCODING
    meta["edge.scoring"] = SCORING
    meta["edge.tree"] = json.dumps({"kind": cells.kind, "sizes": cells.sizes,
                                    "strategy": "gather"}, sort_keys=True)
    return finish_model(model, meta, f"edge_{method}_{ENCODING}",
                        f"edge {method} descriptors with word-cells HA "
                        f"({' x '.join(map(str, cells.sizes))} words, chi2 scoring)")
