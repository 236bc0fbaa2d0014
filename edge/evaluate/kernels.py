"""Similarity kernels between a query pass and a database, as full matrices.

``kernel(scoring, queries (Q, E), database (N, E)) -> (Q, N) float32``, larger
is closer, with the definitions of :mod:`edge.scoring` (exact additive chi2
on L2-normalised histograms; Hellinger = signed square root, L2, dot;
negative Euclidean distance; ``chi2_projected`` = the real-time fast path's
chi2 scores, :func:`edge.index.fast.projected_kernel`).  The database is normalised once, and chi2
touches only the words present in each query (docs/METHOD.md: only shared words
contribute), so a query pass against nine others costs a few matrix products.
"""

from __future__ import annotations

import numpy as np

from edge.errors import EvaluationError
from edge.scoring import hellinger_normalise, l2_normalise

#: Scorings accepted by :func:`kernel`; ``random`` is RANDOM's uniform scores,
#: ``chi2_projected`` the fast path's compact projection with exact re-ranking.
KERNEL_SCORINGS = ("chi2", "chi2_projected", "hellinger", "euclidean", "random")


def chi2_matrix(q: np.ndarray, db: np.ndarray) -> np.ndarray:
    """``(Q, N)`` additive chi2 kernel ``sum_i 2 a_i b_i / (a_i + b_i)`` of L2-normalised rows."""
    a = l2_normalise(q).astype(np.float32)
    b = l2_normalise(db).astype(np.float32)
    out = np.zeros((len(a), len(b)), dtype=np.float32)
    for i, row in enumerate(a):
        shared = np.flatnonzero(row > 0)
        if shared.size == 0:
            continue
        a_s = row[shared]
        b_s = b[:, shared]
        den = a_s + b_s  # > 0 since a_s > 0
        out[i] = (2.0 * a_s * b_s / den).sum(axis=1)
    return out


def kernel(scoring: str, q: np.ndarray, db: np.ndarray, seed: int = 0) -> np.ndarray:
    """Score every query row against every database row: ``(Q, N) float32``.

    Parameters
    ----------
    scoring : one of :data:`KERNEL_SCORINGS`.
    q, db : ``(Q, E)`` and ``(N, E)`` encodings (ignored but for their lengths
        when ``scoring == "random"``).
    seed : seed of RANDOM's scores.
    """
    q = np.atleast_2d(q)
    db = np.atleast_2d(db)
    if scoring == "random":
        return np.random.default_rng(seed).random((len(q), len(db)), dtype=np.float32)
    if q.shape[1] != db.shape[1]:
        raise EvaluationError(
            f"query encodings are {q.shape[1]}-d but the database's are {db.shape[1]}-d; "
            "encode both with the same vocabulary"
        )
    if scoring == "chi2":
        return chi2_matrix(q, db)
    if scoring == "chi2_projected":
        from edge.index.fast import projected_kernel

        return projected_kernel(q, db, seed=seed % (2**32))
    if scoring == "hellinger":
        return (hellinger_normalise(q).astype(np.float32)
                @ hellinger_normalise(db).astype(np.float32).T)
    if scoring == "euclidean":
        qq = np.asarray(q, dtype=np.float64)
        dd = np.asarray(db, dtype=np.float64)
        d2 = (qq * qq).sum(1)[:, None] + (dd * dd).sum(1)[None, :] - 2.0 * qq @ dd.T
        return (-np.sqrt(np.maximum(d2, 0.0))).astype(np.float32)
    raise EvaluationError(f"unknown scoring {scoring!r}; choose one of {', '.join(KERNEL_SCORINGS)}")


def best_zscore(scores: np.ndarray) -> np.ndarray:
    """``(Q,)`` how far each row's best score stands above that row's scores, in stds.

    ``(max - mean) / std`` per row: the route-identification statistic that
    makes kernels of different vocabularies comparable (zero-spread rows give 0).
    """
    s = np.asarray(scores, dtype=np.float64)
    std = s.std(axis=1)
    z = np.divide(s.max(axis=1) - s.mean(axis=1), std, out=np.zeros(len(s)), where=std > 0)
    return z


def standardise_rows(scores: np.ndarray) -> np.ndarray:
    """``(s - mean) / std`` per row, float32: kernels of different vocabularies made comparable."""
    s = np.asarray(scores, dtype=np.float64)
    mean = s.mean(axis=1, keepdims=True)
    std = s.std(axis=1, keepdims=True)
    return np.divide(s - mean, std, out=np.zeros_like(s), where=std > 0).astype(np.float32)
