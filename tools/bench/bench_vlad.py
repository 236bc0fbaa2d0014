"""VLAD-256 at 100,000 frames: the compact Hellinger query against the exhaustive one.

``run(work)`` prints, from one run on this machine with the core's sgemm
rate measured in it (:func:`bench_realtime.sgemm_gflops`, at the start and
at the end; the figures use their mean) and the load average:

1. **accuracy** on the small synthetic world of ``bench_realtime``
   (:func:`bench_realtime.accuracy`'s world, descriptors and folds: 2
   corridors x 4 passes, SF_GABOR, leave-one-journey-out, the database the
   route's 3 other passes): a VLAD-256 vocabulary per fold (k-means of the
   training passes' descriptors, sampled as the HA vocabularies are),
   the paper's single-frame error (best match, cm; AUC from
   :func:`edge.evaluate.protocol.summarise`) and the filtered error
   (:func:`edge.evaluate.tracking.filtered_estimates`) of the exact
   Hellinger query (:class:`edge.index.Matcher`) against
   :class:`edge.index.vlad_compact.CompactVladMatcher` (and its windowed
   form through the live :class:`~edge.localize.pipeline.Localizer`);
2. **100,000 frames** of synthetic VLAD-256 rows (:func:`vlad_blocks`:
   places along six routes whose VLAD drifts smoothly, every pass a new
   visit) written to a rows file (13.9 GB of float32, deleted after the
   run) and served from it (:class:`edge.index.vlad_compact.DenseRowFile`):
   the first start (fit and projection of every row) and a start with the
   cache warm, each in a fresh process (``VmHWM``/``VmRSS`` from
   ``/proc/self/status`` after its queries), the compact arrays' bytes,
   CPU ms per query (``time.process_time``, BLAS on one thread,
   ``threadpoolctl``) for a full search and for a filter window of 870
   rows, sgemm-GFLOP per query (CPU ms x GFLOPS / 1000); recall of the
   exact best row among the ``R`` re-ranked (and at fewer compact dims,
   the leading columns of the same projection) against exact scores
   streamed from the file; the exact query's memory (every normalised row,
   ``N x E x 4`` bytes: not attempted) and its CPU ms measured at 10,000
   rows in memory, times 10 (an estimate).

Figures go to ``work/bench_vlad.json``.  ``EDGE_BENCH_VLAD_FRAMES`` sets the
number of frames of part 2 (default 100,000).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
WORDS, D = 256, 136
E = WORDS * D
DIMS, RERANK = 256, 100  # CompactVladMatcher's defaults
FRAMES = int(os.environ.get("EDGE_BENCH_VLAD_FRAMES", "100000"))
ROUTES, PLACES, TOPICS = 6, 1000, 48
NOISE = 1.2  # a visit's noise against the place's VLAD (RMS ratio)
QUERIES = 24
WINDOW = 870  # rows of a tracking filter's window (docs/REALTIME.md)
ACC_PATHS = ((DIMS, RERANK), (32, 10))  # (dims, re-rank) on the small world
GENERATOR = "edge-bench-vlad-rows/1"


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _status() -> dict:
    """``VmHWM`` and ``VmRSS`` of this process, MB."""
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(("VmHWM:", "VmRSS:")):
            out[line.split(":")[0]] = int(line.split()[1]) / 1024.0
    return out


# ------------------------------------------------------------------ synthetic rows


class _World:
    """The places of :func:`vlad_blocks`: per route a smooth walk over ``TOPICS`` topics;
    a topic is a VLAD-like vector (per word a block of ``D`` values whose energy is
    gamma-distributed: a few words carry most of it, as in real VLAD)."""

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        energy = np.repeat(rng.gamma(0.4, 1.0, size=(TOPICS, WORDS)), D, axis=1)
        self.topics = (rng.standard_normal((TOPICS, E)) * energy).astype(np.float32)
        self.weights = []
        for _ in range(ROUTES):
            walk = np.cumsum(rng.normal(size=(PLACES, TOPICS)), axis=0) / 6.0
            w = np.exp(walk - walk.max(axis=1, keepdims=True)) ** 2
            self.weights.append((w / w.sum(axis=1, keepdims=True)).astype(np.float32))
        self.scale = float(np.sqrt(np.mean(np.square(self.place(0, np.arange(64))))))

    def place(self, route: int, places: np.ndarray) -> np.ndarray:
        """``(len(places), E) float32`` the VLAD of those places of ``route``."""
        return self.weights[route][places] @ self.topics

    def visit(self, route: int, places: np.ndarray, rng) -> np.ndarray:
        """Fresh visits of ``places``: the place's VLAD, noise, global L2 normalisation."""
        x = self.place(route, places)
        noise = np.frombuffer(rng.bytes(x.size), np.int8).reshape(x.shape)
        x += noise * np.float32(NOISE * self.scale / 73.9)  # int8 uniform noise has RMS 73.9
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        return x


def layout(n: int) -> dict:
    """Route, place and pass of each of ``n`` rows (routes of equal size, passes of
    ``PLACES`` frames 6 cm apart), as :func:`bench_realtime.synthetic_index` lays them out."""
    per = -(-n // ROUTES)
    i = np.arange(n)
    route, j = i // per, i % per
    place = j % PLACES
    return {"route": route, "place": place,
            "pass": np.array([f"C{r + 1}_P{k // PLACES + 1:02d}" for r, k in zip(route, j,
                                                                                  strict=True)],
                             dtype=object)}


def vlad_blocks(n: int, seed: int = 0, block: int = 512):
    """``(b, E) float32`` blocks of ``n`` synthetic VLAD-256 rows (module docstring)."""
    world, lay = _World(seed), layout(n)
    rng = np.random.default_rng([seed, 1])
    for r0 in range(0, n, block):
        r1 = min(n, r0 + block)
        out = np.empty((r1 - r0, E), np.float32)
        rr = lay["route"][r0:r1]
        for route in np.unique(rr):
            sel = np.flatnonzero(rr == route)
            out[sel] = world.visit(int(route), lay["place"][r0:r1][sel], rng)
        yield out


def encoding_set(n: int, mapped, rows):
    """The :class:`EncodingSet` of the synthetic rows mapped from their file."""
    from edge.index.store import EncodingSet

    lay = layout(n)
    return EncodingSet(
        model={"sha256": "a" * 64, "scoring": "hellinger", "encoding": "vlad",
               "method": "sf_gabor"},
        kind="dense", dim=E, frame_ids=np.arange(n), frame_idx=lay["place"],
        pass_ids=lay["pass"], routes=np.array([f"C{r + 1}" for r in lay["route"]], dtype=object),
        positions=lay["place"] * 0.06, dense=mapped, sidecar=rows)


def content_key(n: int, seed: int = 0) -> str:
    return hashlib.sha256(repr((GENERATOR, n, seed, NOISE, TOPICS, PLACES)).encode()).hexdigest()


def query_codes(n: int, q: int = QUERIES, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """``(queries (q, E), rows (q,))``: fresh visits of the places of ``q`` random rows."""
    world, lay = _World(0), layout(n)
    rng = np.random.default_rng(seed)
    at = rng.choice(n, size=q, replace=False)
    codes = np.concatenate([world.visit(int(lay["route"][i]), lay["place"][[i]], rng)
                            for i in at])
    return codes, at


# ------------------------------------------------------------------ fresh processes


def _child(mode: str, rows_path: str, cache: str, n: int) -> dict:
    """In a fresh process: open the compact matcher over the rows file (``mode`` ``fit``: the
    first start, the cache absent; ``open``: the cache warm, then timed queries)."""
    from threadpoolctl import threadpool_limits

    from edge.index.vlad_compact import (
        CompactVladMatcher,
        WindowedCompactVladMatcher,
        open_dense_rows,
    )

    with threadpool_limits(limits=1):
        c0, w0 = time.process_time(), time.perf_counter()
        mapped, rows = open_dense_rows(rows_path, content_key(n))
        m = CompactVladMatcher(encoding_set(n, mapped, rows), dims=DIMS, rerank=RERANK,
                               cache=cache)
        out = {"status": m.cache_status, "open_cpu_s": time.process_time() - c0,
               "open_wall_s": time.perf_counter() - w0, "nbytes": m.nbytes,
               "z_bytes": int(m._z.nbytes), "projection_bytes": int(m.projection.nbytes),
               "dims": m.dims, "after_open": _status()}
        if mode == "open":
            codes, at = query_codes(n)
            full, wall = [], []
            for q in codes:
                c, w = time.process_time(), time.perf_counter()
                m.query(q)
                full.append(time.process_time() - c)
                wall.append(time.perf_counter() - w)
            win = WindowedCompactVladMatcher.from_matcher(m)
            lay = layout(n)
            windowed = []
            for q, i in zip(codes, at, strict=True):
                win.query(q)  # the full search a window follows
                near = np.flatnonzero(lay["route"] == lay["route"][i])
                near = near[np.argsort(np.abs(lay["place"][near] - lay["place"][i]),
                                       kind="stable")[:WINDOW]]
                c = time.process_time()
                win.query(q, rows=np.sort(near))
                windowed.append(time.process_time() - c)
            out.update(full_ms=1e3 * float(np.median(full[1:])),
                       full_wall_ms=1e3 * float(np.median(wall[1:])),
                       windowed_ms=1e3 * float(np.median(windowed[1:])))
        out["after_queries"] = _status()
    return out


def _in_fresh_process(mode: str, rows_path: Path, cache: Path, n: int) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    got = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", mode,
                          str(rows_path), str(cache), str(n)], env=env, cwd=REPO,
                         capture_output=True, text=True)
    if got.returncode != 0:
        raise RuntimeError(f"bench_vlad child {mode} failed:\n{got.stderr}")
    return json.loads(got.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ recall at scale


def streamed_exact(rows, codes: np.ndarray, n: int, block: int = 512) -> np.ndarray:
    """``(Q, N)`` exact Hellinger scores of ``codes`` against every row of the file, read a
    block at a time (the exact query without holding the rows)."""
    from edge import scoring
    from edge.index.vlad_compact import signed_root

    a = scoring.hellinger_normalise(codes).astype(np.float32)
    out = np.empty((len(codes), n), np.float32)
    for r0 in range(0, n, block):
        r1 = min(n, r0 + block)
        t, inv = signed_root(rows.read_rows(np.arange(r0, r1)))
        out[:, r0:r1] = ((t @ a.T) * inv[:, None]).T
    return out


def recall_table(m, exact: np.ndarray, codes: np.ndarray) -> list[dict]:
    """Recall of the exact best among the ``R`` best compact rows, and the median / smallest
    exact score of the compact answer over the exact best's, at the leading ``d`` dims."""
    out = []
    for d in sorted({64, 128, m.dims}):
        for r in (RERANK, 3 * RERANK):
            hit, ratio = [], []
            for q, truth in zip(codes, exact, strict=True):
                a, v = m.prepare(q)
                c = m._z[:, :d] @ v[:d]
                top = np.argpartition(c, c.size - r)[c.size - r:]
                best = int(np.argmax(truth))
                hit.append(best in set(top.tolist()))
                ratio.append(float(truth[top].max() / truth[best]))
            out.append({"dims": d, "rerank": r, "recall": float(np.mean(hit)),
                        "ratio_median": float(np.median(ratio)), "ratio_min": float(min(ratio))})
    return out


def exact_at(rows, n: int) -> dict:
    """CPU ms of the exhaustive :class:`Matcher` query over the first ``n`` rows in memory."""
    from threadpoolctl import threadpool_limits

    from edge.index import Matcher
    from edge.index.store import EncodingSet

    x = rows.read_rows(np.arange(n))
    lay = layout(FRAMES)
    db = EncodingSet(model={"sha256": "a" * 64, "scoring": "hellinger", "encoding": "vlad"},
                     kind="dense", dim=E, frame_ids=np.arange(n), frame_idx=lay["place"][:n],
                     pass_ids=lay["pass"][:n],
                     routes=np.array([f"C{r + 1}" for r in lay["route"][:n]], dtype=object),
                     positions=lay["place"][:n] * 0.06, dense=x)
    m = Matcher(db, copy=False)
    codes, _ = query_codes(FRAMES, 8, seed=11)
    with threadpool_limits(limits=1):
        m.query(codes[0])
        cpu = []
        for q in codes[1:]:
            c = time.process_time()
            m.query(q)
            cpu.append(time.process_time() - c)
    return {"frames": n, "cpu_ms": 1e3 * float(np.median(cpu)), "bytes": int(x.nbytes)}


def scale(work: Path, n: int) -> dict:
    """Part 2 of the module docstring; the rows file is deleted at the end."""
    from edge.index.vlad_compact import CompactVladMatcher, open_dense_rows, write_dense_rows

    rows_path, cache = work / "vlad_rows.npy", work / "vlad_rows.projection.npz"
    cache.unlink(missing_ok=True)
    try:
        t0 = time.perf_counter()
        write_dense_rows(rows_path, vlad_blocks(n), n, E)
        made = time.perf_counter() - t0
        print(f"synthetic VLAD-256 rows: {n} frames, {rows_path.stat().st_size / 1e9:.1f} GB "
              f"file ({made:.0f} s to make)", flush=True)
        first = _in_fresh_process("fit", rows_path, cache, n)
        warm = _in_fresh_process("open", rows_path, cache, n)
        assert first["status"] == "saved" and warm["status"] == "loaded", (first, warm)
        mapped, rows = open_dense_rows(rows_path, content_key(n))
        m = CompactVladMatcher(encoding_set(n, mapped, rows), dims=DIMS, rerank=RERANK,
                               cache=cache)
        codes, _ = query_codes(n)
        t0 = time.perf_counter()
        truth = streamed_exact(rows, codes, n)
        streamed = time.perf_counter() - t0
        recall = recall_table(m, truth, codes)
        small = exact_at(rows, min(n, 10_000))
    finally:
        rows_path.unlink(missing_ok=True)
        cache.unlink(missing_ok=True)
    return {"frames": n, "make_s": made, "first": first, "warm": warm, "recall": recall,
            "exact_small": small, "streamed_exact_s": streamed,
            "exact_bytes": int(n) * E * 4}


# ------------------------------------------------------------------ accuracy


def _vlad_vocab(work: Path, rt, data: dict, query: str, train: list[str]):
    """The fold's VLAD-256 words (cached): k-means (:func:`edge.vocab.fit.fit_vocabulary`,
    20 iterations) of ``ACC_SAMPLES`` descriptors of every frame of each training pass,
    drawn with ``bench_realtime``'s per-pass seeds."""
    from edge.vocab import Vocabulary
    from edge.vocab.fit import fit_vocabulary

    f = work / "vocab_vlad" / f"{query}.npz"
    if f.is_file():
        return Vocabulary.load(f)
    samples = {}
    for t in train:
        rng = np.random.default_rng([0, *t.encode()])
        d = data[t]["desc"].reshape(-1, D)
        samples[t] = d[rng.integers(0, len(d), data[t]["desc"].shape[0] * rt.ACC_SAMPLES)]
    vocab = fit_vocabulary(samples, "sf_gabor", WORDS, 0, data[query]["route"].item(),
                           max_iter=20)
    f.parent.mkdir(parents=True, exist_ok=True)
    vocab.save(f)
    return vocab


def accuracy(work: Path, rt) -> dict:
    """Part 1 of the module docstring; prints its table."""
    from edge.evaluate.protocol import leave_one_journey_out, summarise
    from edge.evaluate.tracking import filtered_estimates
    from edge.graphs.encoders import vlad_model
    from edge.graphs.runtime import make_session
    from edge.index import Matcher
    from edge.index.store import EncodingSet
    from edge.index.vlad_compact import CompactVladMatcher, WindowedCompactVladMatcher

    t0 = time.perf_counter()
    shared = work.parent / "bench_realtime" / "accuracy"  # bench_realtime's world, if made
    world = shared if (shared / "world" / "site.json").is_file() else work / "accuracy"
    data = rt._world_descriptors(world)
    by_route: dict[str, list[str]] = {}
    for pid, d in sorted(data.items()):
        by_route.setdefault(d["route"].item(), []).append(pid)
    paths = {f"compact {d}, R {r}": (d, r) for d, r in ACC_PATHS}
    variants = ["exact", *paths, "compact + windowed"]
    main = f"compact {DIMS}, R {RERANK}"
    errs = {v: [] for v in variants}
    ferrs = {v: [] for v in variants}
    same, share, sizes = [], [], []
    for route, q, train in leave_one_journey_out(by_route):
        vocab = _vlad_vocab(work, rt, data, q, train)
        enc = make_session(vlad_model(vocab.words).SerializeToString(), threads=1)  # the device's
        codes = {p: np.stack([enc.run(None, {"descriptors": f.astype(np.float32)})[0]
                              for f in data[p]["desc"]]) for p in by_route[route]}
        pos = np.concatenate([data[t]["pos"] for t in train])
        rows = np.concatenate([codes[t] for t in train])
        sizes.append(len(rows))
        db = EncodingSet(model={"sha256": "d" * 64, "scoring": "hellinger", "encoding": "vlad"},
                         kind="dense", dim=E, frame_ids=np.arange(len(rows)),
                         frame_idx=np.arange(len(rows)), pass_ids=np.zeros(len(rows), object),
                         routes=np.full(len(rows), "r", object), positions=pos, dense=rows)
        truth = data[q]["pos"]
        exact = Matcher(db)
        exact_scores = np.stack([exact.scores(e) for e in codes[q]])
        for v in variants[:-1]:
            if v == "exact":
                scores = exact_scores
            else:
                m = CompactVladMatcher(db, dims=paths[v][0], rerank=paths[v][1])
                scores = np.stack([m.scores(e) for e in codes[q]])
                if v == main:
                    same.append(np.mean(np.argmax(scores, 1) == np.argmax(exact_scores, 1)))
                    west, wmatch, sh = rt.windowed_filtered(
                        WindowedCompactVladMatcher.from_matcher(m), codes[q], data[q]["t"])
                    errs["compact + windowed"].append(np.abs(truth - wmatch) * 100)
                    ferrs["compact + windowed"].append(np.abs(truth - west) * 100)
                    share.append(sh)
            errs[v].append(np.abs(truth - pos[np.argmax(scores, axis=1)]) * 100)
            ferrs[v].append(np.abs(truth - filtered_estimates(scores, pos, data[q]["t"])) * 100)
    print(f"\naccuracy: synthetic world {rt.ACC_ROUTES} corridors x {rt.ACC_PASSES} passes "
          f"(mini), SF_GABOR, VLAD-{WORDS} k-means per fold (20 iterations, {rt.ACC_SAMPLES} "
          "descriptors x every frame of each training pass), leave-one-journey-out, Hellinger; "
          f"compact: dims d, re-rank R; databases of {min(sizes)}-{max(sizes)} frames")
    print(f"{'path':<22} {'queries':>7} {'mean cm':>8} {'median':>7} {'AUC min-max':>13} "
          f"{'filtered mean':>14} {'median':>7}")
    out = {"rows": {}, "same_best_as_exact": float(np.mean(same)), "database_frames": sizes,
           "windowed_full_share": float(np.mean(share))}
    for v in variants:
        s = summarise(np.concatenate(errs[v]), runs=200)
        fs = summarise(np.concatenate(ferrs[v]), runs=200)
        print(f"{v:<22} {s.n:>7} {s.mean_cm:>8.1f} {s.median_cm:>7.1f} "
              f"{s.auc_min:>6.2f}-{s.auc_max:<6.2f} {fs.mean_cm:>14.1f} {fs.median_cm:>7.1f}")
        out["rows"][v] = {"mean_cm": s.mean_cm, "median_cm": s.median_cm, "auc_min": s.auc_min,
                          "auc_max": s.auc_max, "filtered_mean_cm": fs.mean_cm,
                          "filtered_median_cm": fs.median_cm, "n": s.n}
    ex = out["rows"]["exact"]
    for v in variants[1:]:
        r = out["rows"][v]
        r["over_exact"] = r["mean_cm"] / ex["mean_cm"]
        r["over_exact_filtered"] = r["filtered_mean_cm"] / ex["filtered_mean_cm"]
    c = out["rows"][main]
    print(f"{main} / exact mean error: {c['over_exact']:.3f} single-frame, "
          f"{c['over_exact_filtered']:.3f} filtered (windowed: "
          f"{out['rows']['compact + windowed']['over_exact_filtered']:.3f} filtered, "
          f"{out['windowed_full_share']:.2f} of its frames searched in full); best match the "
          f"exact one for {out['same_best_as_exact']:.3f} of the queries "
          f"({time.perf_counter() - t0:.0f} s)")
    return out


# ------------------------------------------------------------------ the tables


def run(work: Path) -> None:
    """Measure and print everything (module docstring), BLAS limited to one thread."""
    from threadpoolctl import threadpool_limits

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    rt = _module("bench_realtime")
    gf0 = rt.sgemm_gflops()
    load0 = os.getloadavg()[0]
    print(f"core: sgemm {gf0:.1f} GFLOPS (float32 1024^3, 1 thread, CPU time); load average "
          f"{load0:.1f} on {os.cpu_count()} cores", flush=True)
    big = scale(work, FRAMES)  # its fresh processes start before onnxruntime is loaded here
    with threadpool_limits(limits=1):
        acc = accuracy(work, rt)
    gf1 = rt.sgemm_gflops()
    gf = (gf0 + gf1) / 2
    print(f"\ncore at the end: sgemm {gf1:.1f} GFLOPS, load average {os.getloadavg()[0]:.1f}; "
          f"figures use {gf:.1f}")
    n, first, warm = big["frames"], big["first"], big["warm"]
    ex = big["exact_small"]
    exact_ms = ex["cpu_ms"] * n / ex["frames"]
    print(f"\nVLAD-256 at {n:,} frames (synthetic rows, served from a {big['exact_bytes'] / 1e9:.1f}"
          f" GB rows file; compact {warm['dims']} dims, re-rank {RERANK}):")
    print(f"{'query':<34} {'memory MB':>10} {'CPU ms':>8} {'sgemm-GFLOP':>12}")
    print(f"{'exact (every row in memory)':<34} {big['exact_bytes'] / 1e6:>10,.0f} "
          f"{exact_ms:>8.1f} {exact_ms * gf / 1e3:>12.3f}   "
          f"(not attempted: memory computed, ms = {ex['cpu_ms']:.1f} at {ex['frames']:,} x "
          f"{n // ex['frames']})")
    print(f"{'compact, full search':<34} {warm['after_queries']['VmHWM']:>10,.0f} "
          f"{warm['full_ms']:>8.2f} {warm['full_ms'] * gf / 1e3:>12.3f}   (VmHWM of a fresh "
          f"process; arrays {warm['nbytes'] / 1e6:.0f} MB, RSS "
          f"{warm['after_queries']['VmRSS']:.0f} MB; wall {warm['full_wall_ms']:.1f} ms)")
    print(f"{'compact, window of ' + str(WINDOW) + ' rows':<34} {'':>10} "
          f"{warm['windowed_ms']:>8.2f} {warm['windowed_ms'] * gf / 1e3:>12.3f}")
    print(f"start: first (fit {n:,} rows, one thread) {first['open_cpu_s']:.1f} s CPU, "
          f"{first['open_wall_s']:.1f} s wall, peak {first['after_queries']['VmHWM']:.0f} MB; "
          f"with the cache {warm['open_cpu_s']:.2f} s CPU, peak after open "
          f"{warm['after_open']['VmHWM']:.0f} MB")
    print(f"recall of the exact best ({QUERIES} fresh visits; exact scores streamed from the "
          f"file in {big['streamed_exact_s']:.0f} s):")
    print(f"{'dims':>5} {'re-rank':>8} {'recall':>7} {'score ratio median (min)':>25}")
    for r in big["recall"]:
        print(f"{r['dims']:>5} {r['rerank']:>8} {r['recall']:>7.2f} "
              f"{r['ratio_median']:>14.4f} ({r['ratio_min']:.4f})")
    from edge.atomic import write_text

    write_text(work / "bench_vlad.json", json.dumps(
        {"sgemm_gflops": [gf0, gf1], "load_average": [load0, os.getloadavg()[0]],
         "accuracy": acc, "scale": big, "exact_ms_estimate": exact_ms}, indent=2, default=float))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        print(json.dumps(_child(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]))))
    else:
        run(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("work/bench/bench_vlad"))
