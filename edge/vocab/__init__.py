"""Vocabularies: visual words for HA and VLAD, with the record of what trained them.

- :class:`Vocabulary` (``words (K, D) float32`` + provenance), ``.save`` /
  ``Vocabulary.load`` (``.npz``): :mod:`edge.vocab.model`, NumPy only.
- :func:`ensure_not_trained_on`: refuse a query pass the vocabulary saw.
- :func:`train_vocabulary`: k-means on sampled descriptors (scikit-learn),
  :mod:`edge.vocab.train`.
- :func:`import_mat`: the reference code's ``VWords`` from a ``.mat`` file
  (SciPy), :mod:`edge.vocab.matlab`.
- The fast path's word cells (a flat vocabulary's words grouped for a
  two-stage search, with spilled words): :func:`edge.vocab.cells.word_cells`,
  and from a vocabulary's own training passes :mod:`edge.vocab.cells`
  (``edge vocab cells``).
"""

from __future__ import annotations

from edge.vocab.model import Vocabulary, ensure_not_trained_on


def train_vocabulary(*args, **kwargs) -> Vocabulary:
    """See :func:`edge.vocab.train.train_vocabulary` (imported on first use: needs scikit-learn)."""
    from edge.vocab.train import train_vocabulary as train

    return train(*args, **kwargs)


def import_mat(*args, **kwargs) -> Vocabulary:
    """See :func:`edge.vocab.matlab.import_mat` (imported on first use: needs SciPy)."""
    from edge.vocab.matlab import import_mat as imp

    return imp(*args, **kwargs)


def load_vocabulary(path) -> Vocabulary:
    """``Vocabulary.load(path)``."""
    return Vocabulary.load(path)


__all__ = ["Vocabulary", "ensure_not_trained_on", "import_mat", "load_vocabulary", "train_vocabulary"]
