"""Opening a VLAD index with and without the dense rows sidecar (:mod:`edge.index.sidecar`).

``run(work, n)`` builds (once, cached in ``work``) an index of ``n`` synthetic VLAD-256
frames (:func:`bench_vlad.vlad_blocks`: 34,816 float32 values a row, 1,000 frames a pass)
written through :class:`edge.index.Index`'s own API, then measures, each in a fresh
process, what ``Localizer.from_index`` does for the windowed compact VLAD query (index
open, :meth:`~edge.index.store.Index.load_encodings`, the matcher built with its
projection cache), wall seconds and peak resident memory (``VmHWM``):

- ``sqlite``: ``EDGE_INDEX_SIDECAR=off``, every row read from SQLite into memory (the
  projection cache already written, keyed by a hash of every row);
- ``first``: the first start with the sidecar: it is written from SQLite a row at a
  time, then mapped; the projection is fitted from it and cached under its content key;
- ``sidecar``: every later start: the sidecar mapped (its per-row arrays checked), the
  projection cache loaded, no row read.

and, after each open, 20 queries (the first ones read and check their re-ranked rows).
The machine's load average is printed with the figures: on a shared machine wall times
vary by 2x.  Usage::

    .venv/bin/python tools/bench/bench_dense_sidecar.py [WORK] [FRAMES] [--sidecar-only]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

SHA = "b" * 64
FRAMES_PER_PASS = 1_000
OPTIONS = {"dims": 256, "rerank": 100, "fit_rows": 4096}


def build_index(work: Path, n: int) -> Path:
    """``work/vlad_<n>.sqlite``: ``n`` synthetic VLAD-256 rows, 1,000 a pass, written
    through :meth:`edge.index.Index.index_pass` (built once)."""
    import bench_vlad

    from edge.index import open_index

    path = work / f"vlad_{n}.sqlite"
    if path.is_file():
        return path
    tmp = path.with_suffix(".partial")
    tmp.unlink(missing_ok=True)
    lay = bench_vlad.layout(n)
    with open_index(tmp, create=True) as ix:
        ix.add_model(SHA, method="sf_gabor", encoding="vlad", scoring="hellinger",
                     dim=bench_vlad.E)
        rows = np.concatenate(list(bench_vlad.vlad_blocks(n)), axis=0) if n <= 2_000 else None
        blocks = bench_vlad.vlad_blocks(n, block=FRAMES_PER_PASS) if rows is None else None
        at = 0
        while at < n:
            pass_id = str(lay["pass"][at])
            end = at
            while end < n and lay["pass"][end] == pass_id:
                end += 1
            x = rows[at:end] if rows is not None else _take(blocks, end - at)
            route = pass_id.split("_")[0]
            ix.index_pass({"pass_id": pass_id, "route": route}, np.arange(end - at) * 0.2,
                          None, lay["place"][at:end] * 0.06, SHA, x)
            at = end
    tmp.rename(path)
    return path


_left: list[np.ndarray] = []


def _take(blocks, count: int) -> np.ndarray:
    """The next ``count`` rows of the generator ``blocks``."""
    parts, got = [], 0
    while got < count:
        b = _left.pop() if _left else next(blocks)
        if got + len(b) > count:
            _left.append(b[count - got:])
            b = b[:count - got]
        parts.append(b)
        got += len(b)
    return np.concatenate(parts)


def _child(index: str, cache: str) -> dict:
    """One open as ``Localizer.from_index`` does it, then 20 queries."""
    import bench_vlad

    from edge.index import open_index
    from edge.index.choose import make_matcher
    from edge.index.sidecar import sidecar_enabled

    on = sidecar_enabled()
    t0 = time.perf_counter()
    with open_index(index, check="catalog" if on else "file") as ix:
        db = ix.load_encodings(SHA, sidecar=on)
    t_load = time.perf_counter() - t0
    m = make_matcher(db, "windowed", copy=False, cache=cache, **OPTIONS)
    t_open = time.perf_counter() - t0
    opened = bench_vlad._status()
    codes, _ = bench_vlad.query_codes(len(db), q=20)
    t1 = time.perf_counter()
    tops = [int(m.query(q, k=1).matches[0].row) for q in codes]
    t_q = (time.perf_counter() - t1) / len(codes)
    return {"load_s": round(t_load, 2), "open_s": round(t_open, 2),
            "open_VmHWM_MB": round(opened["VmHWM"]), "query_ms": round(1e3 * t_q, 1),
            "VmHWM_MB": round(bench_vlad._status()["VmHWM"]), "cache": m.cache_status,
            "rows_from": "sidecar" if db.sidecar is not None else "sqlite", "tops": tops}


def in_fresh_process(index: Path, cache: Path, sidecar: bool) -> dict:
    env = dict(os.environ, EDGE_INDEX_SIDECAR="on" if sidecar else "off",
               PYTHONPATH=str(HERE.parent.parent))
    out = subprocess.run([sys.executable, __file__, "--child", str(index), str(cache)],
                         env=env, capture_output=True, text=True, check=False)
    if out.returncode:
        raise SystemExit(f"the child failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(work: Path, n: int = 10_000, with_sqlite: bool = True) -> list[dict]:
    """The figures of the module docstring for ``n`` frames (``with_sqlite=False``: the
    sidecar's alone, for sizes whose rows do not fit in memory)."""
    from edge.index.sidecar import sidecar_path

    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    index = build_index(work, n)
    print(f"index of {n} VLAD-256 frames: {index.stat().st_size / 1e9:.2f} GB "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    side = sidecar_path(index, SHA)
    side.unlink(missing_ok=True)
    for p in work.glob(f"{index.name}.*.npz"):
        p.unlink()
    cache_off, cache_on = work / f"{index.name}.off.npz", work / f"{index.name}.on.npz"
    runs = [("first", cache_on, True), ("sidecar", cache_on, True), ("sidecar", cache_on, True)]
    if with_sqlite:
        in_fresh_process(index, cache_off, sidecar=False)  # fits and writes the SQLite cache
        runs.insert(0, ("sqlite", cache_off, False))
    rows = []
    for mode, cache, on in runs:
        r = in_fresh_process(index, cache, on)
        r = {"mode": mode, "frames": n, **r, "load_avg": round(os.getloadavg()[0], 1)}
        rows.append(r)
        print(json.dumps({k: v for k, v in r.items() if k != "tops"}), flush=True)
    same = all(r["tops"] == rows[0]["tops"] for r in rows)
    print(f"the same best rows in every run ({', '.join(r['mode'] for r in rows)}): {same}; "
          f"sidecar "
          f"{side.stat().st_size / 1e9:.2f} GB", flush=True)
    return rows


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        print(json.dumps(_child(sys.argv[2], sys.argv[3])))
    else:
        work = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("/tmp/edge_bench_dense")
        run(work, int(sys.argv[2]) if len(sys.argv) > 2 else 10_000,
            with_sqlite="--sidecar-only" not in sys.argv)
