"""Index benchmark: query time against index size, and end-to-end replay speed.

``run(work)`` measures, for 1,000 / 10,000 / 100,000 database frames:

- HA-4000 sparse histograms (each of 2,000 descriptors' words, drawn from a
  Zipf-like word distribution that varies by place, so rows overlap as real
  ones do): write to SQLite, load, build the inverted file, and chi2 query
  time across all routes (median of 15 queries) and within one route;
- VLAD-256 dense encodings (256 words x 136-d SF_GABOR = 34,816 values):
  the same with Hellinger scoring, where memory allows (100,000 frames would
  need 13.9 GB and are skipped; the table says so);

then, where ``make replay`` has left its model, index and held-out pass in
``work/replay``, the frames per second of ``edge replay`` pinned to one core.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

SIZES = (1_000, 10_000, 100_000)
FRAMES_PER_PASS = 1_000
PASSES_PER_ROUTE = 10
HA_K, HA_DESCRIPTORS = 4000, 2000
VLAD_DIM = 256 * 136
VLAD_MAX_BYTES = 3e9


def ha_rows(rng, n: int, k: int = HA_K, m: int = HA_DESCRIPTORS) -> np.ndarray:
    """``(n, k) float32`` histograms of ``m`` words each from a place-varying Zipf law."""
    base = 1.0 / (np.arange(k) + 20.0) ** 0.9
    out = np.zeros((n, k), np.float32)
    for i in range(n):
        p = base * rng.gamma(0.5, 2.0, size=k)
        p /= p.sum()
        out[i] = np.bincount(rng.choice(k, size=m, p=p), minlength=k)
    return out


def vlad_rows(rng, n: int) -> np.ndarray:
    x = rng.normal(size=(n, VLAD_DIM)).astype(np.float32)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x


def build_index(path: Path, n: int, kind: str, rng) -> tuple[float, str]:
    from edge.index import open_index

    if path.exists():
        path.unlink()
    sha = (kind * 64)[:64]
    encoding, scoring, dim = ("ha", "chi2", HA_K) if kind == "h" else ("vlad", "hellinger", VLAD_DIM)
    t0 = time.perf_counter()
    with open_index(path, create=True) as ix:
        ix.add_model(sha, "sf_gabor", encoding, scoring, dim)
        # one prototype block of rows, re-used with small changes: generation is not what we time
        proto = ha_rows(rng, FRAMES_PER_PASS) if kind == "h" else vlad_rows(rng, FRAMES_PER_PASS)
        gen = 0.0
        for p in range(max(1, n // FRAMES_PER_PASS)):
            route = f"C{p // PASSES_PER_ROUTE + 1}"
            pid = f"{route}_P{p % PASSES_PER_ROUTE + 1:02d}"
            t = np.arange(FRAMES_PER_PASS) / 15.0
            ix.add_pass({"pass_id": pid, "route": route}, t, None, np.linspace(0, 60, t.size))
            g0 = time.perf_counter()
            rows = np.roll(proto, p * 7, axis=0)
            if kind == "h":
                rows = rows + (rng.random(rows.shape, dtype=np.float32) < 0.002)
            gen += time.perf_counter() - g0
            ix.add_encodings(pid, sha, rows)
    return time.perf_counter() - t0 - gen, sha


def time_queries(matcher, queries, route=None) -> float:
    times = []
    for q in queries:
        t0 = time.perf_counter()
        matcher.query(q, k=5, route=route)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_size(work: Path, n: int, kind: str, rng) -> dict:
    from edge.index import Matcher, open_index

    path = work / f"{kind}_{n}.sqlite"
    write_s, sha = build_index(path, n, kind, rng)
    t0 = time.perf_counter()
    with open_index(path) as ix:
        db = ix.load_encodings(sha)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    m = Matcher(db)
    build_s = time.perf_counter() - t0
    queries = [db.row(i) for i in rng.integers(0, len(db), 15)]
    all_s = time_queries(m, queries)
    with open_index(path) as ix:
        m1 = Matcher(ix.load_encodings(sha, routes=["C1"]))
    one_s = time_queries(m1, queries)
    mem = (m._post_rows.nbytes + m._post_vals.nbytes) if kind == "h" else m._x.nbytes
    nnz = (db.words.size / len(db)) if kind == "h" else VLAD_DIM
    size_mb = path.stat().st_size / 1e6
    path.unlink()
    return {"n": n, "write_s": write_s, "load_s": load_s, "build_s": build_s, "query_ms": all_s * 1e3,
            "route_ms": one_s * 1e3, "route_n": len(m1.db), "mem_mb": mem / 1e6, "nnz": nnz,
            "file_mb": size_mb}


def replay_fps(work: Path) -> None:
    root = Path("work/replay")
    model, index = root / "model.onnx", root / "site.sqlite"
    info = root / "held_out.txt"
    if not (model.exists() and index.exists() and info.exists()):
        print("\nreplay fps: skipped (run 'make replay' first to make work/replay)")
        return
    from edge.replay import replay

    pass_path = Path(info.read_text().strip())
    cpu = min(os.sched_getaffinity(0))
    old = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {cpu})
    try:
        print(f"\nreplay of {pass_path.name}, pinned to CPU {cpu}, onnxruntime 1 thread:")
        for use_filter in (False, True):
            r = replay(pass_path, index, model, use_filter=use_filter, threads=1)
            s = r.summary
            print(f"  filter {'on ' if use_filter else 'off'}: {s['frames']} frames, "
                  f"{s['fps']:.1f} frames/s, latency median {s['latency_ms_median']:.1f} ms, "
                  f"p90 {s['latency_ms_p90']:.1f} ms")
    finally:
        os.sched_setaffinity(0, old)


def run(work: Path) -> None:
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    head = (f"{'encoding':<10} {'frames':>7} {'nnz/row':>8} {'file MB':>8} {'write s':>8} "
            f"{'load s':>7} {'build s':>8} {'mem MB':>8} {'query ms':>9} {'1-route ms':>11}")
    print(head)
    print("-" * len(head))
    for kind, label in (("h", "HA-4000"), ("v", "VLAD-256")):
        for n in SIZES:
            if kind == "v" and n * VLAD_DIM * 4 > VLAD_MAX_BYTES:
                print(f"{label:<10} {n:>7}  skipped: {n * VLAD_DIM * 4 / 1e9:.1f} GB of float32 "
                      f"would not fit this machine's share (nor a Pi)")
                continue
            r = bench_size(work, n, kind, rng)
            print(f"{label:<10} {r['n']:>7} {r['nnz']:>8.0f} {r['file_mb']:>8.0f} {r['write_s']:>8.1f} "
                  f"{r['load_s']:>7.2f} {r['build_s']:>8.2f} {r['mem_mb']:>8.0f} "
                  f"{r['query_ms']:>9.2f} {r['route_ms']:>8.2f} ({r['route_n']})", flush=True)
    replay_fps(work)


if __name__ == "__main__":
    import sys

    run(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("work/bench/bench_index"))
