"""The whole comparison on a folder of passes: stages 1-5 chained, cached, parallel.

:func:`evaluate` takes the passes (:func:`edge.evaluate.dataset.list_passes`),
the rows (:mod:`edge.evaluate.config`) and a preset, runs

1. descriptor samples per (pass, method)          -> ``OUT/cache/samples``
2. vocabularies per (route, held-out pass, method, encoding) -> ``OUT/cache/vocabularies``
3. encodings per (pass, method, vocabulary)       -> ``OUT/cache/encodings``
4. matching per (row, query pass)                 -> ``OUT/cache/matches``
5. pooled summaries                               -> ``OUT/results.json``

Fast-path rows (:attr:`edge.evaluate.config.Row.fast`) reuse their exact
row's HA vocabularies: stage 3 also encodes each pass through that
vocabulary's word cells (:func:`edge.evaluate.vocabularies.cells_ref`), and
stage 4 scores those histograms with the exact chi2 kernel (``cells``) or
with the fast path's projected kernel (``cells+projected``).

and returns the path of ``results.json``.  Every stage skips what is on
disk already, so adding a method to ``--methods`` costs only that method.
Rows whose descriptor is not available in this build are kept in the
results with ``status`` naming why (never with numbers).
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from edge.evaluate import cache
from edge.evaluate.config import FAST_CELLS, FAST_SPILL, Preset, Row
from edge.evaluate.dataset import PassInfo
from edge.evaluate.features import encode_pass, sample_descriptors
from edge.evaluate.matching import MatchJob, run_match
from edge.evaluate.parallel import run_jobs
from edge.evaluate.protocol import leave_one_journey_out
from edge.evaluate.summary import summarise_rows
from edge.evaluate.vocabularies import VocabRef, cells_ref, train, vocab_ref


def method_status(method: str, backend: str = "onnx") -> str | None:
    """``None`` when the descriptor ``method`` can run here with ``backend``, else why not."""
    import importlib.util

    if method == "random":
        return None
    from edge.descriptors import get_method

    try:
        mod = get_method(method)
    except ImportError as exc:
        return f"descriptor {method} is not available in this build ({exc.name or exc})"
    if not hasattr(mod, "describe"):
        return f"edge.descriptors.{method} has no describe()"
    if backend == "onnx" and importlib.util.find_spec(f"edge.graphs.desc_{method}") is None:
        return f"descriptor {method} has no ONNX graph in this build (use --backend reference)"
    return None


def sample_job(args):
    """Worker: ``(out, info, method, preset, seed, backend)`` -> descriptor samples path."""
    out, info, method, preset, seed, backend = args
    return sample_descriptors(out, info, method, preset.frames_per_pass,
                              preset.descriptors_per_frame, seed, backend)


def vocab_job(args):
    """Worker: the arguments of :func:`edge.evaluate.vocabularies.train` -> vocabulary path."""
    ref, method, route, trained_on, samples, k, iterations, seed = args
    return train(ref, method, route, trained_on, samples, k, iterations, seed)


def encode_job(args):
    """Worker: ``(out, info, method, refs, backend[, stride])`` -> encoding paths."""
    out, info, method, refs, backend, *stride = args
    return encode_pass(out, info, method, refs, backend, *stride)


def _positions(out: Path, info: PassInfo, stride: int = 1) -> tuple[str, str]:
    """Ground truth (metres) and ``t_mono`` of every ``stride``-th frame, as ``.npy`` paths."""
    from edge.passes import open_pass

    k = cache.key(stage="positions", pass_key=info.fingerprint, n=info.n_frames, stride=stride)
    path = Path(out) / "positions" / f"{info.pass_id}-{k}.npy"
    times = path.with_name(f"{info.pass_id}-{k}.times.npy")
    if not (path.is_file() and times.is_file()):
        p = open_pass(info.path)
        from edge.atomic import atomic_path

        with p:
            for target, values in ((times, p.times()), (path, p.positions())):
                with atomic_path(target) as tmp:
                    np.save(tmp, np.asarray(values, dtype=np.float64)[::stride])
    return str(path), str(times)


def evaluate(
    out: Path,
    passes: list[PassInfo],
    rows: list[Row],
    preset: Preset,
    jobs: int = 1,
    seed: int = 0,
    route_id: bool = True,
    kernel_query: str | None = None,
    backend: str = "onnx",
    frame_stride: int = 1,
    log=print,
) -> Path:
    """Run the comparison; returns ``OUT/results.json`` (see module docstring).

    ``frame_stride`` > 1 evaluates every ``frame_stride``-th frame of each pass
    (as query and as database frame); descriptor windows and vocabulary
    samples still use all frames.
    """
    out = Path(out)
    cdir = out / "cache"
    timings: dict[str, float] = {}
    by_route: dict[str, list[PassInfo]] = defaultdict(list)
    for p in passes:
        by_route[p.route].append(p)
    splits = leave_one_journey_out({r: [p.pass_id for p in ps] for r, ps in by_route.items()})
    info_of = {p.pass_id: p for p in passes}
    status = {r.method: method_status(r.method, backend) for r in rows}
    for m, why in status.items():
        if why:
            log(f"edge evaluate: skipping {m}: {why}")
    live = [r for r in rows if not status[r.method]]
    coded = sorted({r.method for r in live if r.encoding in ("ha", "vlad")})
    raw = sorted({r.method for r in live if r.encoding == "none"})
    encs_of = {m: sorted({r.encoding for r in live if r.method == m}) for m in coded}
    kernel_query = kernel_query or splits[0][1]

    t0 = time.perf_counter()
    sample_items = [(cdir, p, m, preset, seed, backend) for m in coded for p in passes]
    sample_paths = dict(zip([(a[2], a[1].pass_id) for a in sample_items],
                            run_jobs(sample_job, sample_items, jobs, "descriptor samples", "pass"),
                            strict=True))
    timings["samples"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    refs: dict[tuple[str, str, str, str], VocabRef] = {}  # (method, route, held_out, enc)
    vocab_items = []
    for m in coded:
        for route, held, train_ids in splits:
            smp = [sample_paths[(m, t)] for t in train_ids]
            for enc in encs_of[m]:
                k = preset.k_ha if enc == "ha" else preset.k_vlad
                ref = vocab_ref(cdir, route, held, m, enc, k, smp, preset.kmeans_iterations, seed)
                refs[(m, route, held, enc)] = ref
                vocab_items.append((ref, m, route, train_ids, smp, k, preset.kmeans_iterations, seed))
    run_jobs(vocab_job, vocab_items, jobs, "vocabularies", "vocabulary")
    timings["vocabularies"] = time.perf_counter() - t0

    # Route identification uses, for every other route, the vocabulary held out of its first pass.
    rid_held = {r: sorted(p.pass_id for p in ps)[0] for r, ps in by_route.items()}
    t0 = time.perf_counter()
    fast_methods = {r.method for r in live if r.fast}
    for (m, route, held, enc), ref in list(refs.items()):
        if enc == "ha" and m in fast_methods:
            train_ids = next(t for r, h, t in splits if (r, h) == (route, held))
            refs[(m, route, held, "ha_cells")] = cells_ref(
                ref, FAST_CELLS, seed, FAST_SPILL, [sample_paths[(m, t)] for t in train_ids])
    enc_items = []
    for m in coded:
        encs = encs_of[m] + (["ha_cells"] if m in fast_methods else [])
        for p in passes:
            mine = [refs[(m, p.route, h.pass_id, e)] for h in by_route[p.route]
                    for e in encs]
            theirs = [refs[(m, r, rid_held[r], e)] for r in by_route if r != p.route
                      for e in encs] if route_id else []
            enc_items.append((cdir, p, m, mine + theirs, backend, frame_stride))
    enc_items += [(cdir, p, m, None, backend, frame_stride) for m in raw for p in passes]
    enc_paths = run_jobs(encode_job, enc_items, jobs, "encodings", "pass")
    enc_of: dict[tuple[str, str, str], str] = {}  # (method, pass_id, vocab name or "raw")
    for item, paths in zip(enc_items, enc_paths, strict=True):
        _, p, m, vrefs, _, _ = item
        for ref, path in zip(vrefs or [None], paths, strict=True):
            enc_of[(m, p.pass_id, ref.name if ref else "raw")] = str(path)
    timings["encodings"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    frames_of = {p.pass_id: _positions(cdir, p, frame_stride) for p in passes}
    pos_of = {k: v[0] for k, v in frames_of.items()}
    match_items = []
    for row in live:
        for route, q, train_ids in splits:
            def encp(pid, r, h, row=row):
                if row.method == "random":
                    return ""
                if row.encoding == "none":
                    return enc_of[(row.method, pid, "raw")]
                enc = "ha_cells" if row.fast else row.encoding
                return enc_of[(row.method, pid, refs[(row.method, r, h, enc)].name)]

            qi = info_of[q]
            db = tuple((t, info_of[t].device, encp(t, route, q), pos_of[t]) for t in train_ids)
            others = ()
            if route_id:
                others = tuple(
                    (r, encp(q, r, rid_held[r]),
                     tuple((encp(p.pass_id, r, rid_held[r]), pos_of[p.pass_id]) for p in by_route[r]))
                    for r in sorted(by_route) if r != route)
            vpath = refs[(row.method, route, q, row.encoding)].path if row.encoding in ("ha", "vlad") else None
            match_items.append((row, route, q, MatchJob(
                row_key=row.key, route=route,
                scoring="chi2_projected" if row.fast == "cells+projected" else row.scoring,
                query=(q, qi.device, encp(q, route, q), pos_of[q]),
                query_times=frames_of[q][1], database=db,
                vocab_path=vpath, others=others, out=str(cdir), seed=seed,
                keep_kernel=(q == kernel_query))))
    match_paths = run_jobs(run_match, [m[3] for m in match_items], jobs, "matching", "pass")
    timings["matching"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    matches = defaultdict(list)
    for (row, route, q, _), path in zip(match_items, match_paths, strict=True):
        matches[row.key].append({"route": route, "query": q, "device": info_of[q].device,
                                 "path": str(path)})
    results = summarise_rows(rows, status, matches, seed=seed)
    timings["summaries"] = time.perf_counter() - t0
    meta = {
        "passes": [p.to_dict() for p in passes],
        "routes": sorted(by_route),
        "preset": preset.__dict__,
        "seed": seed,
        "jobs": jobs,
        "route_id": route_id,
        "backend": backend,
        "frame_stride": frame_stride,
        "kernel_query": kernel_query,
        "timings_s": timings,
    }
    return cache.save_json(out / "results.json", {"meta": meta, "rows": results})

