"""Real time on one core: every stage of the live pipeline, exact against fast, and its accuracy.

``run(work)`` prints, from one run on this machine:

1. **the core**: single-thread sgemm rate (NumPy float32 1024^3 in a subprocess
   with ``OMP/OPENBLAS/MKL_NUM_THREADS=1``; also without ``OPENBLAS_CORETYPE``
   where it is set), and the load average;
2. **stages**, per method: ms per frame on one thread (median CPU time of the
   process, ``time.process_time``, which the machine's other jobs do not
   inflate; wall-clock medians beside it), GFLOP per frame, and the share of
   the core's sgemm peak.  Stages: ``desc`` (the descriptor graph),
   ``ha flat`` (exact HA-4000), ``ha cells`` (the same 4000 words searched in
   32 cells with spill 1.0, :func:`edge.vocab.cells.word_cells`), ``query exact`` / ``query
   fast`` (:class:`edge.index.Matcher` / :class:`edge.index.fast.ProjectedMatcher`
   over 90,000 frames of six routes), ``filter`` (:class:`edge.localize.filter.GridFilter`);
3. **query time against index size** (1,000 to 90,000 frames);
4. **end to end**: frames pushed through :class:`edge.localize.pipeline.Localizer`
   (stream encoder, query, filter) one by one, CPU ms and frames per second, exact
   and fast, and *estimates* for one Raspberry Pi 4 / Pi 5 core by the ratio
   of peak FLOP rates (this core's measured sgemm rate against 14.4 and 38
   GFLOPS): ``ms_pi = ms_here * peak_here / peak_pi``;
5. **accuracy** on a small synthetic world (2 corridors x 4 passes,
   leave-one-journey-out, SF_GABOR): word agreement of the cells against
   exact HA, and the localization error (mean, median, AUC; single-frame and
   filtered) with exact flat HA + exhaustive search against cells + projected
   search, and each half alone; and the fast path with the query in the
   filter's window (:class:`edge.index.windowed.WindowedMatcher`) through the
   live Localizer;
6. **end to end while tracking**: the fast path with the windowed query for
   every method (and SF_GABOR's with every frame a full search, and windowed
   at half the frame rate), the cells model's real encoding work on the stock
   frames but queries drawn along a walk of the 90,000-frame index at the
   goal's 30 frames a second (:data:`TRACK_FPS`), so the filter locks on as
   it does on a real walk;
7. **the goals** (:func:`goal_table`): each method's fast path end to end in
   sgemm-GFLOP a frame (CPU ms x this core's sgemm GFLOPS / 1000, the rate
   the mean of its measurements at the start and the end of the run), while
   tracking and when lost, against SF_GABOR's budget (0.47 and 0.94: a Pi 4
   core at 30 and 15 frames per second) and within 2x of SF_GABOR's, and the
   windowed fast path's filtered error against the exact path's (at most
   1.10 x).

Vocabularies for the speed figures are random (speed does not depend on
the words); index rows are HA-4000 histograms of 2,275 words drawn at
places along six routes from smoothly drifting mixtures of sparse word
distributions (:func:`synthetic_index`; real SF_GABOR frames of the
synthetic world have 950-1,200 non-zeros a row).  Queries are fresh draws
at a random place, so their recall measures the projection on structured
rows.  Accuracy results are cached in
``work/accuracy`` (vocabularies take minutes to train the first time).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PI4_GFLOPS, PI5_GFLOPS = 14.4, 38.0  # one core's single-precision GFLOPS
METHODS = ("sf_gabor", "dsift", "st_gabor", "st_gauss", "hog3d", "lw_color")
K, INDEX_N = 4000, 90_000
DIMS, RERANK = 32, 100  # ProjectedMatcher
RERANKS = (100, 1000)  # compared in the table of query time against index size
SIZES = (1_000, 10_000, 30_000, 90_000)
ROUTES = 6

from edge.atomic import atomic_path, write_text  # noqa: E402
from edge.vocab.cells import FAST_CELLS as CELLS  # noqa: E402
from edge.vocab.cells import FAST_SPILL as SPILL  # noqa: E402
from edge.vocab.cells import FAST_STRIDE, fast_params  # noqa: E402


def _bench_graphs():
    spec = importlib.util.spec_from_file_location("bench_graphs", HERE / "bench_graphs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def timed(fn, reps: int = 9) -> tuple[float, float]:
    """``(cpu_ms, wall_ms)`` medians of ``reps`` calls after one warm-up."""
    fn()
    cpu, wall = [], []
    for _ in range(reps):
        c, w = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return 1e3 * float(np.median(cpu)), 1e3 * float(np.median(wall))


_SGEMM = """
import time, numpy as np
n = 1024
a = np.random.default_rng(0).random((n, n), dtype=np.float32); b = a.copy()
a @ b
cpu = []
for _ in range(9):
    t = time.process_time(); a @ b; cpu.append(time.process_time() - t)
print(2 * n ** 3 / np.median(cpu) / 1e9)
"""


def sgemm_gflops(unset_coretype: bool = False) -> float:
    """Single-thread float32 sgemm GFLOPS (CPU-time median) in a fresh process."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    if unset_coretype:
        env.pop("OPENBLAS_CORETYPE", None)
    out = subprocess.run([sys.executable, "-c", _SGEMM], env=env, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ synthetic index


def synthetic_index(n: int, k: int = K, seed: int = 0, topics: int = 48, places: int = 1000):
    """An :class:`edge.index.EncodingSet` of ``n`` HA histograms over ``ROUTES`` routes.

    Each route has ``places`` places 6 cm apart; a place's word distribution
    is a mixture of ``topics`` sparse word distributions whose weights drift
    smoothly along the route, and each of the route's passes draws 2,275
    words there (so the same place looks alike in every pass, as in real
    corridors, and neighbouring places partly alike).
    """
    from edge.index.store import EncodingSet

    rng = np.random.default_rng(seed)
    topic = rng.gamma(0.08, 1.0, size=(topics, k)) + 1e-9
    topic /= topic.sum(axis=1, keepdims=True)
    per_route = -(-n // ROUTES)
    indptr, words, values = [0], [], []
    for _ in range(ROUTES):
        walk = np.cumsum(rng.normal(size=(places, topics)), axis=0) / 6.0
        w = np.exp(walk - walk.max(axis=1, keepdims=True)) ** 2
        cdf = np.cumsum((w / w.sum(axis=1, keepdims=True)) @ topic, axis=1)  # (places, k)
        cdf /= cdf[:, -1:]
        for i in range(per_route):
            drawn = np.minimum(np.searchsorted(cdf[i % places], rng.random(2275)), k - 1)
            row = np.bincount(drawn, minlength=k)
            nz = np.flatnonzero(row)
            words.append(nz)
            values.append(row[nz])
            indptr.append(indptr[-1] + nz.size)
    route = (np.arange(ROUTES * per_route) // per_route)[:n]
    frame = (np.arange(ROUTES * per_route) % per_route % places)[:n]
    indptr = np.asarray(indptr[:n + 1], np.int64)
    return EncodingSet(
        model={"sha256": "b" * 64, "scoring": "chi2", "encoding": "ha", "method": "sf_gabor"},
        kind="sparse", dim=k, frame_ids=np.arange(n), frame_idx=frame,
        pass_ids=np.array([f"C{r + 1}_P{(i % per_route) // places + 1:02d}"
                           for i, r in zip(range(n), route, strict=True)], dtype=object),
        routes=np.array([f"C{r + 1}" for r in route], dtype=object),
        positions=frame * 0.06, indptr=indptr,
        words=np.concatenate(words)[:indptr[-1]].astype(np.uint32),
        values=np.concatenate(values)[:indptr[-1]].astype(np.float32))


def subset(db, rows: np.ndarray):
    """The sparse EncodingSet ``db`` restricted to ``rows`` (ascending)."""
    from edge.index.store import EncodingSet

    lo, hi = db.indptr[rows], db.indptr[rows + 1]
    take = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi, strict=True)])
    pick = {f: getattr(db, f)[rows] for f in ("frame_ids", "frame_idx", "pass_ids", "routes",
                                               "positions")}
    return EncodingSet(model=db.model, kind="sparse", dim=db.dim, **pick,
                       indptr=np.r_[0, np.cumsum(hi - lo)].astype(np.int64),
                       words=db.words[take], values=db.values[take])


def fresh_draw(row: np.ndarray, rng, m: int = 2275) -> np.ndarray:
    """A new histogram of ``m`` words drawn from ``row``'s word distribution (a new visit)."""
    return np.bincount(rng.choice(row.size, size=m, p=row / row.sum()),
                       minlength=row.size).astype(np.float32)


def dense_index(like, dim: int, seed: int = 0):
    """A dense EncodingSet (LW_COLOR's Euclidean rows) with the frames of ``like``."""
    from edge.index.store import EncodingSet

    rng = np.random.default_rng(seed)
    return EncodingSet(model={"sha256": "c" * 64, "scoring": "euclidean", "encoding": "none"},
                       kind="dense", dim=dim, frame_ids=like.frame_ids, frame_idx=like.frame_idx,
                       pass_ids=like.pass_ids, routes=like.routes, positions=like.positions,
                       dense=rng.random((len(like), dim), dtype=np.float32))


def query_flop(matcher, q) -> float:
    """FLOP of one query: 4 per touched posting (exact), 2 N d + 4 per re-ranked value (fast)."""
    from edge.index.fast import ProjectedMatcher

    if isinstance(matcher, ProjectedMatcher):
        top, _ = matcher.candidates(q)
        lens = matcher._indptr[top + 1] - matcher._indptr[top]
        return 2.0 * matcher.n * matcher.dims + 4.0 * lens.sum()
    if matcher.scoring == "chi2":
        w = np.flatnonzero(q > 0)
        return 4.0 * float((matcher._post_ptr[w + 1] - matcher._post_ptr[w]).sum())
    return 2.0 * matcher.n * matcher.dim


# ------------------------------------------------------------------ stages and end to end


def _models(method: str, work: Path, rng):
    """Exact and fast (cells) models of ``method`` saved in ``work``; ``(paths, words, cells)``."""
    from edge.descriptors import get_method
    from edge.graphs.build import build_model, save_model
    from edge.graphs.cells import build_cells_model
    from edge.vocab import Vocabulary
    from edge.vocab.cells import word_cells

    dim = get_method(method).DIM
    if method == "lw_color":
        path = work / f"{method}_none.onnx"
        save_model(build_model(method, "none"), path)
        return {"exact": path}, None, None
    words = np.abs(rng.standard_normal((K, dim))).astype(np.float32)
    vocab = Vocabulary(words, method, ["bench"], "bench")
    cells = word_cells(vocab, CELLS, seed=0, max_iter=5, spill=SPILL)  # spill from the words
    paths = {"exact": work / f"{method}_ha.onnx", "fast": work / f"{method}_cells.onnx"}
    save_model(build_model(method, "ha", vocab), paths["exact"])
    save_model(build_cells_model(method, "ha", cells, params=fast_params(method)), paths["fast"])
    return paths, words, cells


def method_stages(method: str, work: Path, frames, rng, bg) -> tuple[list[dict], dict]:
    """Stage rows of ``method`` and its model paths."""
    from edge.graphs.build import descriptor_graph
    from edge.graphs.cells import cells_model
    from edge.graphs.encoders import ha_model
    from edge.graphs.runtime import make_session

    def desc_row(stage: str, params: dict):
        desc = descriptor_graph(method, **params)
        window = desc.graph.input[0].type.tensor_type.shape.dim[0].dim_value
        s = make_session(desc.SerializeToString(), threads=1)
        feed = {"frames": frames[:window]}
        row = {"method": method, "stage": stage, "gflop": sum(bg.count_flops(desc).values()) / 1e9,
               **dict(zip(("cpu", "wall"), timed(lambda: s.run(None, feed), 5 if window > 1 else 9),
                          strict=True))}
        return row, s.run(None, feed)[0]

    row, d = desc_row("desc", {})
    rows = [row]
    paths, words, cells = _models(method, work, rng)
    if words is not None:
        n, dim = d.shape
        x = {"descriptors": d}
        flat = make_session(ha_model(words).SerializeToString(), threads=1)
        rows.append({"method": method, "stage": "ha flat",
                     "gflop": sum(bg.count_flops(ha_model(words), {"N": n}).values()) / 1e9,
                     **dict(zip(("cpu", "wall"), timed(lambda: flat.run(None, x), 5), strict=True))})
        row, d_fast = desc_row(f"desc, grid {FAST_STRIDE}", fast_params(method))
        fast = make_session(cells_model(cells).SerializeToString(), threads=1)
        xf = {"descriptors": d_fast}
        searched = cells.mean_words_searched(d_fast)
        rows += [row, {"method": method, "stage": f"ha cells, grid {FAST_STRIDE}",
                       "gflop": 2.0 * len(d_fast) * dim * (len(cells.centres) + searched) / 1e9,
                       **dict(zip(("cpu", "wall"), timed(lambda: fast.run(None, xf), 9),
                                  strict=True))}]
    return rows, paths


def end_to_end(path: Path, matcher, frames, n_frames: int = 15) -> tuple[float, float]:
    """Median CPU / wall ms of ``Localizer.push`` per frame (filter on), after the window fills."""
    from edge.graphs.runtime import load_encoder
    from edge.localize.pipeline import Localizer

    loc = Localizer(load_encoder(path, threads=1), matcher, use_filter=True)
    for i in range(loc.encoder.window + 4):
        loc.push(frames[i % len(frames)], i / 15.0)
    cpu, wall = [], []
    for i in range(n_frames):
        c, w = time.process_time(), time.perf_counter()
        out = loc.push(frames[i % len(frames)], (i + 30) / 15.0)
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
        assert out, "the localizer gave no estimate for a pushed frame"
    return 1e3 * float(np.median(cpu)), 1e3 * float(np.median(wall))


class _Replay:
    """An encoder that hands out prepared encodings in order, after running ``inner`` (if any).

    With ``inner`` (a real encoder), each frame costs the real encoding work
    and the query gets an encoding that belongs to the index: a wearer
    walking a route of it, which a benchmark's stock frames are not.
    """

    def __init__(self, codes, inner=None, dim: int = K) -> None:
        self.codes, self.inner = iter(codes), inner
        self.window = inner.window if inner is not None else 1
        self.temporal_pad = getattr(inner, "temporal_pad", "replicate")
        self.dim = inner.dim if inner is not None else dim
        self.path = getattr(inner, "path", None)
        # a ring model's stream computes one channel map a frame (edge.graphs.ring), so the
        # stream encoder must see the ring to do the work the device does
        self.ring = getattr(inner, "ring", None)

    def encode(self, frames):
        if self.inner is not None:
            self.inner.encode(frames)
        return next(self.codes)

    def channels(self, frames):
        return self.inner.channels(frames)

    def encode_ring(self, store, slots):
        self.inner.encode_ring(store, slots)
        return next(self.codes)


def walk_codes(db, rng, n: int, start: int = 100, speed: float = 1.3, fps: float = 15.0):
    """``(codes, truth_m)``: fresh draws at the places a walker passes on route C1 of ``db``."""
    places = int(np.max(db.frame_idx)) + 1
    step = speed / fps / float(db.positions[1] - db.positions[0])
    where = np.minimum(start + np.arange(n) * step, places - 1).astype(np.int64)
    passes = int(np.sum(db.routes == db.routes[0])) // places
    codes = [fresh_draw(db.row(int(p + places * rng.integers(0, passes))), rng) for p in where]
    return codes, where * float(db.positions[1] - db.positions[0])


def tracked_end_to_end(path: Path, matcher, frames, db, rng, n_warm: int = 45,
                       n_frames: int = 60, fps: float = 30.0) -> dict:
    """CPU / wall ms of ``Localizer.push`` per frame while tracking a walker on ``db``.

    The real encoder of ``path`` runs on the stock ``frames`` (its full cost)
    but the query gets fresh draws at the walker's places, so the filter
    locks on as it does on a real walk.  Median and mean CPU ms (the mean
    includes the periodic full searches), the share of full searches, and the
    filtered error over the timed frames.
    """
    from edge.graphs.runtime import load_encoder
    from edge.localize.pipeline import Localizer

    enc = load_encoder(path, threads=1)
    n = n_warm + n_frames + enc.window
    codes, truth = walk_codes(db, rng, n, fps=fps)
    loc = Localizer(_Replay(codes, enc), matcher, use_filter=True)
    est, cpu, wall = [], [], []
    for i in range(n):
        if i == n - n_frames:
            full0 = getattr(matcher, "full_searches", 0)
        c, w = time.process_time(), time.perf_counter()
        out = loc.push(frames[i % len(frames)], i / fps)
        if i >= n - n_frames:
            cpu.append(time.process_time() - c)
            wall.append(time.perf_counter() - w)
        est.extend(out)
    timed_est = est[-n_frames:]
    err = np.abs(np.array([e.position_m for e in timed_est]) - truth[[e.frame for e in timed_est]])
    fulls = getattr(matcher, "full_searches", None)
    return {"cpu_ms": 1e3 * float(np.median(cpu)), "cpu_mean_ms": 1e3 * float(np.mean(cpu)),
            "cpu_p95_ms": 1e3 * float(np.percentile(cpu, 95)),
            "wall_ms": 1e3 * float(np.median(wall)),
            "full_share": None if fulls is None else (fulls - full0) / n_frames,
            "median_err_m": float(np.median(err)),
            "converged": float(np.mean([bool(e.converged) for e in timed_est]))}


TRACK_ROUNDS = 3  # walks (seeds 5, 6, 7) per path: this machine's CPU time varies 10-20 % run to run
#: Frames a second of the tracking walks: the goal's camera rate (a full search comes every
#: half second of the stream, edge.index.windowed.WINDOW_DEFAULTS["full_every_s"]).
TRACK_FPS = 30.0


def tracked_rounds(path: Path, matcher, frames, db, rounds: int = TRACK_ROUNDS,
                   fps: float = TRACK_FPS) -> dict:
    """:func:`tracked_end_to_end` on ``rounds`` walks: the median of their medians, the mean of
    their means, the largest 95th percentile, the walks' own figures under ``"walks"``."""
    walks = [tracked_end_to_end(path, matcher, frames, db, np.random.default_rng(5 + i), fps=fps)
             for i in range(rounds)]
    shares = [w["full_share"] for w in walks if w["full_share"] is not None]
    return {"cpu_ms": float(np.median([w["cpu_ms"] for w in walks])),
            "cpu_mean_ms": float(np.mean([w["cpu_mean_ms"] for w in walks])),
            "cpu_p95_ms": float(max(w["cpu_p95_ms"] for w in walks)),
            "wall_ms": float(np.median([w["wall_ms"] for w in walks])),
            "full_share": float(np.mean(shares)) if shares else None,
            "median_err_m": float(np.median([w["median_err_m"] for w in walks])),
            "converged": float(np.mean([w["converged"] for w in walks])), "walks": walks}


def windowed_filtered(matcher, codes, times) -> tuple[np.ndarray, np.ndarray, float]:
    """``(filtered, single-frame positions, share of full searches)`` of a pass through
    :class:`edge.localize.pipeline.Localizer` with a windowed ``matcher``."""
    from edge.localize.pipeline import Localizer

    loc = Localizer(_Replay(list(codes), dim=matcher.dim), matcher, use_filter=True)
    thumb = np.zeros((117, 208, 3), np.uint8)
    f0 = matcher.full_searches
    out = [e for t in times for e in loc.push(thumb, float(t))]
    return (np.array([e.position_m for e in out]), np.array([e.match_position_m for e in out]),
            (matcher.full_searches - f0) / max(1, len(out)))


def _row(label, cpu, wall, gflop, peak) -> str:
    share = "-" if gflop is None or cpu <= 0 else f"{100 * gflop / (cpu / 1e3) / peak:5.1f}%"
    g = "-" if gflop is None else f"{gflop:.4f}"
    return f"{label:<30} {cpu:>9.2f} {wall:>9.2f} {g:>8} {share:>7}"


def run(work: Path) -> None:
    """Measure and print everything (module docstring), BLAS limited to one thread."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        _run(Path(work))


def _run(work: Path) -> None:
    """The four tables (stages, query time against index size, end to end, end to end while
    tracking) and the accuracy on the small world; every figure into ``bench_realtime.json``."""
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    bg = _bench_graphs()
    rng = np.random.default_rng(0)
    peak = _print_core()
    frames = bg._frames(21)
    thumbs = list(frames)
    t0 = time.process_time()
    db = synthetic_index(INDEX_N)
    print(f"synthetic index: {len(db)} frames, {db.words.size / len(db):.0f} non-zeros per row "
          f"({time.process_time() - t0:.1f} s to make)", flush=True)
    m = _matchers(db, work)
    e2e, tracked = _stage_table(work, db, m, frames, thumbs, rng, bg, peak)
    _size_table(db, m, rng)
    results = _end_to_end_table(e2e, peak)
    results += _tracking_table(tracked, peak)
    acc = accuracy(work / "accuracy")
    rates = (peak, _print_core("at the end"))
    goals = goal_table(results, acc, rates)
    write_text(work / "bench_realtime.json", json.dumps(
        {"sgemm_gflops": peak, "sgemm_gflops_end": rates[1], "end_to_end": results,
         "accuracy": acc, "goals": goals}, indent=2))


#: The fast path's budget a frame, sgemm-GFLOP (CPU ms x this core's sgemm GFLOPS / 1000): a
#: Pi 4 core (about 14.4 GFLOPS) at 30 frames per second while tracking, 15 when lost.
GOAL_TRACKING, GOAL_LOST, GOAL_METHOD_RATIO, GOAL_ERROR_RATIO = 0.47, 0.94, 2.0, 1.10


def goal_table(results: list[dict], acc: dict, rates: tuple[float, float]) -> dict:
    """Print each method's fast path end to end in sgemm-GFLOP a frame against the goals.

    ``rates``: this core's sgemm GFLOPS at the start and at the end of the run;
    their mean converts CPU ms to sgemm-GFLOP (``ms x GFLOPS / 1000``).  Tracking:
    the windowed query's mean over the walks (full searches included); lost: the
    stock frames, every frame a full search (median).  Returns the rows printed.
    """
    rate = float(np.mean(rates))
    rows = {}
    for r in results:
        key = ("tracking" if r["path"] == "fast + windowed query (tracking)"
               else "lost" if r["path"] == "fast" else None)
        if key is not None:
            ms = r["cpu_mean_ms"] if key == "tracking" else r["cpu_ms"]
            rows.setdefault(r["method"], {})[key] = ms
    print(f"\nthe fast path end to end, {INDEX_N} frames, in sgemm-GFLOP a frame (CPU ms x "
          f"{rate:.1f} GFLOPS / 1000; sgemm {rates[0]:.1f} at the start of the run, "
          f"{rates[1]:.1f} at the end)")
    print(f"goals: SF_GABOR <= {GOAL_TRACKING} tracking, <= {GOAL_LOST} lost; every method "
          f"within {GOAL_METHOD_RATIO:g}x of SF_GABOR; Pi columns are estimates, "
          f"{PI4_GFLOPS:g} / {PI5_GFLOPS:g} GFLOPS a core")
    head = (f"{'method':<10} {'tracking ms':>11} {'sgemm-GF':>9} {'x SF':>5} {'Pi 4 fps*':>9} "
            f"{'Pi 5 fps*':>9} {'lost ms':>8} {'sgemm-GF':>9} {'x SF':>5} {'Pi 4 fps*':>9} "
            f"{'Pi 5 fps*':>9}")
    print(head)
    print("-" * len(head))
    sf = rows.get("sf_gabor", {})
    out = {"sgemm_gflops_used": rate, "methods": {}}
    for method, r in rows.items():
        line = f"{method:<10}"
        out["methods"][method] = {}
        for key in ("tracking", "lost"):
            ms = r.get(key)
            if ms is None:
                line += f" {'-':>11} {'-':>9} {'-':>5} {'-':>9} {'-':>9}"
                continue
            g = ms * rate / 1e3
            ratio = ms / sf[key] if key in sf else float("nan")
            line += (f" {ms:>{11 if key == 'tracking' else 8}.2f} {g:>9.3f} {ratio:>5.2f} "
                     f"{PI4_GFLOPS / g:>9.1f} {PI5_GFLOPS / g:>9.1f}")
            out["methods"][method][key] = {"cpu_ms": ms, "sgemm_gflop": g, "over_sf_gabor": ratio,
                                           "pi4_fps_estimate": PI4_GFLOPS / g,
                                           "pi5_fps_estimate": PI5_GFLOPS / g}
        print(line)
    checks = []
    if "tracking" in sf:
        checks.append(("SF_GABOR tracking", sf["tracking"] * rate / 1e3, GOAL_TRACKING))
    if "lost" in sf:
        checks.append(("SF_GABOR lost", sf["lost"] * rate / 1e3, GOAL_LOST))
    worst = max((v[k] / sf[k] for m, v in rows.items() if m != "sf_gabor" for k in v if k in sf),
                default=None)
    if worst is not None:
        checks.append(("slowest method / SF_GABOR", worst, GOAL_METHOD_RATIO))
    rows_acc = acc.get("rows", {})
    if "exact" in rows_acc and "fast + windowed" in rows_acc:
        checks.append(("filtered error, fast + windowed / exact",
                       rows_acc["fast + windowed"]["filtered_mean_cm"]
                       / rows_acc["exact"]["filtered_mean_cm"], GOAL_ERROR_RATIO))
    for name, value, goal in checks:
        print(f"  {name:<42} {value:7.3f}  goal <= {goal:<5g} {'met' if value <= goal else 'NOT met'}")
        out[name] = {"value": value, "goal": goal, "met": bool(value <= goal)}
    return out


def _print_core(when: str = "") -> float:
    """Print and return this core's sgemm rate (GFLOPS), with the machine's load."""
    peak = sgemm_gflops()
    line = f"core{' ' + when if when else ''}: sgemm {peak:.1f} GFLOPS (float32 1024^3, 1 thread, CPU time)"
    if os.environ.get("OPENBLAS_CORETYPE"):
        line += (f"; with OPENBLAS_CORETYPE={os.environ['OPENBLAS_CORETYPE']} unset: "
                 f"{sgemm_gflops(unset_coretype=True):.1f} GFLOPS")
    print(line)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
          "(CPU-time figures are this process's own work; wall figures include waiting)", flush=True)
    return peak


def _matchers(db, work: Path) -> dict:
    """The exact, projected and windowed matchers over ``db`` and what building them cost
    (CPU s): keys ``exact``, ``fast``, ``windowed``, ``build_exact``, ``build_fast``, ``load_fast``."""
    from edge.index import Matcher
    from edge.index.fast import ProjectedMatcher
    from edge.index.windowed import WindowedMatcher

    t0 = time.process_time()
    exact_m = Matcher(db)
    build_exact = time.process_time() - t0
    t0 = time.process_time()
    cache = work / "projection.npz"
    cache.unlink(missing_ok=True)
    fast_m = ProjectedMatcher(db, dims=DIMS, rerank=RERANK, cache=cache)
    build_fast = time.process_time() - t0
    t0 = time.process_time()
    reload = ProjectedMatcher(db, dims=DIMS, rerank=RERANK, cache=cache)
    load_fast = time.process_time() - t0
    assert reload.cache_status == "loaded", reload.cache_status
    return {"exact": exact_m, "fast": fast_m, "windowed": WindowedMatcher.from_matcher(fast_m),
            "build_exact": build_exact, "build_fast": build_fast, "load_fast": load_fast}


def _stage_table(work: Path, db, m: dict, frames, thumbs, rng, bg, peak: float):
    """Print the per-stage table of every method; return the end-to-end runs to print
    (``[(method, path, (cpu ms, wall ms), GFLOP)]``) and the tracking runs (by name)."""
    from edge.index import Matcher
    from edge.localize.filter import GridFilter

    exact_m, fast_m, win_m = m["exact"], m["fast"], m["windowed"]
    tracked = {}
    qs = [fresh_draw(db.row(int(i)), rng) for i in rng.integers(0, len(db), 9)]
    it = iter(qs * 10)
    q_exact = timed(lambda: exact_m.query(next(it)), 5)
    q_fast = timed(lambda: fast_m.query(next(it)), 9)
    g_exact = float(np.mean([query_flop(exact_m, q) for q in qs[:3]])) / 1e9
    g_fast = float(np.mean([query_flop(fast_m, q) for q in qs[:3]])) / 1e9
    filt = GridFilter(db.routes, db.positions)
    sc = fast_m.scores(qs[0])
    f_ms = timed(lambda: filt.update(sc, dt=1 / 15), 9)

    head = f"{'method / stage':<30} {'cpu ms':>9} {'wall ms':>9} {'GFLOP':>8} {'peak':>7}"
    print("\nstages, one thread (peak = share of this core's sgemm rate)")
    print(head)
    print("-" * len(head))
    lw = dense_index(db, 144)
    lw_m = Matcher(lw)
    q_lw = timed(lambda: lw_m.query(lw.dense[7]), 9)
    e2e = []
    for method in METHODS:
        if importlib.util.find_spec(f"edge.graphs.desc_{method}") is None:
            print(f"{method}: skipped (no edge/graphs/desc_{method}.py)")
            continue
        try:
            rows, paths = method_stages(method, work, frames, rng, bg)
        except Exception as exc:  # one broken method does not stop the table
            print(f"{method}: failed: {type(exc).__name__}: {exc}", flush=True)
            continue
        for r in rows:
            print(_row(f"{method} {r['stage']}", r["cpu"], r["wall"], r["gflop"], peak))
        desc_g = rows[0]["gflop"]
        if method == "lw_color":
            print(_row(f"{method} query exact", *q_lw, 2 * INDEX_N * 144 / 1e9, peak))
            e = end_to_end(paths["exact"], lw_m, thumbs)
            e2e.append((method, "exact", e, desc_g + 2 * INDEX_N * 144 / 1e9))
        else:
            print(_row(f"{method} query exact", *q_exact, g_exact, peak))
            print(_row(f"{method} query fast", *q_fast, g_fast, peak))
            e2e.append((method, "exact", end_to_end(paths["exact"], exact_m, thumbs, 7),
                        desc_g + rows[1]["gflop"] + g_exact))
            e2e.append((method, "fast", end_to_end(paths["fast"], fast_m, thumbs),
                        rows[2]["gflop"] + rows[3]["gflop"] + g_fast))
            # SF_GABOR also every frame in full, and at half the camera rate
            paths_tracked = ((("fast, every frame in full", fast_m, TRACK_FPS),
                              (f"fast + windowed, {TRACK_FPS / 2:g} fps", win_m, TRACK_FPS / 2))
                             if method == "sf_gabor" else ())
            for name, matcher, fps in (*paths_tracked, ("fast + windowed query", win_m, TRACK_FPS)):
                tracked[(method, name)] = tracked_rounds(paths["fast"], matcher, thumbs, db,
                                                         fps=fps)
        print(_row(f"{method} filter", *f_ms, None, peak), flush=True)
    print(f"(index of {INDEX_N} frames: exact inverted file built in {m['build_exact']:.1f} s "
          f"CPU, projection ({fast_m.dims} dims, re-rank {fast_m.rerank}) in "
          f"{m['build_fast']:.1f} s CPU, {m['load_fast']:.1f} s CPU from its cache file)")
    return e2e, tracked


def _size_table(db, m: dict, rng) -> None:
    """Print query time, recall and score ratio against the index's size."""
    from edge.index import Matcher
    from edge.index.fast import ProjectedMatcher

    print("\nquery time against index size (CPU ms per query, median; chi2 HA-4000)")
    print(f"{'frames':>8} {'exact ms':>9} " + " ".join(
        f"{'R=' + str(r) + ' ms':>10} {'recall':>6} {'score ratio (min)':>18}" for r in RERANKS))
    for n in SIZES:
        sub = subset(db, np.linspace(0, INDEX_N - 1, n).astype(np.int64)) if n != INDEX_N else db
        em = m["exact"] if n == INDEX_N else Matcher(sub)
        fm = m["fast"] if n == INDEX_N else ProjectedMatcher(sub, dims=DIMS, rerank=RERANK)
        qq = [fresh_draw(sub.row(int(i)), rng) for i in rng.integers(0, n, 15)]
        exact_scores = [em.scores(q) for q in qq]
        it2 = iter(qq * 10)
        line = f"{n:>8} {timed(lambda em=em, it2=it2: em.query(next(it2)), 5)[0]:>9.2f}"
        for r in RERANKS:
            fm.rerank = min(r, n)
            tf = timed(lambda fm=fm, it2=it2: fm.query(next(it2)), 9)[0]
            ratio = [float(s[fm.query(q).matches[0].row] / s.max())
                     for q, s in zip(qq, exact_scores, strict=True)]
            rec = fm.recall_at(np.array(qq), em)
            line += f" {tf:>10.2f} {rec:>6.2f} {np.median(ratio):>10.4f} ({min(ratio):.3f})"
        fm.rerank = min(RERANK, n)
        print(line, flush=True)
    print("(R: rows re-ranked exactly; recall: the exact best row is among them; score ratio: "
          "exact chi2 of the fast answer over the exact best's, median and min over 15 queries)")


def _end_to_end_table(e2e: list, peak: float) -> list[dict]:
    """Print the end-to-end table (with the Pi estimates by FLOP rate); return its rows."""
    print("\nend to end (Localizer.push: stream encoder + query over "
          f"{INDEX_N} frames + filter), one thread")
    print(f"{'method':<10} {'path':<6} {'cpu ms':>8} {'wall ms':>8} {'fps':>7} {'GFLOP':>7} "
          f"{'Pi 4 fps*':>10} {'Pi 5 fps*':>10}")
    results = []
    for method, path, (cpu, wall), gflop in e2e:
        pi4, pi5 = (1e3 / (cpu * peak / p) for p in (PI4_GFLOPS, PI5_GFLOPS))
        print(f"{method:<10} {path:<6} {cpu:>8.2f} {wall:>8.2f} {1e3 / cpu:>7.1f} {gflop:>7.3f} "
              f"{pi4:>10.1f} {pi5:>10.1f}")
        results.append({"method": method, "path": path, "cpu_ms": cpu, "wall_ms": wall,
                        "gflop": gflop, "pi4_fps_estimate": pi4, "pi5_fps_estimate": pi5})
    print(f"(* estimates by FLOP rate, not measured: ms x {peak:.0f} / {PI4_GFLOPS:g} GFLOPS "
          f"(Pi 4 core) or / {PI5_GFLOPS:g} (Pi 5 core))", flush=True)
    return results


def _tracking_table(tracked: dict, peak: float) -> list[dict]:
    """Print the end-to-end table while tracking (nothing without tracking runs); its rows."""
    if not tracked:
        return []
    print("\nend to end while tracking (each method's cells model does its real encoding work; "
          f"the query gets fresh draws along a 1.3 m/s walk on route C1 of the {INDEX_N} frames, "
          f"{TRACK_FPS:g} frames a second unless the path says otherwise)")
    print(f"{'method':<10} {'path':<26} {'cpu ms':>8} {'mean ms':>8} {'p95 ms':>8} {'wall ms':>8} {'fps':>7} "
          f"{'full share':>10} {'converged':>9} {'median err m':>12} {'Pi 4 fps*':>10} "
          f"{'Pi 5 fps*':>10}")
    results = []
    for (method, name), r in tracked.items():
        pi4, pi5 = (1e3 / (r["cpu_ms"] * peak / p) for p in (PI4_GFLOPS, PI5_GFLOPS))
        share = "-" if r["full_share"] is None else f"{r['full_share']:.2f}"
        print(f"{method:<10} {name:<26} {r['cpu_ms']:>8.2f} {r['cpu_mean_ms']:>8.2f} {r['cpu_p95_ms']:>8.2f} "
              f"{r['wall_ms']:>8.2f} "
              f"{1e3 / r['cpu_ms']:>7.1f} {share:>10} {r['converged']:>9.2f} "
              f"{r['median_err_m']:>12.3f} {pi4:>10.1f} {pi5:>10.1f}")
        results.append({"method": method, "path": name + " (tracking)", **r,
                        "pi4_fps_estimate": pi4, "pi5_fps_estimate": pi5})
    print(f"(CPU ms of Localizer.push over 60 frames after 45 to lock on, {TRACK_ROUNDS} "
          "walks: median of their medians, mean of their means, largest 95th percentile; the "
          "mean and the percentile include the full searches; full share: frames searched "
          "in full)", flush=True)
    return results


# ------------------------------------------------------------------ accuracy on a synthetic world

ACC_ROUTES, ACC_PASSES, ACC_SAMPLES = 2, 4, 100  # descriptors per frame sampled for training


def _world_descriptors(work: Path, stride: int | None = None) -> dict:
    """SF_GABOR descriptors (float16) and ground truth of every frame of the small world,
    on the method's own grid or (``stride``) on a grid of that spacing."""
    from edge.graphs.build import descriptor_graph
    from edge.graphs.runtime import make_session
    from edge.passes import find_passes, open_pass
    from edge.synth import generate

    world = work / "world"
    if not (world / "site.json").is_file():
        generate(world, corridors=ACC_ROUTES, passes=ACC_PASSES, seed=0, scale="mini")
    session = None
    out = {}
    for path in find_passes(world / "passes"):
        with open_pass(path) as p:
            pid = str(p.meta["pass_id"])
            f = work / ("desc" if stride is None else f"desc_grid{stride}") / f"{pid}.npz"
            if not f.is_file():
                params = {} if stride is None else {"stride": stride}
                session = session or make_session(
                    descriptor_graph("sf_gabor", **params).SerializeToString())
                d = np.stack([session.run(None, {"frames": t[None]})[0] for t in p.thumbnails()])
                with atomic_path(f) as tmp:
                    np.savez(tmp, desc=d.astype(np.float16), pos=p.positions(), t=p.times(),
                             route=str(p.meta["route"]))
        with np.load(f) as z:
            out[pid] = {k: z[k] for k in z.files}
    return out


def _fold_vocab(work: Path, data: dict, query: str, train: list[str]):
    """Flat HA-4000 words of a fold (cached; fitted by edge.vocab.fit, the k-means of
    ``edge vocab train`` and the evaluation), its cells (spilled on the same training
    samples) and the cells without spill."""
    from edge.vocab import Vocabulary
    from edge.vocab.cells import word_cells
    from edge.vocab.fit import fit_vocabulary, join_samples

    f = work / "vocab" / f"{query}.npz"
    samples = {}
    for t in train:  # ACC_SAMPLES descriptors of every frame, seeded per pass
        rng = np.random.default_rng([0, *t.encode()])
        d = data[t]["desc"].reshape(-1, 136)
        samples[t] = d[rng.integers(0, len(d), data[t]["desc"].shape[0] * ACC_SAMPLES)]
    if f.is_file():
        vocab = Vocabulary.load(f)
    else:
        vocab = fit_vocabulary(samples, "sf_gabor", K, 0, data[query]["route"].item(), max_iter=20)
        vocab.save(f)
    smp = join_samples(samples)[0]
    return (vocab, word_cells(vocab, CELLS, seed=0, spill=SPILL, descriptors=smp),
            word_cells(vocab, CELLS, seed=0, spill=0.0))


def accuracy(work: Path) -> dict:
    """Leave-one-journey-out errors of exact and fast paths on the small world; prints a table."""
    from edge.encodings import ha_encode
    from edge.evaluate.protocol import leave_one_journey_out, summarise
    from edge.evaluate.tracking import filtered_estimates
    from edge.index import Matcher
    from edge.index.fast import ProjectedMatcher
    from edge.index.store import EncodingSet
    from edge.index.windowed import WindowedMatcher

    work = Path(work)
    t0 = time.perf_counter()
    data = _world_descriptors(work)
    sparse = _world_descriptors(work, FAST_STRIDE)  # the fast model's grid
    by_route: dict[str, list[str]] = {}
    for pid, d in sorted(data.items()):
        by_route.setdefault(d["route"].item(), []).append(pid)
    splits = leave_one_journey_out(by_route)  # the evaluation's splits
    variants = ("exact", "cells, no spill", "cells+exact search", "flat+fast search", "fast",
                "fast + windowed")
    full_share = []
    errs = {v: [] for v in variants}
    ferrs = {v: [] for v in variants}
    agree, agree_plain = [], []
    for route, q, train in splits:
        ids = by_route[route]
        vocab, cells, plain = _fold_vocab(work, data, q, train)
        qd = sparse[q]["desc"].astype(np.float32)
        agree.append(cells.agreement(qd[::4].reshape(-1, 136)))
        agree_plain.append(plain.agreement(qd[::4].reshape(-1, 136)))
        # exact HA on the method's own grid; the cells (the fast model) on the fast grid
        enc = {"flat": (data, lambda d, w=vocab.words: ha_encode(d, w)),
               "cells": (sparse, cells.encode), "plain": (sparse, plain.encode)}
        codes = {name: {p: np.stack([fn(f.astype(np.float32)) for f in src[p]["desc"]])
                        for p in ids} for name, (src, fn) in enc.items()}
        pos = np.concatenate([data[t]["pos"] for t in train])
        for variant in variants[:-1]:
            code = ("flat" if variant in ("exact", "flat+fast search")
                    else "plain" if variant == "cells, no spill" else "cells")
            rows = np.concatenate([codes[code][t] for t in train])
            nz = [np.flatnonzero(r) for r in rows]
            db = EncodingSet(
                model={"sha256": "d" * 64, "scoring": "chi2", "encoding": "ha"}, kind="sparse",
                dim=K, frame_ids=np.arange(len(rows)), frame_idx=np.arange(len(rows)),
                pass_ids=np.zeros(len(rows), object), routes=np.full(len(rows), "r", object),
                positions=pos, indptr=np.r_[0, np.cumsum([x.size for x in nz])].astype(np.int64),
                words=np.concatenate(nz).astype(np.uint32),
                values=np.concatenate([r[x] for r, x in zip(rows, nz, strict=True)]))
            exhaustive = variant in ("exact", "cells, no spill", "cells+exact search")
            m = Matcher(db) if exhaustive else ProjectedMatcher(db, dims=DIMS, rerank=RERANK)
            scores = np.stack([m.scores(e) for e in codes[code][q]])
            errs[variant].append(np.abs(data[q]["pos"] - pos[np.argmax(scores, axis=1)]) * 100)
            est = filtered_estimates(scores, pos, data[q]["t"])
            ferrs[variant].append(np.abs(data[q]["pos"] - est) * 100)
            if variant == "fast":  # the same projection, queried in the filter's window
                west, wmatch, share = windowed_filtered(WindowedMatcher.from_matcher(m),
                                                        codes[code][q], data[q]["t"])
                errs["fast + windowed"].append(np.abs(data[q]["pos"] - wmatch) * 100)
                ferrs["fast + windowed"].append(np.abs(data[q]["pos"] - west) * 100)
                full_share.append(share)
    print(f"\naccuracy: synthetic world {ACC_ROUTES} corridors x {ACC_PASSES} passes (mini), "
          f"SF_GABOR, HA-{K} k-means (20 iterations, {ACC_SAMPLES} descriptors x every frame "
          f"of each training pass), leave-one-journey-out, chi2; {CELLS} cells, spill {SPILL:g} "
          f"(chosen on the training samples), on a grid of {FAST_STRIDE} px (exact HA: 3 px); "
          f"projection {DIMS} dims, re-rank {RERANK}")
    print(f"word agreement of the cells with exact HA: {np.mean(agree):.3f} "
          f"(folds {min(agree):.3f}-{max(agree):.3f}); without spill {np.mean(agree_plain):.3f}")
    print(f"{'path':<20} {'queries':>7} {'mean cm':>8} {'median':>7} {'AUC min-max':>13} "
          f"{'filtered mean':>14} {'median':>7}")
    out = {"word_agreement": float(np.mean(agree)),
           "word_agreement_no_spill": float(np.mean(agree_plain)), "rows": {}}
    for v in variants:
        e, fe = np.concatenate(errs[v]), np.concatenate(ferrs[v])
        s, fs = summarise(e, runs=200), summarise(fe, runs=200)
        print(f"{v:<20} {s.n:>7} {s.mean_cm:>8.1f} {s.median_cm:>7.1f} "
              f"{s.auc_min:>6.2f}-{s.auc_max:<6.2f} {fs.mean_cm:>14.1f} {fs.median_cm:>7.1f}")
        out["rows"][v] = {"mean_cm": s.mean_cm, "median_cm": s.median_cm, "auc_min": s.auc_min,
                          "auc_max": s.auc_max, "filtered_mean_cm": fs.mean_cm,
                          "filtered_median_cm": fs.median_cm, "n": s.n}
    wf = out["rows"]["fast + windowed"]["filtered_mean_cm"] / out["rows"]["fast"]["filtered_mean_cm"]
    print(f"fast + windowed: filtered mean error {wf:.3f} x the projected query's; "
          f"{np.mean(full_share):.2f} of its frames searched in full "
          f"(folds {min(full_share):.2f}-{max(full_share):.2f})")
    out["windowed_over_fast_filtered"] = wf
    out["windowed_full_share"] = float(np.mean(full_share))
    ratio = out["rows"]["fast"]["mean_cm"] / out["rows"]["exact"]["mean_cm"]
    fratio = out["rows"]["fast"]["filtered_mean_cm"] / out["rows"]["exact"]["filtered_mean_cm"]
    wratio = (out["rows"]["fast + windowed"]["filtered_mean_cm"]
              / out["rows"]["exact"]["filtered_mean_cm"])
    print(f"fast / exact mean error: {ratio:.3f} single-frame, {fratio:.3f} filtered, "
          f"{wratio:.3f} filtered with the windowed query ({time.perf_counter() - t0:.0f} s)")
    out["fast_over_exact"] = ratio
    out["fast_over_exact_filtered"] = fratio
    out["windowed_over_exact_filtered"] = wratio
    return out

if __name__ == "__main__":
    run(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("work/bench/bench_realtime"))
