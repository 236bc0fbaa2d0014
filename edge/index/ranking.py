"""The ``r`` best of many scores, cheaper than a partition of them all."""

from __future__ import annotations

import numpy as np


def top_rows(c: np.ndarray, r: int, stride: int = 16) -> np.ndarray:
    """Indices of the ``r`` largest of ``c (N,)`` (in no order), as ``np.argpartition``'s.

    A threshold from every ``stride``-th score (the ``2 r / stride``-th best of them)
    keeps the scores that can be among the ``r`` best, usually a few times ``r``; one
    comparison of every score and a partition of the kept ones replace a partition of
    all ``N`` (about four times cheaper at 90,000).  When fewer than ``r`` pass the
    threshold, all ``N`` are partitioned.
    """
    n = c.size
    if r >= n:
        return np.arange(n)
    if n >= 64 * r and stride > 1:
        sub = c[::stride]
        m = min(sub.size, 2 * -(-r // stride) + 2)
        cut = np.partition(sub, sub.size - m)[sub.size - m]
        keep = np.flatnonzero(c >= cut)
        if keep.size >= r:
            return keep[np.argpartition(c[keep], keep.size - r)[keep.size - r:]]
    return np.argpartition(c, n - r)[n - r:]
