"""The whole comparison on a folder of passes: stages 1-5 chained, cached, on the batch engine.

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

and returns the path of ``results.json``.  Stages 1-4 are tasks of the batch
engine (:mod:`edge.batch`: this process, a local Dask cluster or a remote
one), keyed by the content hash of the cache file each makes
(:func:`task_key`); every task skips what is on disk already, so a rerun, a
second client, or adding a method to ``--methods`` costs only what is new.
Each task's CPU time is kept in ``results.json`` (``meta.task_costs``) and,
as it finishes, in the cache's ledger ``costs.jsonl``
(:func:`edge.batch.engine.read_ledger`).
Rows whose descriptor is not available in this build are kept in the
results with ``status`` naming why (never with numbers).
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edge.evaluate import cache
from edge.evaluate.config import FAST_CELLS, FAST_SPILL, Preset, Row, fast_params
from edge.evaluate.dataset import PassInfo
from edge.evaluate.features import (
    encode_pass,
    encoding_path,
    engine_of,
    sample_descriptors,
    sample_path,
)
from edge.evaluate.matching import MatchJob, run_match
from edge.evaluate.protocol import leave_one_journey_out
from edge.evaluate.summary import summarise_rows
from edge.evaluate.vocabularies import VocabRef, cells_ref, train, vocab_ref


def method_status(method: str, backend: str = "graph") -> str | None:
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
    if engine_of(backend) == "graph" and importlib.util.find_spec(f"edge.graphs.desc_{method}") is None:
        return f"descriptor {method} has no ONNX graph in this build (use --engine reference)"
    return None


def sample_job(args):
    """Worker: ``(out, info, method, preset, seed, backend[, policy])`` -> descriptor samples path."""
    out, info, method, preset, seed, backend, *policy = args
    return sample_descriptors(out, info, method, preset.frames_per_pass,
                              preset.descriptors_per_frame, seed, backend, *policy)


def vocab_job(args):
    """Worker: the arguments of :func:`edge.evaluate.vocabularies.train` -> vocabulary path."""
    ref, method, route, trained_on, samples, k, iterations, seed = args
    return train(ref, method, route, trained_on, samples, k, iterations, seed)


def encode_job(args):
    """Worker: ``(out, info, method, refs, backend[, stride[, policy]])`` -> encoding paths."""
    out, info, method, refs, backend, *rest = args
    return encode_pass(out, info, method, refs, backend, *rest)


def task_key(*paths) -> str:
    """The batch task key of the work that makes ``paths``: a hash of their absolute names.

    The cache paths already hold the content hash of everything they depend
    on; the absolute folder is added so two caches never share a task.
    """
    return cache.key(paths=[str(Path(p).resolve()) for p in paths])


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


@dataclass
class _Run:
    """What every stage of one evaluation needs: where, what, and how."""

    cdir: Path
    passes: list[PassInfo]
    preset: Preset
    engine: object  # edge.batch.Engine
    seed: int
    route_id: bool
    backend: str
    frame_stride: int
    by_route: dict[str, list[PassInfo]] = field(default_factory=dict)
    splits: list[tuple[str, str, list[str]]] = field(default_factory=list)
    info_of: dict[str, PassInfo] = field(default_factory=dict)
    rid_held: dict[str, str] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        by_route: dict[str, list[PassInfo]] = defaultdict(list)
        for p in self.passes:
            by_route[p.route].append(p)
        self.by_route = by_route
        self.splits = leave_one_journey_out({r: [p.pass_id for p in ps]
                                             for r, ps in by_route.items()})
        self.info_of = {p.pass_id: p for p in self.passes}
        # Route identification uses, for every other route, the vocabulary held out of
        # its first pass.
        self.rid_held = {r: sorted(p.pass_id for p in ps)[0] for r, ps in by_route.items()}


def evaluate(
    out: Path,
    passes: list[PassInfo],
    rows: list[Row],
    preset: Preset,
    jobs: int = 1,
    seed: int = 0,
    route_id: bool = True,
    kernel_query: str | None = None,
    backend: str = "graph",
    frame_stride: int = 1,
    log=print,
    engine=None,
    cache_dir: Path | None = None,
) -> Path:
    """Run the comparison; returns ``OUT/results.json`` (see module docstring).

    ``frame_stride`` > 1 evaluates every ``frame_stride``-th frame of each pass
    (as query and as database frame); descriptor windows and vocabulary
    samples still use all frames.  ``engine``: an :class:`edge.batch.Engine`
    (default: one of ``jobs`` local workers); ``cache_dir``: the stages' cache
    (default ``OUT/cache``; on a cluster, a folder every worker sees).
    """
    if engine is None:
        from edge.batch import open_engine

        with open_engine(jobs, shared=cache_dir or Path(out) / "cache") as engine:
            return evaluate(out, passes, rows, preset, jobs, seed, route_id, kernel_query,
                            backend, frame_stride, log, engine, cache_dir)
    out = Path(out).resolve()
    backend = engine_of(backend)
    cdir = Path(cache_dir).resolve() if cache_dir is not None else out / "cache"
    run = _Run(cdir, passes, preset, engine, seed, route_id, backend, frame_stride)
    if engine.ledger is None:
        engine.keep_ledger(cdir / "costs.jsonl")
    status = {r.method: method_status(r.method, backend) for r in rows}
    for m, why in status.items():
        if why:
            log(f"edge evaluate: skipping {m}: {why}")
    live = [r for r in rows if not status[r.method]]
    coded = sorted({r.method for r in live if r.encoding in ("ha", "vlad")})
    raw = sorted({r.method for r in live if r.encoding == "none"})
    encs_of = {m: sorted({r.encoding for r in live if r.method == m}) for m in coded}
    kernel_query = kernel_query or run.splits[0][1]

    sample_paths = _timed(run, "samples", _sample_stage, run, coded)
    refs = _timed(run, "vocabularies", _vocabulary_stage, run, coded, encs_of, sample_paths)
    fast_methods = {r.method for r in live if r.fast}
    enc_of = _timed(run, "encodings", _encoding_stage, run, coded, raw, encs_of, refs,
                    fast_methods, sample_paths)
    matched = _timed(run, "matching", _matching_stage, run, live, refs, enc_of, kernel_query)
    results = _timed(run, "summaries", _summary_stage, run, rows, status, matched)
    meta = {
        "passes": [p.to_dict() for p in passes],
        "routes": sorted(run.by_route),
        "preset": preset.__dict__,
        "seed": seed,
        "jobs": jobs,
        "engine": {"where": engine.where, "workers": engine.workers},
        "task_costs": engine.cost_summary(),
        "route_id": route_id,
        "backend": backend,
        "frame_stride": frame_stride,
        "kernel_query": kernel_query,
        "timings_s": run.timings,
    }
    return cache.save_json(out / "results.json", {"meta": meta, "rows": results})


def _timed(run: _Run, name: str, stage, *args):
    """``stage(*args)``, its wall time kept in ``run.timings[name]`` (seconds)."""
    t0 = time.perf_counter()
    try:
        return stage(*args)
    finally:
        run.timings[name] = time.perf_counter() - t0


def _sample_stage(run: _Run, coded: list[str]) -> dict[tuple[str, str], str]:
    """Stage 1: descriptor samples of every (method, pass): ``{(method, pass_id): .npy}``."""
    items = [(run.cdir, p, m, run.preset, run.seed, run.backend) for m in coded for p in run.passes]
    pr = run.preset
    keys = [task_key(sample_path(run.cdir, p, m, pr.frames_per_pass, pr.descriptors_per_frame,
                                 run.seed, run.backend)) for _, p, m, *_ in items]
    paths = run.engine.map("samples", sample_job, items, keys, [pr.frames_per_pass] * len(items),
                           "descriptor samples", "pass")
    return dict(zip([(a[2], a[1].pass_id) for a in items], paths, strict=True))


def _vocabulary_stage(run: _Run, coded, encs_of, sample_paths) -> dict[tuple, VocabRef]:
    """Stage 2: one vocabulary per (method, route, held-out pass, encoding), trained."""
    refs: dict[tuple[str, str, str, str], VocabRef] = {}  # (method, route, held_out, enc)
    items = []
    iterations = run.preset.kmeans_iterations
    for m in coded:
        for route, held, train_ids in run.splits:
            smp = [sample_paths[(m, t)] for t in train_ids]
            for enc in encs_of[m]:
                k = run.preset.k_ha if enc == "ha" else run.preset.k_vlad
                ref = vocab_ref(run.cdir, route, held, m, enc, k, smp, iterations, run.seed)
                refs[(m, route, held, enc)] = ref
                items.append((ref, m, route, train_ids, smp, k, iterations, run.seed))
    per_pass = run.preset.frames_per_pass * run.preset.descriptors_per_frame
    run.engine.map("vocabularies", vocab_job, items, [task_key(it[0].path) for it in items],
                   [len(it[3]) * per_pass * it[5] * it[6] / 1e9 for it in items],
                   "vocabularies", "vocabulary")
    return refs


def _encoding_stage(run: _Run, coded, raw, encs_of, refs, fast_methods,
                    sample_paths) -> dict[tuple[str, str, str], str]:
    """Stage 3: every pass encoded under its route's vocabularies (and, for route
    identification, one of each other route); fast-path methods also through their
    word cells (``refs`` gains them).  ``{(method, pass_id, vocab name or "raw"): .npy}``."""
    for (m, route, held, enc), ref in list(refs.items()):
        if enc == "ha" and m in fast_methods:
            train_ids = next(t for r, h, t in run.splits if (r, h) == (route, held))
            refs[(m, route, held, "ha_cells")] = cells_ref(
                ref, FAST_CELLS, run.seed, FAST_SPILL, [sample_paths[(m, t)] for t in train_ids],
                params=fast_params(m))
    items = []
    for m in coded:
        encs = encs_of[m] + (["ha_cells"] if m in fast_methods else [])
        for p in run.passes:
            mine = [refs[(m, p.route, h.pass_id, e)] for h in run.by_route[p.route]
                    for e in encs]
            theirs = [refs[(m, r, run.rid_held[r], e)] for r in run.by_route if r != p.route
                      for e in encs] if run.route_id else []
            items.append((run.cdir, p, m, mine + theirs, run.backend, run.frame_stride))
    items += [(run.cdir, p, m, None, run.backend, run.frame_stride) for m in raw for p in run.passes]
    keys = [task_key(*[encoding_path(run.cdir, p, m, v, run.backend, run.frame_stride)
                       for v in (vrefs or [None])]) for _, p, m, vrefs, *_ in items]
    frames = [-(-p.n_frames // run.frame_stride) for _, p, *_ in items]
    paths_of = run.engine.map("encodings", encode_job, items, keys, frames, "encodings", "pass")
    enc_of: dict[tuple[str, str, str], str] = {}
    for item, paths in zip(items, paths_of, strict=True):
        _, p, m, vrefs, _, _ = item
        for ref, path in zip(vrefs or [None], paths, strict=True):
            enc_of[(m, p.pass_id, ref.name if ref else "raw")] = str(path)
    return enc_of


def _matching_stage(run: _Run, live: list[Row], refs, enc_of, kernel_query: str) -> list:
    """Stage 4: every row's query passes matched; ``[(row, route, query, match .npz)]``."""
    frames_of = {p.pass_id: _positions(run.cdir, p, run.frame_stride) for p in run.passes}
    pos_of = {k: v[0] for k, v in frames_of.items()}
    info_of, by_route, rid_held = run.info_of, run.by_route, run.rid_held
    items = []
    for row in live:
        for route, q, train_ids in run.splits:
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
            if run.route_id:
                others = tuple(
                    (r, encp(q, r, rid_held[r]),
                     tuple((encp(p.pass_id, r, rid_held[r]), pos_of[p.pass_id]) for p in by_route[r]))
                    for r in sorted(by_route) if r != route)
            vpath = refs[(row.method, route, q, row.encoding)].path if row.encoding in ("ha", "vlad") else None
            items.append((row, route, q, MatchJob(
                row_key=row.key, route=route,
                scoring="chi2_projected" if row.fast == "cells+projected" else row.scoring,
                query=(q, qi.device, encp(q, route, q), pos_of[q]),
                query_times=frames_of[q][1], database=db,
                vocab_path=vpath, others=others, out=str(run.cdir), seed=run.seed,
                keep_kernel=(q == kernel_query))))
    jobs = [m[3] for m in items]
    paths = run.engine.map("matching", run_match, jobs, [task_key(j.path) for j in jobs],
                           [_match_units(j, info_of, run.frame_stride) for j in jobs],
                           "matching", "pass")
    return [(row, route, q, path) for (row, route, q, _), path in zip(items, paths, strict=True)]


def _match_units(job: MatchJob, info_of: dict[str, PassInfo], stride: int) -> float:
    """Size of a matching task: query frames x database frames, in millions."""
    n = lambda pid: -(-info_of[pid].n_frames // stride)  # noqa: E731
    return n(job.query[0]) * sum(n(d[0]) for d in job.database) / 1e6


def _summary_stage(run: _Run, rows: list[Row], status, matched) -> list[dict]:
    """Stage 5: the pooled numbers of every row (:func:`summarise_rows`)."""
    matches = defaultdict(list)
    for row, route, q, path in matched:
        matches[row.key].append({"route": route, "query": q, "device": run.info_of[q].device,
                                 "path": str(path)})
    return summarise_rows(rows, status, matches, seed=run.seed)
