"""One frame's descriptors encoded under many vocabularies at once.

Same definitions as the device's encoders (:mod:`edge.graphs.encoders`,
whose ``ha_encode`` / ``vlad_encode`` are the references these are tested
against): HA = histogram of raw counts of the word with the largest dot
product with the L2-normalised words; VLAD = per Euclidean-nearest word the
sum of residuals, word-major, one global L2 normalisation; zero-norm
descriptors are not counted.  What differs is only the arithmetic layout for
a workstation: the words of all vocabularies are stacked so one frame costs
one matrix product, and VLAD's residual sums are a one-hot matrix product
instead of a scatter-add (which is slow in NumPy).
"""

from __future__ import annotations

import numpy as np

from edge.encodings import normalised_words


class MultiEncoder:
    """Encode ``(N, D)`` descriptors under several HA / VLAD vocabularies.

    Parameters
    ----------
    vocabularies : list of ``(encoding, words (K, D))`` with encoding ``"ha"`` or ``"vlad"``.
    """

    def __init__(self, vocabularies: list[tuple[str, np.ndarray]]) -> None:
        self.parts = []
        blocks, biases = [], []
        start = 0
        for enc, words in vocabularies:
            w = np.asarray(words, dtype=np.float32)
            if enc == "ha":
                blocks.append(normalised_words(w))
                biases.append(np.zeros(len(w), np.float32))
            else:
                blocks.append(w)
                biases.append(-0.5 * np.einsum("ij,ij->i", w, w).astype(np.float32))
            self.parts.append((enc, w, start, start + len(w)))
            start += len(w)
        self.matrix = np.ascontiguousarray(np.concatenate(blocks).T) if blocks else None
        self.bias = np.concatenate(biases) if biases else None

    def __call__(self, descriptors: np.ndarray) -> list[np.ndarray]:
        """The encodings ``[(K,) or (K*D,) float32, ...]`` in the order of the vocabularies."""
        d = np.asarray(descriptors, dtype=np.float32)
        d = d[np.einsum("ij,ij->i", d, d) > 0]
        scores = d @ self.matrix + self.bias
        out = []
        for enc, w, a, b in self.parts:
            word = np.argmax(scores[:, a:b], axis=1)
            k = b - a
            if enc == "ha":
                out.append(np.bincount(word, minlength=k).astype(np.float32))
                continue
            onehot = np.zeros((k, len(d)), dtype=np.float32)
            onehot[word, np.arange(len(d))] = 1.0
            sums = (onehot @ d).astype(np.float64)
            counts = onehot.sum(axis=1, dtype=np.float64)
            v = (sums - counts[:, None] * w).ravel()
            out.append((v / max(np.linalg.norm(v), 1e-12)).astype(np.float32))
        return out
