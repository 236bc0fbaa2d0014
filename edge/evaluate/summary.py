"""Stage 5: pool the matching results of each row into the table's numbers.

For each row and each database setting (``all``, ``same``, ``cross``;
:mod:`edge.evaluate.matching`), with and without the temporal filter, the
errors of every route and query pass are pooled and summarised with the
paper's bootstrap (:func:`edge.evaluate.protocol.summarise`).  Also per row:
the mean error per route, the standard deviation of the per-pass mean errors
(a spread between journeys, which the paper's small sigma may be), and the
route-identification accuracy per frame and per pass (a pass's answer is the
route with the largest summed statistic over its frames).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from edge.evaluate.cache import load_npz
from edge.evaluate.config import Row
from edge.evaluate.matching import SETTINGS
from edge.evaluate.protocol import (
    BIN_CENTRES_CM,
    BOOTSTRAP_DRAWS,
    BOOTSTRAP_RUNS,
    auc,
    bin_index,
    summarise,
)


def random_expectation(matches: list[dict]) -> float:
    """RANDOM's expected AUC on exactly these queries and databases.

    A uniformly random best match makes a query's error CDF the fraction of
    its database frames within each bin; averaged over all queries (each
    query weighs the same, as in the pooled errors) this is the CDF an
    infinite bootstrap of RANDOM would give.
    """
    nb = BIN_CENTRES_CM.size
    total = np.zeros(nb)
    n = 0
    for m in matches:
        z = load_npz(m["path"])
        for q in z["q_pos"]:
            bins = bin_index(np.abs(z["db_pos"] - q) * 100.0)
            total += np.bincount(bins, minlength=nb) / len(bins)
            n += 1
    return float(auc(np.cumsum(total / max(n, 1))))


def summarise_row(
    row: Row, matches: list[dict], seed: int = 0,
    runs: int = BOOTSTRAP_RUNS, draws: int = BOOTSTRAP_DRAWS,
) -> dict:
    """Numbers of one row from its match files (``matches``: route, query, device, path)."""
    pooled: dict[str, list[np.ndarray]] = defaultdict(list)
    per_route: dict[str, list[np.ndarray]] = defaultdict(list)
    pass_means: list[float] = []
    rid_frames = rid_correct = rid_passes = rid_pass_correct = 0
    f_frames = f_correct = 0
    f_err: list[np.ndarray] = []
    for m in matches:
        z = load_npz(m["path"])
        for s in SETTINGS:
            for prefix, name in (("err", s), ("ferr", f"{s}+filter")):
                e = z.get(f"{prefix}_{s}")
                if e is not None and np.isfinite(e).all():
                    pooled[name].append(e)
        per_route[m["route"]].append(z["err_all"])
        pass_means.append(float(np.mean(z["err_all"])))
        rs = z["route_scores"]
        if rs.shape[1] > 1:
            rid_frames += len(rs)
            rid_correct += int(np.sum(np.argmax(rs, axis=1) == 0))
            rid_passes += 1
            rid_pass_correct += int(np.argmax(rs.sum(axis=0)) == 0)
        if "rid_filter_route" in z:
            right = z["rid_filter_route"] == 0
            f_frames += len(right)
            f_correct += int(right.sum())
            f_err.append(np.abs(z["rid_filter_pos"] - z["q_pos"])[right] * 100.0)
    settings = {}
    for name, parts in pooled.items():
        settings[name] = summarise(np.concatenate(parts), runs=runs, draws=draws, seed=seed).to_dict()
    extra = {"expected_auc": random_expectation(matches)} if row.method == "random" else {}
    return {
        **extra,
        "label": row.label, "method": row.method, "encoding": row.encoding,
        "scoring": row.scoring, "fast": row.fast, "status": "ok",
        "settings": settings,
        "per_route_mean_cm": {r: float(np.mean(np.concatenate(v))) for r, v in sorted(per_route.items())},
        "pass_mean_std_cm": float(np.std(pass_means)) if pass_means else None,
        "n_query_passes": len(matches),
        "route_id": None if not rid_frames else {
            "frame_accuracy": rid_correct / rid_frames, "frames": rid_frames,
            "pass_accuracy": rid_pass_correct / rid_passes, "passes": rid_passes,
            **({} if not f_frames else {
                "filter_frame_accuracy": f_correct / f_frames,
                "filter_mean_cm_when_right": (float(np.mean(np.concatenate(f_err)))
                                              if f_correct else None)}),
        },
    }


def summarise_rows(rows: list[Row], status: dict[str, str | None], matches: dict[str, list[dict]],
                   seed: int = 0) -> list[dict]:
    """One result dict per row, in row order; unavailable rows carry only their ``status``."""
    out = []
    for row in rows:
        if status.get(row.method):
            out.append({"label": row.label, "method": row.method, "encoding": row.encoding,
                        "scoring": row.scoring, "fast": row.fast, "status": status[row.method]})
        else:
            r = summarise_row(row, matches.get(row.key, []), seed=seed)
            r["matches"] = matches.get(row.key, [])
            out.append(r)
    return out
