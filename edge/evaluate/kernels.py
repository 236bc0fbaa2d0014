"""Similarity kernels between a query pass and a database, as full matrices.

``kernel(scoring, queries (Q, E), database (N, E)) -> (Q, N)``, larger is
closer, with the definitions of :mod:`edge.scoring` (exact additive chi2 on
L2-normalised histograms; Hellinger = signed square root, L2, dot; negative
Euclidean distance), computed by the device's own matcher
(:func:`device_kernel`, float64) so the evaluation's best matches are the
device's; ``chi2_projected`` = the real-time fast path's chi2 scores
(:func:`edge.index.fast.projected_kernel`, float32).  chi2 touches only the
words present in each query (docs/METHOD.md: only shared words contribute).
"""

from __future__ import annotations

import numpy as np

from edge.errors import EvaluationError

#: Scorings accepted by :func:`kernel`; ``random`` is RANDOM's uniform scores,
#: ``chi2_projected`` the fast path's compact projection with exact re-ranking.
KERNEL_SCORINGS = ("chi2", "chi2_projected", "hellinger", "euclidean", "random")


def device_kernel(scoring_name: str, q: np.ndarray, db: np.ndarray) -> np.ndarray:
    """``(Q, N) float64`` scores of each query row against every database row, as the device
    scores them: :meth:`edge.index.query.Matcher.scores` over the rows ``db (N, E)``.

    The same float arithmetic as ``edge localize`` and ``edge replay`` (a row's
    score does not depend on the other rows of the index), so the best match of
    each query is the one the device would answer.
    """
    from edge.index.query import Matcher
    from edge.index.store import EncodingSet

    db = np.ascontiguousarray(db, dtype=np.float32)
    n, e = db.shape
    rows = EncodingSet(
        model={"sha256": "evaluation", "scoring": scoring_name, "dim": e}, kind="dense", dim=e,
        frame_ids=np.arange(n, dtype=np.int64), frame_idx=np.arange(n, dtype=np.int64),
        pass_ids=np.full(n, "", dtype=object), routes=np.full(n, "", dtype=object),
        positions=np.zeros(n), dense=db)
    matcher = Matcher(rows, scoring_name, copy=True)
    out = np.empty((len(q), n), dtype=np.float64)
    for i, row in enumerate(np.asarray(q, dtype=np.float32)):
        out[i] = matcher.scores(row)
    return out


def kernel(scoring: str, q: np.ndarray, db: np.ndarray, seed: int = 0) -> np.ndarray:
    """Score every query row against every database row: ``(Q, N)`` (float64 as the device
    scores; float32 for ``random`` and ``chi2_projected``).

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
    if scoring in ("chi2", "hellinger", "euclidean"):
        return device_kernel(scoring, q, db)
    if scoring == "chi2_projected":
        from edge.index.fast import projected_kernel

        return projected_kernel(q, db, seed=seed % (2**32))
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
