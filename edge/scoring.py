"""Similarity scores between encodings, as the paper's reference ranks them.

Larger is always better.  Shapes: a query ``q`` is ``(K,)``; a database ``db``
is ``(N, K)``; each function returns ``(N,)`` float64 scores.

- chi2, for hard-assignment histograms: the reference L2-normalises the
  histograms and ranks by the (homogeneous-kernel-map approximation of the)
  additive chi2 kernel ``k(a, b) = sum_i 2 a_i b_i / (a_i + b_i)``.  Here it is
  computed exactly; only words present in both histograms contribute, which
  makes sparse histograms cheap (docs/METHOD.md, "Vocabularies and encodings").
- Hellinger, for VLAD: signed square root, L2 normalisation, dot product.
- Euclidean, for LW_COLOR: the negative Euclidean distance.
"""

from __future__ import annotations

import numpy as np

SCORINGS = ("chi2", "hellinger", "euclidean")


def l2_normalise(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """``x / ||x||_2`` along ``axis``; all-zero rows stay zero."""
    x = np.asarray(x, dtype=np.float64)
    norm = np.linalg.norm(x, axis=axis, keepdims=True)
    return np.divide(x, norm, out=np.zeros_like(x), where=norm > 0)


def chi2_kernel(q: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Exact additive chi2 kernel between L2-normalised histograms.

    Parameters
    ----------
    q : ``(K,)`` non-negative histogram (raw counts are fine).
    db : ``(N, K)`` non-negative histograms.

    Returns
    -------
    ``(N,)`` values of ``sum_i 2 a_i b_i / (a_i + b_i)``, at most ``(|a|_1 + |b|_1) / 2``;
        larger is closer.
    """
    a = l2_normalise(q)
    b = l2_normalise(np.atleast_2d(db))
    shared = np.flatnonzero(a > 0)
    a_s = a[shared]
    b_s = b[:, shared]
    num = 2.0 * a_s * b_s
    den = a_s + b_s
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0).sum(axis=1)


def chi2_distance(q: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Chi2 distance ``sum_i (a_i - b_i)^2 / (a_i + b_i)`` between L2-normalised histograms.

    Uses ``(a-b)^2/(a+b) = a + b - 4ab/(a+b)``: only shared words need the division.
    Returns ``(N,)`` distances (smaller is closer).
    """
    a = l2_normalise(q)
    b = l2_normalise(np.atleast_2d(db))
    return a.sum() + b.sum(axis=1) - 2.0 * chi2_kernel(q, db)


def hellinger_normalise(x: np.ndarray) -> np.ndarray:
    """Signed square root then L2 normalisation, along the last axis."""
    x = np.asarray(x, dtype=np.float64)
    return l2_normalise(np.sign(x) * np.sqrt(np.abs(x)))


def hellinger(q: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Hellinger similarity: dot products of signed-square-rooted, L2-normalised vectors."""
    return hellinger_normalise(np.atleast_2d(db)) @ hellinger_normalise(q)


def euclidean(q: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Negative Euclidean distance (so larger is closer)."""
    diff = np.atleast_2d(db).astype(np.float64) - np.asarray(q, dtype=np.float64)
    return -np.sqrt(np.einsum("ij,ij->i", diff, diff))


def score(name: str, q: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Dispatch on the scoring ``name`` (one of :data:`SCORINGS`)."""
    from edge.errors import ConfigError

    funcs = {"chi2": chi2_kernel, "hellinger": hellinger, "euclidean": euclidean}
    if name not in funcs:
        raise ConfigError(f"unknown scoring {name!r}; choose one of {', '.join(SCORINGS)}")
    return funcs[name](q, db)
