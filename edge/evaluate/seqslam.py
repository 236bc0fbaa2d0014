"""Sequence matching in the manner of SeqSLAM (Milford and Wyeth, ICRA 2012).

A single frame's best match fails where places look alike or appearance
changes (night, snow); a *sequence* of frames seldom matches the wrong
stretch of route all along.  SeqSLAM's two steps, on a similarity matrix
``S`` ``(Q, R)`` (larger is closer) rather than its difference matrix:

1. **local contrast enhancement** (:func:`enhance_contrast`): every score
   ``S[q, r]`` becomes ``(S[q, r] - mean) / std`` of the scores of query
   ``q`` against the references ``r - window .. r + window``, so a reference
   counts by how much it stands out from its neighbourhood, not by the
   query's overall level of similarity (``window`` = 10, SeqSLAM's
   ``R_window``);
2. **straight-line search** (:func:`sequence_scores`): the score of
   reference ``r`` for query ``q`` is the best, over velocities ``v`` (reference
   frames per query frame, 0.8 .. 1.2 by default), sum of the enhanced scores
   along the line through ``(q, r)`` back over the last ``ds`` query frames:
   ``sum_{t=0}^{ds-1} E[q - t, r - round(v t)]``.  The search is causal (it uses
   only queries up to ``q``, as a device would); terms before the first query
   or reference are missing and count 0, the neighbourhood's mean.

The result is a ``(Q, R)`` score matrix, judged by the metrics of
:mod:`edge.evaluate.placerec` like any other.  Cost: ``O(Q R (window + ds n_v))``.
"""

from __future__ import annotations

import numpy as np

from edge.errors import EvaluationError

#: SeqSLAM's defaults: sequence length, contrast window (references), velocities.
SEQUENCE_LENGTH = 10
CONTRAST_WINDOW = 10
VELOCITIES = (0.8, 0.9, 1.0, 1.1, 1.2)


def enhance_contrast(scores: np.ndarray, window: int = CONTRAST_WINDOW,
                     eps: float = 1e-9) -> np.ndarray:
    """``(Q, R)`` float64: each score standardised by its neighbourhood along the references.

    The neighbourhood of ``(q, r)`` is ``scores[q, r - window : r + window + 1]``
    (cut at the ends); a flat neighbourhood (std below ``eps``) gives 0.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or 0 in s.shape:
        raise EvaluationError(f"scores must be a non-empty (queries, references) matrix, "
                              f"got shape {s.shape}")
    if window < 1:
        raise EvaluationError(f"contrast window {window}: give at least 1 reference")
    n = s.shape[1]
    zeros = np.zeros((s.shape[0], 1))
    c1 = np.concatenate([zeros, np.cumsum(s, axis=1)], axis=1)
    c2 = np.concatenate([zeros, np.cumsum(s * s, axis=1)], axis=1)
    lo = np.clip(np.arange(n) - window, 0, n)
    hi = np.clip(np.arange(n) + window + 1, 0, n)
    count = (hi - lo).astype(np.float64)
    mean = (c1[:, hi] - c1[:, lo]) / count
    var = np.maximum((c2[:, hi] - c2[:, lo]) / count - mean * mean, 0.0)
    std = np.sqrt(var)
    return np.divide(s - mean, std, out=np.zeros_like(s), where=std > eps)


def sequence_scores(scores: np.ndarray, length: int = SEQUENCE_LENGTH,
                    velocities=VELOCITIES, window: int = CONTRAST_WINDOW) -> np.ndarray:
    """``(Q, R)`` float64 SeqSLAM scores: the best line sum ending at each ``(q, r)``.

    Parameters
    ----------
    scores : ``(Q, R)`` single-frame similarities, larger is closer, queries in
        travel order.
    length : ``ds``, the query frames of each line (``1`` is contrast
        enhancement alone).
    velocities : reference frames advanced per query frame, each ``> 0``.
    window : the contrast enhancement's neighbourhood (references either side).
    """
    if int(length) != length or length < 1:
        raise EvaluationError(f"sequence length {length}: give 1 or more query frames")
    v = np.asarray(velocities, dtype=np.float64).ravel()
    if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise EvaluationError(f"velocities {velocities!r}: give one or more numbers > 0")
    e = enhance_contrast(scores, window)
    q, r = e.shape
    best = np.full((q, r), -np.inf)
    for speed in v:
        line = np.zeros((q, r))
        for t in range(min(int(length), q)):
            o = int(round(speed * t))
            if o >= r:
                break
            line[t:, o:] += e[:q - t, :r - o]
        np.maximum(best, line, out=best)
    return best
