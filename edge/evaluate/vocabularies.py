"""Stage 2: one vocabulary per (route, held-out pass, method, encoding).

The leave-one-journey-out protocol (docs/METHOD.md) trains each route's
vocabulary without the query journey: for a route of P passes that is P
vocabularies per method and encoding, each fitted on the descriptor samples
(:func:`edge.evaluate.features.sample_descriptors`) of the other P - 1
passes by :func:`edge.vocab.fit.fit_vocabulary`, the same k-means as
``edge vocab train`` (Lloyd, ``iterations`` iterations, 20 as the
reference, initialised from K distinct samples chosen with the seed).

Each vocabulary is saved as an :class:`edge.vocab.model.Vocabulary` (words
plus provenance: route, ``trained_on`` pass ids, seed, sampling), so the
matching stage can check that no query was ever part of its vocabulary's
training (:func:`check_not_trained_on`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.errors import EvaluationError
from edge.evaluate import cache


@dataclass(frozen=True)
class VocabRef:
    """A trained vocabulary on disk: ``name`` is unique per route and method."""

    name: str
    encoding: str  # "ha", "vlad" or "ha_cells" (HA through the fast path's word cells)
    path: str  # the saved vocabulary (.npz of (K, D) float32 words)
    key: str
    cells: int = 0  # "ha_cells": cells of edge.vocab.cells.word_cells ...
    cells_seed: int = 0  # ... the seed of their k-means ...
    spill: float = 0.0  # ... their spill (a share of K) ...
    samples: tuple[str, ...] = ()  # ... chosen from the vocabulary's training samples (.npy)
    # descriptor parameters of the model the encodings stand for, as (name, value) pairs
    # (the fast model's grid, edge.vocab.cells.fast_params); () for the vocabulary's own
    params: tuple[tuple[str, object], ...] = ()


def cells_ref(ref: VocabRef, cells: int, seed: int = 0, spill: float = 0.0,
              samples=(), params: dict | None = None) -> VocabRef:
    """The fast encoder of the HA vocabulary ``ref``: the same words, searched in ``cells`` cells.

    Its encodings are :meth:`edge.vocab.cells.WordCells.encode` of
    ``word_cells(vocabulary, cells, seed, spill=spill, descriptors=...)``, the
    histogram the fast ONNX graph (:func:`edge.graphs.cells.build_cells_model`)
    computes; the spilled words are chosen from ``samples``, the ``.npy``
    descriptor samples the vocabulary was trained on (from the words alone
    when there are none).  ``params``: the fast model's descriptor parameters
    (:func:`edge.vocab.cells.fast_params`, its sparser grid), with which the
    passes are described for these encodings.
    """
    samples = tuple(str(p) for p in samples)
    grid = tuple(sorted((params or {}).items()))
    return VocabRef(name=f"{ref.name}-cells{cells}" + (f"-spill{spill:g}" if spill else "")
                    + "".join(f"-{k}{v}" for k, v in grid),
                    encoding="ha_cells", path=ref.path,
                    key=cache.key(stage="cells", vocab=ref.key, cells=cells, seed=seed,
                                  spill=float(spill), spill_from=bool(samples),
                                  **({"params": dict(grid)} if grid else {})),
                    cells=cells, cells_seed=seed, spill=float(spill), samples=samples,
                    params=grid)


#: The fitting recipe (bumped when it changes, so old cached vocabularies are not reused).
FIT_FORMAT = "edge.vocab.fit/1"


def vocab_ref(
    out: Path, route: str, held_out: str, method: str, encoding: str, k: int,
    sample_paths: list[Path], iterations: int, seed: int,
) -> VocabRef:
    """The :class:`VocabRef` (name, path, key) of one vocabulary, trained or not."""
    kk = cache.key(stage="vocab", method=method, encoding=encoding, k=k, iterations=iterations,
                   seed=seed, samples=sorted(Path(p).name for p in sample_paths),
                   fit=FIT_FORMAT)
    name = f"{route}-minus-{held_out}-{encoding}{k}"
    path = Path(out) / "vocabularies" / method / f"{name}-{kk}.npz"
    return VocabRef(name=name, encoding=encoding, path=str(path), key=kk)


def train(
    ref: VocabRef, method: str, route: str, trained_on: list[str], sample_paths: list[Path],
    k: int, iterations: int = 20, seed: int = 0,
) -> Path:
    """The vocabulary of ``trained_on`` passes from their samples; saves ``ref.path`` (cached).

    :func:`edge.vocab.fit.fit_vocabulary`, the k-means of ``edge vocab train``:
    the samples joined in pass-id order, zero-norm rows left out, Lloyd from
    K distinct samples, ``iterations`` iterations.
    """
    from edge.errors import ConfigError
    from edge.vocab.fit import fit_vocabulary

    path = Path(ref.path)
    if path.is_file():
        return path
    if len(trained_on) != len(sample_paths):
        raise EvaluationError(f"vocabulary {ref.name}: {len(trained_on)} training passes but "
                              f"{len(sample_paths)} sample files")
    samples = {str(pid): np.load(p) for pid, p in zip(trained_on, sample_paths, strict=True)}
    usable = sum(int(np.count_nonzero(np.einsum("ij,ij->i", s, s) > 0)) for s in samples.values())
    if usable < k:
        raise EvaluationError(
            f"vocabulary {ref.name} for {method}: {usable} training descriptors for K={k} "
            "words; sample more frames per pass or choose a smaller K"
        )
    try:
        vocab = fit_vocabulary(samples, method, int(k), int(seed), route, max_iter=iterations,
                               extra={"encoding": ref.encoding})
    except ConfigError as exc:
        raise EvaluationError(f"vocabulary {ref.name} for {method}: {exc}") from None
    return vocab.save(path)


def load_words(path: str | Path) -> np.ndarray:
    """The ``(K, D) float32`` words of a saved vocabulary."""
    from edge.vocab.model import Vocabulary

    return Vocabulary.load(path).words


def check_not_trained_on(path: str | Path, query_pass: str) -> None:
    """Raise ``ModelError`` when ``query_pass`` trained the vocabulary at ``path``.

    (:func:`edge.vocab.model.ensure_not_trained_on`; a vocabulary without a
    training record is refused too.)
    """
    from edge.vocab.model import Vocabulary, ensure_not_trained_on

    ensure_not_trained_on(Vocabulary.load(path), query_pass)
