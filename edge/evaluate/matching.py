"""Stage 4: match one query pass against its route's database, for one row.

For a row (method, encoding, scoring) and a leave-one-journey-out split
``(route, query, others)`` the query's encodings under the vocabulary
trained without it are scored against every frame of every other pass of the
route (encoded with the same vocabulary).  Three databases are read off that
one kernel (the paper's single- and cross-device cases, Fig. 9):

- ``all``: every other pass of the route (docs/METHOD.md's protocol);
- ``same``: only the other passes recorded with the query's device profile;
- ``cross``: only the passes of the other device profile(s).

For each, the best match gives the estimate, the error in cm and, when the
temporal filter of :mod:`edge.localize` is available, the filtered estimate
too.  Route identification: the query is also encoded with one vocabulary
of every other route and scored against all of that route's passes; the
route whose best score stands furthest above its own score distribution
(:func:`edge.evaluate.kernels.best_zscore`) is the answer.  With the filter,
the standardised kernels of all routes are also fed to one filter over the
whole site, whose route and position after each frame are kept.

Results are saved as one ``.npz`` per (row, query pass) and the path returned.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.evaluate import cache
from edge.evaluate.kernels import best_zscore, kernel, standardise_rows
from edge.evaluate.protocol import best_match_errors

SETTINGS = ("all", "same", "cross")
#: Bumped when the content of a match file changes, so old cached files are not reused.
MATCH_FORMAT = 6  # 4: the fast+projected rows' filter by the device's windowed query; 6: the probe's rows


@dataclass(frozen=True)
class MatchJob:
    """Everything one matching needs, as file paths and labels (picklable).

    ``query`` / ``database``: ``(pass_id, device, encodings .npy, positions .npy)``;
    ``query_times``: ``.npy`` of the query frames' ``t_mono`` (for the filter);
    ``others``: per other route ``(route, encodings of the query under that
    route's vocabulary, ((database encodings .npy, positions .npy), ...))``
    for route identification (encodings ``""`` for RANDOM); ``keep_kernel`` saves the
    ``all`` kernel too (for the figure of the chi2 kernel).
    """

    row_key: str
    scoring: str
    route: str
    query: tuple[str, str, str, str]
    query_times: str
    database: tuple[tuple[str, str, str, str], ...]
    vocab_path: str | None
    others: tuple[tuple[str, str, tuple[tuple[str, str], ...]], ...]
    out: str
    seed: int = 0
    keep_kernel: bool = False
    use_filter: bool = True

    @property
    def path(self) -> Path:
        job = _relative({**self.__dict__, "out": None}, str(self.out))
        k = cache.key(stage="match", job=job, filter=_filter_name(), format=MATCH_FORMAT)
        return Path(self.out) / "matches" / self.row_key / f"{self.query[0]}-{k}.npz"


def _relative(obj, prefix: str):
    """``obj`` with every string path under ``prefix`` made relative (location-free cache keys)."""
    if isinstance(obj, str):
        return obj[len(prefix):] if prefix and obj.startswith(prefix) else obj
    if isinstance(obj, dict):
        return {k: _relative(v, prefix) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_relative(v, prefix) for v in obj]
    return obj


def _filter_name() -> str | None:
    try:
        from edge.evaluate.tracking import filter_name
    except ImportError:
        return None
    return filter_name()


def run_match(job: MatchJob) -> Path:
    """Run one matching job (cached); returns the ``.npz`` path.

    The file holds ``q_pos`` (metres), ``db_pos``, ``db_pass`` (index into
    ``db_ids``), and per setting ``best_<s>``, ``err_<s>`` (cm; NaN where that
    database is empty) and, with the filter, ``ferr_<s>`` / ``fest_<s>``;
    ``route_scores`` ``(Q, routes)`` with ``routes`` the route names.
    """
    path = job.path
    if path.is_file():
        return path
    from edge.evaluate.vocabularies import check_not_trained_on

    if job.vocab_path is not None:
        check_not_trained_on(job.vocab_path, job.query[0])
    q_id, q_dev, q_enc_path, q_pos_path = job.query
    q_pos = np.load(q_pos_path)
    q_enc = np.load(q_enc_path) if job.scoring != "random" else np.zeros((len(q_pos), 1))
    db_enc, db_pos, db_pass, db_dev = [], [], [], []
    for j, (_pid, dev, enc_path, pos_path) in enumerate(job.database):
        pos = np.load(pos_path)
        db_pos.append(pos)
        db_pass.append(np.full(len(pos), j))
        db_dev.append(np.full(len(pos), dev))
        db_enc.append(np.load(enc_path) if job.scoring != "random" else np.zeros((len(pos), 1)))
    db_pos_a = np.concatenate(db_pos)
    db_dev_a = np.concatenate(db_dev)
    seed = int(cache.key(q=q_id, row=job.row_key, s=job.seed)[:8], 16)
    K = kernel(job.scoring, q_enc, np.concatenate(db_enc), seed=seed)
    result: dict[str, np.ndarray] = {
        "q_pos": q_pos, "db_pos": db_pos_a, "db_pass": np.concatenate(db_pass),
        "db_ids": np.array([d[0] for d in job.database]),
    }
    from edge.evaluate.tracking import device_filtered_estimates, filtered_estimates

    q_times = np.load(job.query_times)
    db_enc_a = np.concatenate(db_enc) if job.scoring == "chi2_projected" else None
    for s in SETTINGS:
        cols = {"all": np.ones(len(db_pos_a), bool), "same": db_dev_a == q_dev,
                "cross": db_dev_a != q_dev}[s]
        if not cols.any():
            result[f"best_{s}"] = np.full(len(q_pos), -1)
            result[f"err_{s}"] = np.full(len(q_pos), np.nan)
            continue
        idx = np.flatnonzero(cols)
        best, err = best_match_errors(K[:, idx], q_pos, db_pos_a[idx])
        result[f"best_{s}"] = idx[best]
        result[f"err_{s}"] = err
        if job.use_filter:
            # the fast path's filter is fed as on the wearable: by the windowed query
            est = device_filtered_estimates(q_enc, db_enc_a[idx], db_pos_a[idx], q_times,
                                            seed=seed % (2**32)) \
                if job.scoring == "chi2_projected" else \
                filtered_estimates(K[:, idx], db_pos_a[idx], q_times)
            if est is not None:
                result[f"fest_{s}"] = est
                result[f"ferr_{s}"] = np.abs(q_pos - est) * 100.0
    routes = [job.route]
    zs = [best_zscore(K)]
    site_rows, site_routes, site_pos = [standardise_rows(K)], [np.full(K.shape[1], job.route)], [db_pos_a]
    for other_route, enc_path, db_paths in job.others:
        pos = np.concatenate([np.load(p) for _, p in db_paths])
        if job.scoring == "random":
            qe = q_enc
            dbe = np.zeros((len(pos), 1))
        else:
            qe = np.load(enc_path)
            dbe = np.concatenate([np.load(enc) for enc, _ in db_paths])
        routes.append(other_route)
        Ko = kernel(job.scoring, qe, dbe, seed=seed + len(routes))
        zs.append(best_zscore(Ko))
        site_rows.append(standardise_rows(Ko))
        site_routes.append(np.full(len(pos), other_route))
        site_pos.append(pos)
    result["routes"] = np.array(routes)
    result["route_scores"] = np.stack(zs, axis=1)
    if job.use_filter and len(routes) > 1:
        from edge.evaluate.tracking import filtered_site_estimates

        found = filtered_site_estimates(np.concatenate(site_rows, axis=1),
                                        np.concatenate(site_routes), np.concatenate(site_pos),
                                        q_times)
        if found is not None:
            result["rid_filter_route"] = np.array([routes.index(r) for r in found[0]])
            result["rid_filter_pos"] = found[1]
    if job.keep_kernel:
        result["kernel"] = K.astype(np.float16)
    return cache.save_npz(path, **result)
