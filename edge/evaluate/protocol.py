"""The paper's evaluation protocol on plain arrays: splits, errors, bootstrap CDF, AUC.

Everything here is pure NumPy and knows nothing about passes or descriptors,
so it can be checked by hand (docs/METHOD.md, "Localization and evaluation
protocol"; Rivera-Rubio et al. 2015, Sec. 5 and Table 4):

- leave-one-journey-out: for every query pass of a route, the vocabulary and
  the database are built from the *other* passes of that route only
  (:func:`leave_one_journey_out`);
- a query frame's estimate is the ground-truth position of its best-scoring
  database frame; its error is ``|gt(query) - gt(match)|`` in centimetres
  (:func:`best_match_errors`);
- errors of all routes and passes are pooled; a bootstrap of ``runs`` runs of
  ``draws`` draws with replacement histograms each run into 100 bins centred
  on ``linspace(0, 5000, 100)`` cm, errors beyond the last centre landing in
  the last bin (MATLAB ``hist`` semantics: nearest centre, ties go up);
- CDF = cumulative sum of the normalised histogram; AUC = trapezoidal
  integral of the CDF with unit spacing, so its maximum is 99 (all errors in
  the first bin) and an error list entirely beyond 50 m gives 0.5
  (:func:`auc`);
- mean and standard deviation of the error are over all queries, without
  resampling (:func:`summarise`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from edge.errors import EvaluationError

#: Bin centres of the error histogram, centimetres (0 to 50 m, 100 bins).
BIN_CENTRES_CM = np.linspace(0.0, 5000.0, 100)
#: Bootstrap defaults of the paper's reference evaluation.
BOOTSTRAP_RUNS = 1000
BOOTSTRAP_DRAWS = 10_000


def leave_one_journey_out(passes_by_route: Mapping[str, Sequence[str]]) -> list[tuple[str, str, list[str]]]:
    """The leave-one-journey-out splits of a site.

    Parameters
    ----------
    passes_by_route : route name -> pass ids of that route (at least 2 each).

    Returns
    -------
    list of ``(route, query_pass, training_passes)``, one per pass, in route
    then pass order; ``training_passes`` (the vocabulary's and the database's
    passes) are all the route's passes except ``query_pass``.
    """
    splits = []
    for route in sorted(passes_by_route):
        ids = list(passes_by_route[route])
        if len(set(ids)) != len(ids):
            raise EvaluationError(f"route {route!r} lists a pass twice: {ids}; give each pass once")
        if len(ids) < 2:
            raise EvaluationError(
                f"route {route!r} has {len(ids)} pass(es); leave-one-journey-out needs at least 2 "
                "passes per route (record or generate more passes)"
            )
        for q in sorted(ids):
            splits.append((route, q, [p for p in sorted(ids) if p != q]))
    return splits


def best_match_errors(
    scores: np.ndarray, query_positions_m: np.ndarray, db_positions_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Estimate each query's position by its best-scoring database frame.

    Parameters
    ----------
    scores : ``(Q, N)`` similarity kernel, larger is closer (``edge.scoring``).
    query_positions_m : ``(Q,)`` ground truth of the query frames, metres.
    db_positions_m : ``(N,)`` ground truth of the database frames, metres.

    Returns
    -------
    ``(best (Q,) int, errors_cm (Q,) float64)``: index of the best database
    frame and ``|gt(query) - gt(best)|`` in centimetres.
    """
    scores = np.asarray(scores)
    q = np.asarray(query_positions_m, dtype=np.float64)
    db = np.asarray(db_positions_m, dtype=np.float64)
    if scores.ndim != 2 or scores.shape != (q.size, db.size):
        raise EvaluationError(
            f"kernel shape {scores.shape} does not match {q.size} query and {db.size} database "
            "positions; pass a (queries, database) score matrix"
        )
    if db.size == 0:
        raise EvaluationError("the database is empty; a route needs frames in its other passes")
    best = np.argmax(scores, axis=1)
    return best, np.abs(q - db[best]) * 100.0


def bin_index(errors_cm: np.ndarray) -> np.ndarray:
    """Histogram bin (0..99) of each error, nearest centre of :data:`BIN_CENTRES_CM`.

    Errors beyond 50 m land in the last bin; an error exactly between two
    centres goes to the upper bin, as MATLAB's ``hist`` does.
    """
    e = np.asarray(errors_cm, dtype=np.float64)
    if e.size and (not np.all(np.isfinite(e)) or e.min() < 0):
        raise EvaluationError("errors must be finite and non-negative centimetres")
    mids = (BIN_CENTRES_CM[1:] + BIN_CENTRES_CM[:-1]) / 2.0
    return np.searchsorted(mids, e, side="right")


def cdf_of(errors_cm: np.ndarray) -> np.ndarray:
    """The ``(100,)`` CDF of an error list over :data:`BIN_CENTRES_CM` (no resampling)."""
    e = np.asarray(errors_cm, dtype=np.float64)
    if e.size == 0:
        raise EvaluationError("no errors to summarise; the evaluation produced no queries")
    hist = np.bincount(bin_index(e), minlength=BIN_CENTRES_CM.size)
    return np.cumsum(hist) / e.size


def auc(cdf: np.ndarray) -> np.ndarray:
    """Trapezoidal area under CDF(s) with unit spacing, the paper's AUC "%" (max 99).

    ``cdf`` is ``(100,)`` or ``(R, 100)``; returns a scalar or ``(R,)``.
    """
    c = np.asarray(cdf, dtype=np.float64)
    return (c[..., 1:] + c[..., :-1]).sum(axis=-1) / 2.0


def bootstrap_cdfs(
    errors_cm: np.ndarray,
    runs: int = BOOTSTRAP_RUNS,
    draws: int = BOOTSTRAP_DRAWS,
    seed: int = 0,
) -> np.ndarray:
    """Bootstrap CDFs of an error list: ``(runs, 100)``.

    Each run draws ``draws`` errors with replacement (seeded
    ``numpy.random.default_rng(seed)``), histograms them over
    :data:`BIN_CENTRES_CM` and accumulates the normalised histogram.
    """
    e = np.asarray(errors_cm, dtype=np.float64)
    if e.size == 0:
        raise EvaluationError("no errors to bootstrap; the evaluation produced no queries")
    if runs < 1 or draws < 1:
        raise EvaluationError(f"bootstrap needs runs >= 1 and draws >= 1, got {runs} and {draws}")
    nb = BIN_CENTRES_CM.size
    bins = bin_index(e)
    rng = np.random.default_rng(seed)
    out = np.empty((runs, nb))
    chunk = max(1, 2_000_000 // draws)
    for start in range(0, runs, chunk):
        r = min(chunk, runs - start)
        picks = bins[rng.integers(0, e.size, size=(r, draws))]
        flat = picks + (np.arange(r)[:, None] * nb)
        counts = np.bincount(flat.ravel(), minlength=r * nb).reshape(r, nb)
        out[start : start + r] = np.cumsum(counts, axis=1) / draws
    return out


@dataclass(frozen=True)
class Summary:
    """Pooled summary of one method's errors (the columns of the paper's Table 4).

    ``mean_cm``/``std_cm`` over all queries; ``auc_min``/``auc_max`` over the
    bootstrap runs; ``cdf`` the mean bootstrap CDF ``(100,)``; ``within_cm``
    the fraction of queries within 50, 100, 200 and 250 cm.
    """

    n: int
    mean_cm: float
    std_cm: float
    median_cm: float
    auc_min: float
    auc_max: float
    auc_mean: float
    cdf: tuple[float, ...]
    within_cm: dict[str, float]

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["cdf"] = list(self.cdf)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> Summary:
        return cls(**{**d, "cdf": tuple(d["cdf"])})


def summarise(
    errors_cm: np.ndarray,
    runs: int = BOOTSTRAP_RUNS,
    draws: int = BOOTSTRAP_DRAWS,
    seed: int = 0,
) -> Summary:
    """Mean, std, median, bootstrap AUC range and mean CDF of pooled errors (cm)."""
    e = np.asarray(errors_cm, dtype=np.float64)
    cdfs = bootstrap_cdfs(e, runs, draws, seed)
    aucs = auc(cdfs)
    return Summary(
        n=int(e.size),
        mean_cm=float(e.mean()),
        std_cm=float(e.std()),
        median_cm=float(np.median(e)),
        auc_min=float(aucs.min()),
        auc_max=float(aucs.max()),
        auc_mean=float(aucs.mean()),
        cdf=tuple(float(x) for x in cdfs.mean(axis=0)),
        within_cm={str(t): float(np.mean(e <= t)) for t in (50, 100, 200, 250)},
    )


def expected_auc(cdf_cm: Callable[[np.ndarray], np.ndarray]) -> float:
    """The AUC an infinite sample of a continuous error law would give.

    ``cdf_cm(x)`` is the law's CDF at ``x`` centimetres.  A histogram bin's
    cumulative value is the CDF at the bin's upper edge (the midpoint to the
    next centre); the last bin holds everything.
    """
    mids = (BIN_CENTRES_CM[1:] + BIN_CENTRES_CM[:-1]) / 2.0
    c = np.append(np.clip(cdf_cm(mids), 0.0, 1.0), 1.0)
    return float(auc(c))


def random_error_cdf(length_m: float) -> Callable[[np.ndarray], np.ndarray]:
    """CDF (in cm) of ``|X - Y|`` for ``X, Y`` independent uniform on ``[0, length_m]``.

    That is RANDOM's error law on a corridor of that length, walked at constant
    speed: ``F(d) = 2 d/L - (d/L)^2`` for ``0 <= d <= L``.
    """
    if not length_m > 0:
        raise EvaluationError(f"corridor length must be positive metres, got {length_m!r}")
    L = length_m * 100.0

    def F(d: np.ndarray) -> np.ndarray:
        x = np.clip(np.asarray(d, dtype=np.float64) / L, 0.0, 1.0)
        return 2 * x - x * x

    return F


def random_scores(n_queries: int, n_db: int, seed: int) -> np.ndarray:
    """RANDOM's kernel: i.i.d. uniform scores ``(n_queries, n_db)``, seeded.

    Its best match is a uniformly random database frame, the paper's sanity check.
    """
    return np.random.default_rng(seed).random((n_queries, n_db), dtype=np.float32)
