"""Word cells of a flat HA vocabulary from its own training passes (``edge vocab cells``).

:func:`edge.vocab.tree.word_cells` groups a flat vocabulary's words into
cells for the fast two-stage assignment, and chooses the *spilled* words
(words also searched in a neighbouring cell) either from training
descriptors or from the words alone.  :func:`make_cells` adds what a user
needs around it:

- the descriptors are drawn from the vocabulary's *own training passes*
  (:func:`ensure_trained_on` refuses any other pass: spill chosen on the
  passes the model will be judged on would flatter it, and the
  leave-one-journey-out protocol would no longer hold), with the sampling
  the vocabulary recorded (:func:`edge.vocab.train.sample_pass`: frames per
  pass, descriptors per frame, engine and seed), so by default they are the
  very descriptors that trained it;
- a :class:`CellsReport` of what came out: cells, spilled memberships, the
  mean number of words a descriptor is compared with, and the agreement
  with the exact HA on those descriptors.

Build-time only: needs scikit-learn.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from edge.errors import ConfigError, ModelError, PassError
from edge.vocab.model import Vocabulary
from edge.vocab.tree import FAST_CELLS, FAST_SPILL, WordCells, word_cells


@dataclass(frozen=True)
class CellsReport:
    """Word cells and how they search.

    Attributes
    ----------
    cells : the :class:`~edge.vocab.tree.WordCells`.
    descriptors : non-zero descriptors that chose the spill and measured the
        cells (0: spill chosen from the words alone).
    passes : ids of the passes they were drawn from.
    mean_words : mean words a descriptor is compared with in its cell (home
        and spilled), over those descriptors; ``None`` without descriptors.
    agreement : share of those descriptors whose two-stage word is their exact
        HA word (:meth:`WordCells.agreement`); ``None`` without descriptors.
        They are the descriptors the spill was chosen from, so it is the
        cells' agreement on their training data.
    """

    cells: WordCells
    descriptors: int = 0
    passes: tuple[str, ...] = ()
    mean_words: float | None = None
    agreement: float | None = None

    n_cells = property(lambda self: len(self.cells.centres), doc="cells C")
    spilled = property(lambda self: len(self.cells.spill), doc="spilled memberships M")

    def mean_cell_size(self) -> float:
        """Mean words per cell (home and spilled), ``(K + M) / C``."""
        return float(self.cells.cell_sizes().mean())


def ensure_trained_on(vocabulary: Vocabulary, pass_ids: Iterable[str]) -> None:
    """Refuse pass ids that did not train ``vocabulary`` (or a vocabulary without that record).

    Raises
    ------
    ConfigError
        naming the passes and the vocabulary's training passes.
    """
    ids = [str(p) for p in pass_ids]
    what = f"the {vocabulary.method} vocabulary (K={vocabulary.k}, route {vocabulary.route})"
    if vocabulary.trained_on is None:
        raise ConfigError(
            f"{what} does not record which passes trained it, so passes "
            f"{', '.join(ids)} cannot be shown to be its training passes; re-import it with "
            "--trained-on PASS_ID,..., or choose the spill from the words alone (no --passes)"
        )
    other = [p for p in ids if p not in vocabulary.trained_on]
    if other:
        raise ConfigError(
            f"pass {', '.join(other)} did not train {what} (trained on "
            f"{', '.join(vocabulary.trained_on)}); the spill is chosen from the vocabulary's own "
            "training passes only, never from passes it will be judged on"
        )


def training_descriptors(vocabulary: Vocabulary, passes, frames_per_pass: int | None = None,
                         descriptors_per_frame: int | None = None, engine: str | None = None,
                         show_progress: bool = True) -> tuple[np.ndarray, tuple[str, ...]]:
    """Descriptors of ``passes`` (directories or readers) sampled as ``vocabulary`` was trained.

    ``frames_per_pass``, ``descriptors_per_frame`` and ``engine`` default to
    the vocabulary's recorded sampling (800, 200 and ``"reference"`` when it
    records none); the seed is the vocabulary's.  Returns the non-zero
    descriptors ``(N, D) float32`` and the pass ids.
    """
    from edge.graphs.build import temporal_pad_for
    from edge.vocab.train import _open, describer, sample_pass

    sampling = vocabulary.sampling or {}
    fpp = int(frames_per_pass if frames_per_pass is not None
              else sampling.get("frames_per_pass", 800))
    dpf = int(descriptors_per_frame if descriptors_per_frame is not None
              else sampling.get("descriptors_per_frame", 200))
    engine = engine or sampling.get("engine") or "reference"
    for name, value in (("frames_per_pass", fpp), ("descriptors_per_frame", dpf)):
        if value < 1:
            raise ConfigError(f"{name} must be a positive integer, got {value}")
    readers = [_open(p) for p in passes]
    if not readers:
        raise ConfigError("no passes given to sample descriptors from")
    ids = tuple(str(r.meta.get("pass_id")) for r in readers)
    if len(set(ids)) != len(ids):
        raise ConfigError(f"pass ids repeat among the given passes: {', '.join(ids)}")
    ensure_trained_on(vocabulary, ids)
    for r, pid in zip(readers, ids, strict=True):
        if not r.meta.get("complete", False):
            raise PassError(f"pass {pid} is incomplete; finish or recover it ('edge pass recover') first")
    describe, window = describer(vocabulary.method, dict(vocabulary.params), engine)
    pad = sampling.get("temporal_pad") or temporal_pad_for(vocabulary.method)
    seed = int(vocabulary.seed or 0)
    d = np.concatenate([sample_pass(r, describe, window, fpp, dpf, seed, show_progress,
                                    temporal_pad=pad) for r in readers])
    if d.shape[1] != vocabulary.dim:
        raise ModelError(f"{vocabulary.method} descriptors of these passes are {d.shape[1]}-d but "
                         f"the vocabulary's words are {vocabulary.dim}-d; use the vocabulary's "
                         "own parameters")
    return d[np.einsum("ij,ij->i", d, d) > 0], ids


def make_cells(vocabulary: Vocabulary, passes=(), cells: int = FAST_CELLS,
               spill: float = FAST_SPILL, seed: int = 0, max_iter: int = 20,
               frames_per_pass: int | None = None, descriptors_per_frame: int | None = None,
               engine: str | None = None, show_progress: bool = True) -> CellsReport:
    """The word cells of ``vocabulary`` and their report (module docstring).

    ``passes`` (the vocabulary's training passes; empty: the spill is chosen
    from the words alone and nothing is measured), ``cells``, ``spill``,
    ``seed`` and ``max_iter`` as :func:`edge.vocab.tree.word_cells`; the
    sampling as :func:`training_descriptors`.
    """
    passes = list(passes)
    if not passes:
        return CellsReport(word_cells(vocabulary, cells=cells, seed=seed, max_iter=max_iter,
                                      spill=spill))
    d, ids = training_descriptors(vocabulary, passes, frames_per_pass, descriptors_per_frame,
                                  engine, show_progress)
    if not len(d):
        raise ConfigError(f"passes {', '.join(ids)} gave no non-zero descriptors; sample more "
                          "(--frames-per-pass, --descriptors-per-frame)")
    wc = word_cells(vocabulary, cells=cells, seed=seed, max_iter=max_iter, spill=spill,
                    descriptors=d)
    return CellsReport(wc, descriptors=int(len(d)), passes=ids,
                       mean_words=wc.mean_words_searched(d), agreement=wc.agreement(d))
