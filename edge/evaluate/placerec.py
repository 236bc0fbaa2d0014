"""Place-recognition metrics between a query and a reference image sequence (e.g. Nordland).

Every query is scored against every reference: ``scores`` is ``(Q, R)``,
larger is closer.  Which references are correct for a query comes from a
:class:`~edge.evaluate.groundtruth.GroundTruth` (per query, a set of
reference indices); without one, identity correspondence is assumed
(query ``i`` shows reference ``i``), or an array ``(Q,)`` gives each
query's true reference; either is widened by ``+-tolerance`` frames.  The
literature's conventions (e.g. Sünderhauf et al., "Are we there yet?",
2013; SeqSLAM's Nordland evaluations; VPR-Bench, Zaffar et al. 2021):

- recall@k: share of the queries that have a correct reference with one
  among their ``k`` best-scoring references (equal scores ranked by index);
  queries without any correct reference are left out;
- precision-recall: each query makes one claim, its best match, with a
  confidence (by default its best score); sweeping a threshold over the
  confidences gives precision = correct claims / claims kept and recall =
  correct claims / queries that have a correct reference (a claim of a
  query without one is always false).  Its area is average precision,
  ``sum_i (R_i - R_{i-1}) P_i`` over claims by decreasing confidence, which
  never interpolates optimistically.
"""

from __future__ import annotations

import numpy as np

from edge.errors import EvaluationError
from edge.evaluate.groundtruth import GroundTruth


def _check(scores: np.ndarray, truth, tolerance: int) -> tuple[np.ndarray, GroundTruth]:
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or s.shape[0] == 0 or s.shape[1] == 0:
        raise EvaluationError(
            f"scores must be a non-empty (queries, references) matrix, got shape {s.shape}"
        )
    if isinstance(truth, GroundTruth):
        gt = truth
    else:
        t = np.arange(s.shape[0]) if truth is None else np.asarray(truth, dtype=np.int64)
        if t.shape != (s.shape[0],):
            raise EvaluationError(
                f"truth has shape {t.shape}; give one reference index per query ({s.shape[0]})")
        gt = GroundTruth.from_sets([[int(i)] for i in t], s.shape[1],
                                   "given frames").widened(tolerance)
    if gt.shape != s.shape:
        raise EvaluationError(
            f"the ground truth is for {gt.shape[0]} queries x {gt.shape[1]} references, the "
            f"scores are {s.shape}; give the ground truth of these folders")
    return s, gt


def ranking(scores: np.ndarray, k: int) -> np.ndarray:
    """``(Q, min(k, R))`` indices of each row's ``k`` best scores, best first, ties by index."""
    s = np.asarray(scores, dtype=np.float64)
    k = min(int(k), s.shape[1])
    return np.argsort(-s, axis=1, kind="stable")[:, :k]


def recall_curve(scores: np.ndarray, n_max: int = 25, truth=None, tolerance: int = 2
                 ) -> np.ndarray:
    """``(n_max,)`` recall@1 .. recall@n_max (:func:`recall_at_k` for each ``k``)."""
    s, gt = _check(scores, truth, tolerance)
    if n_max < 1:
        raise EvaluationError(f"recall@k needs k >= 1, got {n_max}")
    hit = gt.hits(ranking(s, n_max))[gt.matched]
    found = np.logical_or.accumulate(hit, axis=1).mean(axis=0)
    if found.size < n_max:  # fewer references than n_max: recall stays at its last value
        found = np.concatenate([found, np.full(n_max - found.size, found[-1])])
    return found


def recall_at_k(scores: np.ndarray, k: int, truth=None, tolerance: int = 2) -> float:
    """Share of queries with a correct reference among their ``k`` best matches.

    Parameters
    ----------
    scores : ``(Q, R)`` similarities, larger is closer.
    k : how many best matches count (``1 <= k``; capped at ``R``).
    truth : a :class:`~edge.evaluate.groundtruth.GroundTruth`, or ``(Q,)``
        true reference of each query, or ``None`` (identity ``arange(Q)``).
    tolerance : frames either side of the truth that still count as correct
        (not applied to a ``GroundTruth``, which says so itself).
    """
    if k < 1:
        raise EvaluationError(f"recall@k needs k >= 1, got {k}")
    return float(recall_curve(scores, k, truth, tolerance)[-1])


def precision_recall(scores: np.ndarray, truth=None, tolerance: int = 2,
                     confidence: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision and recall of best-match claims swept over confidence.

    ``confidence`` ``(Q,)`` replaces the best score as each claim's
    confidence.  Returns ``(precision (Q,), recall (Q,), thresholds (Q,))``
    with claims by decreasing confidence; entry ``i`` keeps the ``i + 1``
    most confident claims.
    """
    s, gt = _check(scores, truth, tolerance)
    best = np.argmax(s, axis=1)
    conf = s[np.arange(s.shape[0]), best] if confidence is None else \
        np.asarray(confidence, dtype=np.float64)
    if conf.shape != (s.shape[0],):
        raise EvaluationError(f"confidence has shape {conf.shape}; give one per query "
                              f"({s.shape[0]})")
    correct = gt.hits(best[:, None])[:, 0]
    order = np.argsort(-conf, kind="stable")
    tp = np.cumsum(correct[order])
    kept = np.arange(1, s.shape[0] + 1)
    return tp / kept, tp / int(gt.matched.sum()), conf[order]


def average_precision(precision: np.ndarray, recall: np.ndarray) -> float:
    """``sum_i (R_i - R_{i-1}) P_i``: the area under a precision-recall curve (0..1)."""
    steps = np.diff(np.concatenate([[0.0], np.asarray(recall, dtype=np.float64)]))
    return float((steps * np.asarray(precision, dtype=np.float64)).sum())


def pr_auc(scores: np.ndarray, truth=None, tolerance: int = 2,
           confidence: np.ndarray | None = None) -> float:
    """Area under the precision-recall curve as average precision (0..1)."""
    precision, recall, _ = precision_recall(scores, truth, tolerance, confidence)
    return average_precision(precision, recall)
