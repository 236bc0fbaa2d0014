"""The encodings of a frame's descriptors, in NumPy: HA and VLAD (the definitions).

An encoder turns the dense descriptors of one frame, ``(N, D) float32``,
into that frame's encoding, ``(E,) float32``.  These functions *define* the
encodings; the ONNX stages of :mod:`edge.graphs.encoders` (what the device
runs, and what the evaluation runs too) are tested against them.  NumPy only: importable on the device and by
every layer above it.

HA (docs/METHOD.md, "Vocabularies and encodings"; paper section 3.2)
    Each descriptor goes to the word with the largest dot product between the
    L2-normalised descriptor and the L2-normalised words; the encoding is the
    histogram of raw counts, ``(K,)``.  Scaling a descriptor does not change
    its arg-max, so the descriptor is used as given and only the words are
    normalised.  Scored with chi2.

VLAD (Jegou et al., CVPR 2010; VLFeat ``vl_vlad`` defaults)
    Each descriptor goes to its nearest word in Euclidean distance, found as
    ``argmax_k (d . w_k - |w_k|^2 / 2)``; per word the residuals ``d - w_k``
    are summed, ``(K, D)``; the flattened ``(K*D,)`` vector (word-major:
    index ``k * D + j``, the layout of ``vl_vlad``) gets one global L2
    normalisation, no intra-normalisation.  Scored with Hellinger.

Departure from the reference: descriptors of zero norm (the reference's
descriptor of a perfectly flat patch, which it normalises to NaN and then
assigns to word 1) are not counted in either encoding, so flat image regions
do not all vote for one arbitrary word.  ``count_zero=True`` restores the
reference's behaviour (they then go to word 0, the first index of the tie).
"""

from __future__ import annotations

import numpy as np

#: Encoding name -> scoring used to compare two encodings (edge.scoring).
SCORING = {"ha": "chi2", "vlad": "hellinger", "none": "euclidean"}
ENCODINGS = tuple(SCORING)
#: The paper's vocabulary sizes: HA-4000 and VLAD-256.
DEFAULT_WORDS = {"ha": 4000, "vlad": 256}


def check_words(words) -> np.ndarray:
    from edge.errors import ModelError

    w = np.asarray(words, dtype=np.float32)
    if w.ndim != 2 or w.shape[0] < 1 or w.shape[1] < 1:
        raise ModelError(
            f"vocabulary words must be a (K, D) array with K, D >= 1, got shape {w.shape}; "
            "load a vocabulary with edge.vocab.Vocabulary.load"
        )
    if not np.all(np.isfinite(w)):
        raise ModelError("vocabulary words contain NaN or infinite values; retrain the vocabulary")
    return w


def normalised_words(words) -> np.ndarray:
    """Words ``(K, D)`` scaled to unit L2 norm (all-zero words stay zero), float32."""
    w = check_words(words).astype(np.float64)
    norm = np.linalg.norm(w, axis=1, keepdims=True)
    return np.divide(w, norm, out=np.zeros_like(w), where=norm > 0).astype(np.float32)


def _valid(descriptors: np.ndarray, count_zero: bool) -> np.ndarray:
    if count_zero:
        return np.ones(len(descriptors), dtype=bool)
    return np.einsum("ij,ij->i", descriptors, descriptors) > 0


def ha_assign(descriptors, words) -> np.ndarray:
    """HA word of each descriptor: ``(N, D), (K, D) -> (N,) int64`` (first index on ties)."""
    d = np.asarray(descriptors, dtype=np.float32)
    return np.argmax(d @ normalised_words(words).T, axis=1)


def vlad_assign(descriptors, words) -> np.ndarray:
    """Euclidean-nearest word of each descriptor: ``(N, D), (K, D) -> (N,) int64``."""
    d = np.asarray(descriptors, dtype=np.float32)
    w = check_words(words)
    return np.argmax(d @ w.T - 0.5 * np.einsum("ij,ij->i", w, w), axis=1)


def ha_encode(descriptors, words, count_zero: bool = False) -> np.ndarray:
    """NumPy HA histogram of raw counts, ``(N, D) -> (K,) float32``."""
    d = np.asarray(descriptors, dtype=np.float32)
    k = len(words)
    keep = _valid(d, count_zero)
    return np.bincount(ha_assign(d, words)[keep], minlength=k).astype(np.float32)


def vlad_encode(descriptors, words, count_zero: bool = False) -> np.ndarray:
    """NumPy VLAD, ``(N, D) -> (K * D,) float32``, word-major, globally L2-normalised."""
    d = np.asarray(descriptors, dtype=np.float32)
    w = check_words(words)
    keep = _valid(d, count_zero)
    a = vlad_assign(d, w)[keep]
    sums = np.zeros(w.shape, dtype=np.float64)
    np.add.at(sums, a, d[keep])
    counts = np.bincount(a, minlength=len(w)).astype(np.float64)
    v = (sums - counts[:, None] * w).ravel()
    return (v / max(np.linalg.norm(v), 1e-12)).astype(np.float32)
