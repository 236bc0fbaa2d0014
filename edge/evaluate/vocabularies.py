"""Stage 2: one vocabulary per (route, held-out pass, method, encoding).

The leave-one-journey-out protocol (docs/METHOD.md) trains each route's
vocabulary without the query journey: for a route of P passes that is P
vocabularies per method and encoding, each trained by k-means on the
descriptor samples (:func:`edge.evaluate.features.sample_descriptors`) of
the other P - 1 passes.  k-means: Lloyd's algorithm, ``iterations``
iterations (20, as the reference), initialised from K distinct samples
chosen with the seed (``sklearn.cluster.KMeans(init="random", n_init=1)``).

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


def cells_ref(ref: VocabRef, cells: int, seed: int = 0, spill: float = 0.0,
              samples=()) -> VocabRef:
    """The fast encoder of the HA vocabulary ``ref``: the same words, searched in ``cells`` cells.

    Its encodings are :meth:`edge.vocab.cells.WordCells.encode` of
    ``word_cells(vocabulary, cells, seed, spill=spill, descriptors=...)``, the
    histogram the fast ONNX graph (:func:`edge.graphs.cells.build_cells_model`)
    computes; the spilled words are chosen from ``samples``, the ``.npy``
    descriptor samples the vocabulary was trained on (from the words alone
    when there are none).
    """
    samples = tuple(str(p) for p in samples)
    return VocabRef(name=f"{ref.name}-cells{cells}" + (f"-spill{spill:g}" if spill else ""),
                    encoding="ha_cells", path=ref.path,
                    key=cache.key(stage="cells", vocab=ref.key, cells=cells, seed=seed,
                                  spill=float(spill), spill_from=bool(samples)),
                    cells=cells, cells_seed=seed, spill=float(spill), samples=samples)


def vocab_ref(
    out: Path, route: str, held_out: str, method: str, encoding: str, k: int,
    sample_paths: list[Path], iterations: int, seed: int,
) -> VocabRef:
    """The :class:`VocabRef` (name, path, key) of one vocabulary, trained or not."""
    kk = cache.key(stage="vocab", method=method, encoding=encoding, k=k, iterations=iterations,
                   seed=seed, samples=sorted(Path(p).name for p in sample_paths))
    name = f"{route}-minus-{held_out}-{encoding}{k}"
    path = Path(out) / "vocabularies" / method / f"{name}-{kk}.npz"
    return VocabRef(name=name, encoding=encoding, path=str(path), key=kk)


def train(
    ref: VocabRef, method: str, route: str, trained_on: list[str], sample_paths: list[Path],
    k: int, iterations: int = 20, seed: int = 0,
) -> Path:
    """k-means on the samples of ``trained_on`` passes; saves ``ref.path`` (cached)."""
    from sklearn.cluster import KMeans

    from edge.vocab.model import Vocabulary

    path = Path(ref.path)
    if path.is_file():
        return path
    data = np.concatenate([np.load(p) for p in sample_paths]).astype(np.float32)
    if len(data) < k:
        raise EvaluationError(
            f"vocabulary {ref.name} for {method}: {len(data)} training descriptors for K={k} "
            "words; sample more frames per pass or choose a smaller K"
        )
    km = KMeans(n_clusters=k, init="random", n_init=1, max_iter=iterations, tol=0.0,
                random_state=seed, algorithm="lloyd").fit(data)
    vocab = Vocabulary(
        words=km.cluster_centers_.astype(np.float32), method=method, trained_on=list(trained_on),
        route=route, seed=seed, source="kmeans",
        sampling={"n_samples": int(len(data))},
        extra={"iterations": iterations, "inertia": float(km.inertia_), "encoding": ref.encoding},
    )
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
