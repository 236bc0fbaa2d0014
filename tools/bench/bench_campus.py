"""The query at campus size: 1,000,000 frames over 50 routes, against the 90,000-frame index.

``run(work)`` prints, from one run on this machine with the core's sgemm rate
measured in it (:func:`bench_realtime.sgemm_gflops`):

- per index (90,000 frames of six routes, :func:`bench_realtime.synthetic_index`;
  1,000,000 frames of 50 routes, :func:`campus_rows`), the CPU ms a frame of
  the query and the filter while tracking (:class:`edge.index.windowed.WindowedMatcher`
  through :class:`edge.localize.pipeline.Localizer`, the queries fresh draws
  along a 1.3 m/s walk, :func:`bench_realtime.walk_codes`; median, mean and
  95th percentile, the mean including the periodic full searches), the CPU ms
  of one full search (a wearer who is lost), the frame's query cost in
  sgemm-GFLOP (CPU ms x GFLOPS / 1000) and the frames per second that leaves a
  Raspberry Pi 4 core (14.4 GFLOPS) for the query alone (an *estimate* by FLOP
  rate, not a measurement), the process's resident memory with the index
  open and queried, and the kidnap recovery: the wearer carried to another
  route mid-walk, the seconds of walking at 15 fps until the filtered
  estimate is on the right route within 2 m (median and max over the kidnaps);
- every index is measured in a fresh process of its own (spawned, BLAS at one
  thread), so its resident memory is its own;
- the cases (:data:`CASES`): the 90,000-frame index queried exactly (the
  exhaustive chi2 of :class:`edge.index.Matcher` through the same filter, only
  its kidnaps: the reference that tells a place no query finds again from one
  the fast query misses, :data:`EXACT_CASE`); the 90,000-frame index with
  every full search over all rows (the device's query until now); the campus so, with its full searches
  over 1,024 coarse cells (:class:`edge.index.coarse.CoarseCells`), and with the
  compact scores by one projection per group of cells as well
  (:class:`edge.index.coarse.LocalProjections`, 16 and 64 groups).  The table
  splits each frame's CPU time into the filter's update, the matcher's plan
  (the filter's estimate and window) and the rest, the query.

The campus is ten buildings of five 120 m routes, each built by
:func:`bench_realtime.synthetic_index` (a building's routes share its word
topics, so they look alike; buildings differ), ten passes of every route:
its 1,000,000 rows are written once into an index rows sidecar
(:mod:`edge.index.sidecar`, about 5 GB) under ``work/campus`` and mapped at
every later run, as a device maps its index; the projection and the coarse
cells are cached beside it.  The first run takes several minutes to make them.
Figures go to ``work/bench_campus.json``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PI4_GFLOPS = 14.4
BUILDINGS, ROUTES_PER_BUILDING, PLACES, PASSES = 10, 5, 2000, 10
CAMPUS_N = BUILDINGS * ROUTES_PER_BUILDING * PLACES * PASSES  # 1,000,000
CAMPUS_KEY = f"bench-campus/1 {BUILDINGS}x{ROUTES_PER_BUILDING} routes {PLACES} places " \
             f"{PASSES} passes seeds 100+"
MODEL = {"sha256": "f" * 64, "scoring": "chi2", "encoding": "ha", "method": "sf_gabor"}


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ------------------------------------------------------------------ the campus rows


def campus_rows(work: Path, log=print):
    """:class:`edge.index.mapped_rows.Rows` of the campus, from its rows sidecar under ``work``
    (made the first time: ten :func:`bench_realtime.synthetic_index` buildings of five
    routes, ``(N,)`` rows in route, pass, frame order)."""
    from edge.index.sidecar import open_sidecar

    path = Path(work) / "campus.rows"
    rows, why = open_sidecar(path, CAMPUS_KEY)
    if rows is not None:
        return rows
    log(f"campus: making {CAMPUS_N:,} rows into {path} ({why}); this takes minutes")
    _make_campus(path, log)
    rows, why = open_sidecar(path, CAMPUS_KEY)
    if rows is None:
        raise RuntimeError(f"the campus rows just written to {path} do not open: {why}")
    return rows


def _make_campus(path: Path, log) -> None:
    """Write the campus sidecar: every building's rows appended to raw files, then one
    :func:`edge.index.sidecar.write_sidecar` over them (mapped), then the raw files removed."""
    from edge.index.encoding_set import EncodingSet
    from edge.index.mapped_rows import Rows
    from edge.index.sidecar import word_dtype, write_sidecar

    br = _module("bench_realtime")
    path.parent.mkdir(parents=True, exist_ok=True)
    raw_w, raw_v = path.with_suffix(".words.tmp"), path.with_suffix(".values.tmp")
    per_building = ROUTES_PER_BUILDING * PLACES * PASSES
    lens, frame_idx, positions, routes, pass_ids = [], [], [], [], []
    t0 = time.perf_counter()
    saved = br.ROUTES
    try:
        br.ROUTES = ROUTES_PER_BUILDING  # synthetic_index's routes per call
        with open(raw_w, "wb") as fw, open(raw_v, "wb") as fv:
            for b in range(BUILDINGS):
                db = br.synthetic_index(per_building, seed=100 + b, places=PLACES)
                fw.write(memoryview(db.words.astype(np.uint16)).cast("B"))
                fv.write(memoryview(db.values.astype(np.float32)).cast("B"))
                lens.append(np.diff(db.indptr))
                frame_idx.append(db.frame_idx)
                positions.append(db.positions)
                first = b * ROUTES_PER_BUILDING
                routes.append(np.array([f"C{first + int(r[1:])}" for r in db.routes], object))
                pass_ids.append(np.array([f"C{first + int(p[1:].split('_')[0])}_{p.split('_')[1]}"
                                          for p in db.pass_ids], object))
                del db
                log(f"campus: building {b + 1}/{BUILDINGS} "
                    f"({(b + 1) * per_building:,} rows, {time.perf_counter() - t0:.0f} s)")
    finally:
        br.ROUTES = saved
    indptr = np.r_[0, np.cumsum(np.concatenate(lens))].astype(np.int64)
    nnz = int(indptr[-1])
    words = np.memmap(raw_w, np.uint16, "r", shape=(nnz,))
    values = np.memmap(raw_v, np.float32, "r", shape=(nnz,))
    n = indptr.size - 1
    db = EncodingSet(model=MODEL, kind="sparse", dim=br.K, frame_ids=np.arange(n),
                     frame_idx=np.concatenate(frame_idx), pass_ids=np.concatenate(pass_ids),
                     routes=np.concatenate(routes), positions=np.concatenate(positions),
                     indptr=indptr, words=words, values=values)
    rows = Rows.from_encodings(CAMPUS_KEY, db, word_dtype(br.K))
    log(f"campus: {n:,} rows, {nnz / n:.0f} non-zeros a row; writing the sidecar "
        f"({time.perf_counter() - t0:.0f} s)")
    write_sidecar(path, rows, MODEL["sha256"])  # atomic: a temporary file renamed over it
    del rows, db, words, values
    raw_w.unlink()
    raw_v.unlink()
    log(f"campus: sidecar written ({path.stat().st_size / 1e9:.1f} GB, "
        f"{time.perf_counter() - t0:.0f} s)")


# ------------------------------------------------------------------ the 90,000-frame index


def small_rows(work: Path, log=print):
    """:class:`edge.index.mapped_rows.Rows` of :func:`bench_realtime.synthetic_index` ``(90000)``,
    kept in a rows sidecar under ``work`` like the campus's (so both are read alike)."""
    from edge.index.mapped_rows import Rows
    from edge.index.sidecar import open_sidecar, word_dtype, write_sidecar

    br = _module("bench_realtime")
    key = f"bench-campus/1 synthetic_index({br.INDEX_N})"
    path = Path(work) / "small.rows"
    rows, why = open_sidecar(path, key)
    if rows is None:
        log(f"small index: making {br.INDEX_N:,} rows into {path} ({why})")
        db = br.synthetic_index(br.INDEX_N)
        db.model = MODEL
        path.parent.mkdir(parents=True, exist_ok=True)
        write_sidecar(path, Rows.from_encodings(key, db, word_dtype(br.K)), MODEL["sha256"])
        rows, why = open_sidecar(path, key)
        if rows is None:
            raise RuntimeError(f"the rows just written to {path} do not open: {why}")
    return rows


# ------------------------------------------------------------------ walks and kidnaps


class _RouteView:
    """What :func:`bench_realtime.walk_codes` reads of an index, for one route of it: that
    route's rows (``first`` on, ``places`` a pass) read through the sidecar's reader, so a
    walk never maps the whole index."""

    def __init__(self, read_rows, dim: int, first: int, places: int, passes: int,
                 spacing_m: float) -> None:
        self.read_rows, self.dim, self.first = read_rows, dim, first
        self.frame_idx = np.array([0, places - 1])
        self.positions = np.array([0.0, spacing_m])
        self.routes = np.zeros(places * passes)

    def row(self, i: int) -> np.ndarray:
        _, words, values = self.read_rows(np.array([self.first + int(i)]))
        out = np.zeros(self.dim, np.float32)
        out[words] = values
        return out


def _routes(db) -> dict[str, tuple[int, int, int]]:
    """``{route: (first row, places, passes)}`` of an index in route, pass, frame order."""
    out = {}
    names = db.routes
    starts = np.flatnonzero(np.r_[True, names[1:] != names[:-1]])
    ends = np.r_[starts[1:], len(db)]
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        places = int(np.max(db.frame_idx[a:b])) + 1
        out[str(names[a])] = (a, places, (b - a) // places)
    return out


def _segment(db, route: str, start: int, n: int, rng):
    """``(codes, truth_m)`` of a walk of ``n`` frames on ``route`` from place ``start``."""
    br = _module("bench_realtime")
    first, places, passes = _routes_cache(db)[route]
    view = _RouteView(db.sidecar.read_rows, db.dim, first, places, passes,
                      float(db.positions[first + 1] - db.positions[first]))
    return br.walk_codes(view, rng, n, start=start)


_ROUTES: dict[int, dict] = {}


def _routes_cache(db) -> dict:
    if id(db) not in _ROUTES:
        _ROUTES[id(db)] = _routes(db)
    return _ROUTES[id(db)]


WARM, TIMED, WALKS = 45, 120, 3  # frames to lock on, frames timed, walks (seeds 5, 6, 7)
KIDNAPS, AFTER = 6, 75  # kidnaps in one stream, frames walked after each
FPS = 15.0


def _push_all(loc, codes, t0: int):
    """Push ``codes`` through ``loc`` (its encoder hands them out); ``(estimates, cpu s)``."""
    thumb = np.zeros((117, 208, 3), np.uint8)
    loc.encoder.codes = iter(codes)
    est, cpu = [], []
    for i in range(len(codes)):
        c = time.process_time()
        est.extend(loc.push(thumb, (t0 + i) / FPS))
        cpu.append(time.process_time() - c)
    return est, cpu


def tracking(db, matcher) -> dict:
    """CPU ms a frame of ``Localizer.push`` (query and filter; the encodings prepared) over
    ``WALKS`` walks on the first route: ``TIMED`` frames after ``WARM`` to lock on."""
    br = _module("bench_realtime")
    from edge.localize.pipeline import Localizer

    first_route = str(db.routes[0])
    cpu, errs, fulls = [], [], 0
    spent = {"filter": 0.0, "plan": 0.0}
    for w in range(WALKS):
        rng = np.random.default_rng(5 + w)
        codes, truth = _segment(db, first_route, 100, WARM + TIMED, rng)
        loc = Localizer(br._Replay([], dim=db.dim), matcher, use_filter=True)
        matcher.reset()
        est, c = _push_all(loc, codes[:WARM], 0)
        f0 = getattr(matcher, "full_searches", 0)
        with _timing(loc.filter, "update", spent, "filter"), \
                _timing(matcher, "plan", spent, "plan"):
            e2, c2 = _push_all(loc, codes[WARM:], WARM)
        fulls += getattr(matcher, "full_searches", 0) - f0
        cpu += c2
        errs += list(np.abs(np.array([e.position_m for e in e2]) - truth[WARM:]))
    ms = 1e3 * np.array(cpu)
    return {"median_ms": float(np.median(ms)), "mean_ms": float(np.mean(ms)),
            "p95_ms": float(np.percentile(ms, 95)), "full_share": fulls / len(ms),
            "median_err_m": float(np.median(errs)),
            "filter_update_mean_ms": 1e3 * spent["filter"] / len(ms),
            "plan_mean_ms": 1e3 * spent["plan"] / len(ms)}


class _timing:
    """Add the CPU seconds of ``obj.name(...)`` calls to ``spent[key]`` while in the block."""

    def __init__(self, obj, name: str, spent: dict, key: str) -> None:
        self.obj, self.name, self.spent, self.key = obj, name, spent, key

    def __enter__(self):
        inner = getattr(self.obj, self.name)

        def timed(*a, **k):
            c = time.process_time()
            try:
                return inner(*a, **k)
            finally:
                self.spent[self.key] += time.process_time() - c

        setattr(self.obj, self.name, timed)
        return self

    def __exit__(self, *exc) -> None:
        delattr(self.obj, self.name)  # the class's method again


def full_search_ms(db, matcher, reps: int = 15) -> float:
    """Median CPU ms of one full search (a lost wearer's query) of fresh draws on the first
    route, the matcher reset before each (no window)."""
    rng = np.random.default_rng(3)
    codes, _ = _segment(db, str(db.routes[0]), 200, reps + 1, rng)
    out = []
    for q in codes:
        if hasattr(matcher, "reset"):
            matcher.reset()
        c = time.process_time()
        matcher.query(q)
        out.append(time.process_time() - c)
    return 1e3 * float(np.median(out[1:]))


def kidnaps(db, matcher, seed: int = 11) -> dict:
    """Seconds (at 15 fps) from each kidnap until the filtered estimate is on the right route
    within 2 m: one stream, ``WARM`` frames on the first route then ``KIDNAPS`` times
    carried to a random place of another random route and ``AFTER`` frames walked there."""
    br = _module("bench_realtime")
    from edge.localize.pipeline import Localizer

    rng = np.random.default_rng(seed)
    routes = _routes_cache(db)
    names = sorted(routes)
    loc = Localizer(br._Replay([], dim=db.dim), matcher, use_filter=True)
    if hasattr(matcher, "reset"):  # a windowed matcher's plan; the exact Matcher has none
        matcher.reset()
    here = str(db.routes[0])
    codes, truth = _segment(db, here, 100, WARM, rng)
    _push_all(loc, codes, 0)
    t, out, cpu, route_s, hits, where = WARM, [], [], [], [], []
    for _ in range(KIDNAPS):
        here = str(rng.choice([r for r in names if r != here]))
        places = routes[here][1]
        start = int(rng.integers(0, places - int(AFTER * 1.3 / FPS / 0.06) - 2))
        codes, truth = _segment(db, here, start, AFTER, rng)
        est, c = _push_all(loc, codes, t)
        t += AFTER
        cpu += c
        ok = [e.route == here and abs(e.position_m - x) <= 2.0
              for e, x in zip(est, truth, strict=True)]
        out.append((ok.index(True) + 1) / FPS if any(ok) else float("inf"))
        on = [e.route == here for e in est]
        route_s.append((on.index(True) + 1) / FPS if any(on) else float("inf"))
        hits.append(float(np.mean([e.match_route == here and abs(e.match_position_m - x) <= 2.0
                                   for e, x in zip(est, truth, strict=True)])))
        where.append(f"{here}@{start * 0.06:.0f}m")
    return {"seconds": out, "median_s": float(np.median(out)), "max_s": float(np.max(out)),
            "route_seconds": route_s, "single_frame_hits": hits, "to": where,
            "recovered": int(np.sum(np.isfinite(out))), "cpu_mean_ms": 1e3 * float(np.mean(cpu))}


def _memory_mb() -> dict:
    """``VmRSS``, ``VmHWM``, ``RssAnon`` and ``RssFile`` (mapped file pages, which the kernel
    can drop) of this process, MB (Linux; empty elsewhere)."""
    out = {}
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(("VmRSS:", "VmHWM:", "RssAnon:", "RssFile:")):
                out[line.split(":")[0]] = int(line.split()[1]) / 1024
    except OSError:
        pass
    return out


#: The reference: the exact chi2 query (edge.index.Matcher, every row's inverted-file
#: score) through the same filter, on the 90,000-frame index; only its kidnaps are run (a
#: query costs about 180 ms), to tell the places no search finds again from what the fast
#: query misses.
EXACT_CASE = "90,000 frames, exact chi2 (reference)"

CASES = {  # name: (index, WindowedMatcher's coarse cells, probes, groups)
    EXACT_CASE: ("small", None, None, None),
    "90,000 frames": ("small", None, 32, None),
    "1,000,000 frames, every row in full": ("campus", None, 32, None),
    "1,000,000 frames, coarse 1024 cells": ("campus", 1024, 32, None),
    "1,000,000 frames, coarse 1024 cells, 16 groups": ("campus", 1024, 32, 16),
    "1,000,000 frames, coarse 1024 cells, 64 groups": ("campus", 1024, 32, 64),
}


def worker(case: str, work: Path) -> dict:
    """Measure one of :data:`CASES` (in a process of its own): its figures as a dict."""
    from edge.index.windowed import WindowedMatcher

    which, cells, probes, groups = CASES[case]
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    rows = (campus_rows if which == "campus" else small_rows)(work, log)
    db = rows.select(MODEL, [], [])
    if case == EXACT_CASE:
        from edge.index import Matcher

        t0 = time.process_time()
        m = Matcher(db)
        log(f"{case}: inverted file built ({time.process_time() - t0:.1f} s CPU)")
        return {"case": case, "rows": len(db), "routes": len(set(db.routes)), "cells": None,
                "probes": None, "groups": None, "setup_cpu_s": time.process_time() - t0,
                "kidnap": kidnaps(db, m), "memory_mb": _memory_mb()}
    t0 = time.process_time()
    coarse = {} if cells is None else {"cells": cells, "probes": probes, "groups": groups}
    m = WindowedMatcher(db, cache=work / f"{which}.projection.npz", **coarse)
    setup = time.process_time() - t0
    import edge.index.fast

    log(f"{case}: matcher ready ({m.cache_status}, {setup:.1f} s CPU; {edge.index.fast.__file__})")
    res = {"case": case, "rows": len(db), "routes": len(set(db.routes)), "cells": cells,
           "probes": probes, "groups": groups, "setup_cpu_s": setup, "projection": m.cache_status}
    res["tracking"] = tracking(db, m)
    res["full_ms"] = full_search_ms(db, m)
    res["kidnap"] = kidnaps(db, m)
    res["memory_mb"] = _memory_mb()
    res["coarse_rows_scored"] = None if getattr(m, "coarse", None) is None else \
        float(np.mean(m.coarse.sizes) * probes)
    return res


def run(work: Path) -> None:
    """Measure every case in its own spawned process and print the table (module docstring)."""
    import subprocess

    br = _module("bench_realtime")
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    peak0 = br.sgemm_gflops()
    print(f"core: sgemm {peak0:.1f} GFLOPS at the start (float32 1024^3, 1 thread, CPU time); "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    results = []
    for case in CASES:
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "worker", case,
                              str(work)], env=env, stdout=subprocess.PIPE, text=True, check=False)
        if out.returncode != 0:
            print(f"{case}: failed (exit {out.returncode})", flush=True)
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        r["wall_s"] = time.perf_counter() - t0
        results.append(r)
        print(f"{case}: measured in {r['wall_s']:.0f} s", flush=True)
    peak1 = br.sgemm_gflops()
    peak = (peak0 + peak1) / 2
    print(f"core: sgemm {peak1:.1f} GFLOPS at the end, {peak:.1f} used; load average "
          f"{os.getloadavg()[0]:.1f}")
    _table(results, peak)
    from edge.atomic import write_text

    write_text(work / "bench_campus.json", json.dumps(
        {"sgemm_gflops": peak, "sgemm_start": peak0, "sgemm_end": peak1, "cases": results},
        indent=2))


def _table(results: list[dict], peak: float) -> None:
    print("\nthe query and the filter while tracking (Localizer.push, the encodings prepared: "
          "no encoder), one thread, CPU ms a frame")
    head = (f"{'index':<47} {'median':>7} {'mean':>7} {'p95':>7} {'filter':>7} {'plan':>6} "
            f"{'full %':>6} {'full ms':>8} {'sGFLOP':>7} {'Pi 4 ms*':>8} {'RSS MB':>7} {'anon':>6} "
            f"{'kidnap s med':>12} {'max':>6} {'found':>5} {'err m':>6}")
    print(head)
    print("-" * len(head))
    for r in results:
        t, k = r.get("tracking"), r["kidnap"]
        if t is None:  # the exact reference: kidnaps only
            print(f"{r['case']:<47} {'-':>7} {'-':>7} {'-':>7} {'-':>7} {'-':>6} {'-':>6} "
                  f"{'-':>8} {'-':>7} {'-':>8} {r['memory_mb'].get('VmRSS', float('nan')):>7.0f} "
                  f"{r['memory_mb'].get('RssAnon', float('nan')):>6.0f} "
                  f"{k['median_s']:>12.2f} {k['max_s']:>6.2f} {k['recovered']:>3}/{KIDNAPS} "
                  f"{'-':>6}")
            continue
        g = t["mean_ms"] * peak / 1e3  # sgemm-GFLOP of the mean frame
        print(f"{r['case']:<47} {t['median_ms']:>7.2f} {t['mean_ms']:>7.2f} {t['p95_ms']:>7.2f} "
              f"{t['filter_update_mean_ms']:>7.2f} {t['plan_mean_ms']:>6.2f} "
              f"{100 * t['full_share']:>6.0f} {r['full_ms']:>8.2f} {g:>7.3f} "
              f"{1e3 * g / PI4_GFLOPS:>8.1f} {r['memory_mb'].get('VmRSS', float('nan')):>7.0f} "
              f"{r['memory_mb'].get('RssAnon', float('nan')):>6.0f} "
              f"{k['median_s']:>12.2f} {k['max_s']:>6.2f} {k['recovered']:>3}/{KIDNAPS} "
              f"{t['median_err_m']:>6.3f}")
    print(f"(median, mean, p95: CPU ms of Localizer.push; filter: of it, the mean frame's "
          "GridFilter.update; plan: the matcher's plan (the filter's estimate and window); "
          f"sGFLOP: sgemm-GFLOP, the mean frame's CPU ms x {peak:.1f} GFLOPS / 1000; * Pi 4 ms: "
          f"an estimate by FLOP rate, ms x {peak:.1f} / {PI4_GFLOPS}, not a measurement; full %: "
          "frames searched in full while tracking; full ms: one full search of a lost wearer; "
          "RSS: the measuring process's resident memory after its walks (index mapped, rows "
          "read as re-ranked), anon: of it, what is not pages of mapped files (those the "
          f"kernel can drop and read again); kidnap: {KIDNAPS} kidnaps to random places of other routes, "
          "seconds of walking at 15 fps until the filtered estimate is on the right route "
          "within 2 m)")
    _kidnap_table(results)


def _kidnap_table(results: list[dict]) -> None:
    """Each kidnap of each case: seconds until found (``-``: not within the walk) and the
    share of its frames whose single-frame best match was right (within 2 m)."""
    print(f"\nkidnaps one by one: seconds of walking until found ('-': not in {AFTER / FPS:g} s), "
          "and in brackets the share of the walk's frames whose own best match was within 2 m")
    for r in results:
        k = r["kidnap"]
        cells = [f"{to} {'-' if not np.isfinite(sec) else f'{sec:.2f}'} ({hit:.2f})"
                 for to, sec, hit in zip(k["to"], k["seconds"], k["single_frame_hits"],
                                         strict=True)]
        print(f"{r['case']:<47} " + "  ".join(cells))


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "make":
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            campus_rows(Path(sys.argv[2]), log=lambda s: print(s, flush=True))
    elif len(sys.argv) > 3 and sys.argv[1] == "worker":
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            print(json.dumps(worker(sys.argv[2], Path(sys.argv[3]))))
    else:
        run(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("work/bench/bench_campus"))
