"""The fast encoder model from word cells (``edge graph build --cells``).

:func:`build_cells_model` checks what a user gives (``edge graph build
--method M --encoding ha --cells CELLS.npz [--vocab V.npz]``) and builds
the model with :func:`edge.graphs.tree.build_tree_model`: the descriptor
graph followed by the two-stage HA search over the cells of
:func:`edge.vocab.tree.word_cells` (``frames (WINDOW, 117, 208, 3) uint8
-> encoding (K,) float32``, metadata ``edge.encoding = "ha_tree"``, chi2
scoring).  The cells file holds the vocabulary's words and provenance, so
the vocabulary itself is optional; given, it must be the one the cells were
made from (same words).
"""

from __future__ import annotations

from edge.errors import ConfigError, ModelError


def check_cells_match(cells, vocabulary, cells_name: str = "the word cells",
                      vocab_name: str = "the vocabulary") -> None:
    """Refuse ``cells`` (:class:`~edge.vocab.tree.WordCells`) not made from ``vocabulary``'s words."""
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
    cells : an :class:`edge.vocab.tree.WordCells`.
    vocabulary : optional :class:`edge.vocab.Vocabulary`; must hold the cells' words.
    params : descriptor parameters; must be the vocabulary's if given.
    count_zero : count zero-norm descriptors.
    temporal_pad : ``"replicate"`` or ``"symmetric"``; default the method's own
        (:func:`edge.graphs.build.temporal_pad_for`).
    cells_name, vocab_name : how to name the files in messages.
    """
    from edge.graphs.build import canonical_method
    from edge.graphs.tree import build_tree_model

    if encoding != "ha":
        raise ConfigError(
            f"--cells are a hard-assignment search over a flat vocabulary's words; they take "
            f"--encoding ha, not {encoding!r} (drop --cells for a {encoding} model)"
        )
    if vocabulary is not None:
        check_cells_match(cells, vocabulary, cells_name, vocab_name)
    method = canonical_method(method)
    if params is not None and dict(params) != dict(cells.params):
        raise ModelError(
            f"descriptor parameters {params} differ from those of the cells' vocabulary "
            f"{cells.params}; build with the vocabulary's parameters (drop --param) or retrain it"
        )
    return build_tree_model(method, cells, count_zero=count_zero, temporal_pad=temporal_pad)
