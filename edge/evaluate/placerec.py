"""Place-recognition metrics for frame-correspondence datasets (e.g. Nordland).

A query sequence B is matched against a database sequence A whose frame
``i`` shows the same place as B's frame ``i`` (identity correspondence,
offset allowed).  The literature's conventions (e.g. Sünderhauf et al.,
"Are we there yet?", 2013; SeqSLAM's Nordland evaluations):

- a retrieved database frame is correct when it lies within ``+-tolerance``
  frames of the query's true frame (``tolerance`` = 2);
- recall@k: fraction of queries with a correct frame among their ``k``
  best-scoring database frames;
- precision-recall: each query makes one claim, its best match, with the
  best score as confidence; sweeping a threshold over confidences gives
  precision = correct claims / claims kept and recall = correct claims /
  all queries (every query has a true match).  Its area is computed as
  average precision, ``sum_i (R_i - R_{i-1}) P_i`` over claims sorted by
  decreasing confidence, which never interpolates optimistically.
"""

from __future__ import annotations

import numpy as np

from edge.errors import EvaluationError


def _check(scores: np.ndarray, truth: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or s.shape[0] == 0 or s.shape[1] == 0:
        raise EvaluationError(
            f"scores must be a non-empty (queries, database) matrix, got shape {s.shape}"
        )
    t = np.arange(s.shape[0]) if truth is None else np.asarray(truth, dtype=np.int64)
    if t.shape != (s.shape[0],):
        raise EvaluationError(
            f"truth has shape {t.shape}; give one database frame index per query ({s.shape[0]})"
        )
    return s, t


def recall_at_k(
    scores: np.ndarray, k: int, truth: np.ndarray | None = None, tolerance: int = 2
) -> float:
    """Fraction of queries with a database frame within ``tolerance`` of truth in the top ``k``.

    Parameters
    ----------
    scores : ``(Q, N)`` similarities, larger is closer.
    k : how many best matches count (``1 <= k``; capped at ``N``).
    truth : ``(Q,)`` true database frame of each query (default: identity ``arange(Q)``).
    tolerance : frames either side of the truth that still count as correct.
    """
    s, t = _check(scores, truth)
    if k < 1:
        raise EvaluationError(f"recall@k needs k >= 1, got {k}")
    k = min(k, s.shape[1])
    top = np.argsort(-s, axis=1, kind="stable")[:, :k]
    hit = np.abs(top - t[:, None]) <= tolerance
    return float(hit.any(axis=1).mean())


def precision_recall(
    scores: np.ndarray, truth: np.ndarray | None = None, tolerance: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision and recall of best-match claims swept over confidence.

    Returns ``(precision (Q,), recall (Q,), thresholds (Q,))`` with claims sorted
    by decreasing best score; entry ``i`` keeps the ``i + 1`` most confident claims.
    """
    s, t = _check(scores, truth)
    best = np.argmax(s, axis=1)
    conf = s[np.arange(s.shape[0]), best]
    correct = np.abs(best - t) <= tolerance
    order = np.argsort(-conf, kind="stable")
    tp = np.cumsum(correct[order])
    kept = np.arange(1, s.shape[0] + 1)
    return tp / kept, tp / s.shape[0], conf[order]


def pr_auc(scores: np.ndarray, truth: np.ndarray | None = None, tolerance: int = 2) -> float:
    """Area under the precision-recall curve as average precision (0..1)."""
    precision, recall, _ = precision_recall(scores, truth, tolerance)
    steps = np.diff(np.concatenate([[0.0], recall]))
    return float((steps * precision).sum())
