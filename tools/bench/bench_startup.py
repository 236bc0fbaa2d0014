"""Start-up benchmark: opening a large index, and ``edge localize`` up to its first estimate.

``run(work)`` builds (once, cached in ``work``) an SF_GABOR HA-4000 model
with random words and two indexes of it, 10,000 and 100,000 frames of
synthetic histograms (:func:`bench_index.ha_rows`, 1,000 frames a pass, ten
passes a route) written through :class:`edge.index.Index`'s own API, then
measures, in one run:

- the core's single-thread sgemm rate (``bench_realtime.sgemm_gflops``);
- **open**: ``Localizer.from_index`` in a fresh process (index open, load,
  matcher built), wall seconds and peak resident memory (``VmHWM``): with
  the code before the sidecar (:data:`BASELINE`, extracted with ``git
  archive`` into ``work/baseline`` and put first on ``PYTHONPATH``), with
  this code and the sidecar bypassed (``EDGE_INDEX_SIDECAR=off``: every row
  read from SQLite), and with the sidecar (written by a first start, then
  opened);
- **first estimate**: ``edge localize --camera FOLDER --max-frames 3`` as
  a real subprocess, from its start to its first JSON line on standard
  output, and its peak resident memory (``ru_maxrss`` of ``os.wait4``).

for the queries ``windowed`` and ``exact``.  The machine's load average is
printed with the figures: on a shared machine wall times vary by 2x.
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

SIZES = (10_000, 100_000)
FRAMES_PER_PASS = 1_000
PASSES_PER_ROUTE = 10
K = 4000
QUERIES = ("windowed", "exact")


def make_model(work: Path) -> Path:
    """An SF_GABOR HA-4000 ``.onnx`` with random unit words (its sha256 keys the indexes)."""
    path = work / "sf_gabor_ha4000.onnx"
    if path.is_file():
        return path
    from edge.graphs.build import build_model, save_model
    from edge.vocab import Vocabulary

    rng = np.random.default_rng(0)
    words = rng.standard_normal((K, 136)).astype(np.float32)
    words /= np.linalg.norm(words, axis=1, keepdims=True)
    vocab = Vocabulary(words=words, method="sf_gabor", trained_on=("BENCH_P01",), route="C1")
    save_model(build_model("sf_gabor", "ha", vocab), path)
    return path


def make_index(work: Path, n: int, model: Path) -> Path:
    """``work/ha4000_<n>.sqlite``: ``n`` synthetic HA-4000 rows by ``model`` (built once)."""
    from bench_index import ha_rows

    from edge.graphs.runtime import load_encoder
    from edge.index import open_index
    from edge.index.build import model_sha256

    path = work / f"ha4000_{n}.sqlite"
    done = path.with_name(path.name + ".done")
    if path.is_file() and done.is_file():
        return path
    for old in work.glob(f"{path.name}*"):
        old.unlink()
    sha = model_sha256(model)
    meta = load_encoder(model).meta
    rng = np.random.default_rng(n)
    t0 = time.perf_counter()
    with open_index(path, create=True) as ix:
        ix.add_model(sha, meta["method"], meta["encoding"], meta["scoring"], K)
        proto = ha_rows(rng, FRAMES_PER_PASS)
        for p in range(n // FRAMES_PER_PASS):
            route = f"C{p // PASSES_PER_ROUTE + 1}"
            pid = f"{route}_P{p % PASSES_PER_ROUTE + 1:02d}"
            t = np.arange(FRAMES_PER_PASS) / 15.0
            rows = np.roll(proto, p * 7, axis=0) + (rng.random(proto.shape, dtype=np.float32) < 0.002)
            ix.index_pass({"pass_id": pid, "route": route}, t, None,
                          np.linspace(0, 60, t.size), sha, rows)
    done.write_text(f"{time.perf_counter() - t0:.1f} s\n")
    return path


def make_frames(work: Path, count: int = 3) -> Path:
    """A folder of ``count`` 208 x 117 PNG frames for ``--camera``."""
    import cv2

    folder = work / "frames"
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    for i in range(count):
        f = folder / f"{i:04d}.png"
        if not f.is_file():
            cv2.imwrite(str(f), rng.integers(0, 256, (117, 208, 3), dtype=np.uint8))
    return folder


# -- measuring ------------------------------------------------------------------
_OPEN = r"""
import json, sys, time
from edge.graphs.runtime import load_encoder
from edge.localize.pipeline import Localizer
index, model, query = sys.argv[1:4]
t0 = time.perf_counter()
encoder = load_encoder(model, threads=1)
t1 = time.perf_counter()
loc = Localizer.from_index(index, encoder, query=query)
t2 = time.perf_counter()
status = {k: int(v.split()[0]) for k, v in (line.split(":", 1) for line in
          open("/proc/self/status")) if k in ("VmHWM", "VmRSS", "RssAnon", "RssFile")}
print(json.dumps({"encoder_s": t1 - t0, "open_s": t2 - t1, "n": loc.matcher.n, **status}))
"""


#: The last commit before the rows sidecar: its code is measured as "original" when git has it.
BASELINE = "b6ac4f6"


def baseline_tree(work: Path) -> Path | None:
    """``work/baseline``: the source tree of :data:`BASELINE` (``git archive``), or ``None``
    when this is not a git checkout that has it."""
    import io
    import tarfile

    tree = work / "baseline"
    if (tree / "edge" / "__init__.py").is_file():
        return tree
    root = HERE.parent.parent
    out = subprocess.run(["git", "-C", str(root), "archive", "--format=tar", BASELINE],
                         capture_output=True)
    if out.returncode != 0:
        return None
    with tarfile.open(fileobj=io.BytesIO(out.stdout)) as tar:
        tar.extractall(tree, filter="data")
    return tree


def _env(sidecar: bool, tree: Path | None = None) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    env["EDGE_INDEX_SIDECAR"] = "on" if sidecar else "off"
    if tree is not None:  # the baseline's edge first on the path
        env["PYTHONPATH"] = str(tree)
    return env


class ProjectionCaches:
    """Each path's own projection cache, swapped into the index's cache file for its runs:
    the path before the sidecar keys the cache by a hash of every row, the sidecar by its
    content key, so one file would be fitted again at every change of path."""

    def __init__(self, index: Path, model: Path) -> None:
        from edge.index.build import model_sha256
        from edge.localize.pipeline import projection_cache_path

        self.path = projection_cache_path(index, model_sha256(model))

    def stash(self, which: str) -> Path:
        return self.path.with_name(f"{self.path.name}.{which}")

    def use(self, which: str) -> None:
        import shutil

        if self.stash(which).is_file():
            shutil.copyfile(self.stash(which), self.path)
        elif self.path.exists():
            self.path.unlink()

    def keep(self, which: str) -> None:
        import shutil

        if self.path.is_file():
            shutil.copyfile(self.path, self.stash(which))


def measure_open(index: Path, model: Path, query: str, sidecar: bool,
                 tree: Path | None = None) -> dict:
    """``Localizer.from_index`` in a fresh process (of the code in ``tree``, when given):
    seconds and ``/proc`` memory (kB)."""
    out = subprocess.run([sys.executable, "-c", _OPEN, str(index), str(model), query],
                         env=_env(sidecar, tree), capture_output=True, text=True,
                         cwd=tree)
    if out.returncode != 0:
        raise RuntimeError(f"Localizer.from_index failed: {out.stderr.strip()[-800:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure_first_estimate(index: Path, model: Path, frames: Path, query: str,
                           sidecar: bool, tree: Path | None = None) -> dict:
    """``edge localize`` as a subprocess: seconds from its start to its first JSON line,
    to its exit, and its peak resident memory (``ru_maxrss`` of ``os.wait4``, kB)."""
    argv = [sys.executable, "-m", "edge", "localize", "--camera", str(frames), "--index",
            str(index), "--model", str(model), "--query", query, "--max-frames", "3"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=_env(sidecar, tree), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tree)
    first = proc.stdout.readline()
    t1 = time.perf_counter()
    rest = proc.stdout.read()
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    t2 = time.perf_counter()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0 or not first.startswith("{"):
        raise RuntimeError(f"edge localize failed ({proc.returncode}): {err.strip()[-500:]}")
    return {"first_s": t1 - t0, "exit_s": t2 - t0, "maxrss_kb": usage.ru_maxrss,
            "estimates": 1 + rest.count("\n")}


def _files(index: Path) -> str:
    rows = sorted(index.parent.glob(index.name + ".*.rows"))
    post = sorted(index.parent.glob(index.name + ".*.postings"))
    mb = [f.stat().st_size / 1e6 for f in (*rows, *post)]
    return (f"index {index.stat().st_size / 1e6:.0f} MB, rows sidecar "
            f"{sum(mb[:len(rows)]):.0f} MB, exact's postings {sum(mb[len(rows):]):.0f} MB")


def run(work: Path, sizes=SIZES) -> None:
    from bench_realtime import sgemm_gflops

    work = Path(work).resolve()  # the original code runs in its own folder
    work.mkdir(parents=True, exist_ok=True)
    model = make_model(work)
    frames = make_frames(work)
    indexes = {n: make_index(work, n, model) for n in sizes}
    tree = baseline_tree(work)
    print(f"original code: {tree or 'not measured (no git checkout with ' + BASELINE + ')'}")
    print(f"core: sgemm {sgemm_gflops():.1f} GFLOPS (float32 1024^3, 1 thread, CPU time); "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {os.cpu_count()} cores")
    head = (f"{'frames':>7} {'query':<9} {'path':<22} {'open s':>7} {'open HWM MB':>12} "
            f"{'anon MB':>8} {'file MB':>8} {'1st estimate s':>15} {'localize HWM MB':>16}")
    print(head)
    print("-" * len(head))
    for n, index in indexes.items():
        caches = ProjectionCaches(index, model)
        for query in QUERIES:
            rows = []
            if tree is not None:  # the code before the sidecar (its cache is "before"'s)
                caches.use("before")
                measure_open(index, model, query, False, tree)
                rows.append((f"original ({BASELINE})", measure_open(index, model, query, False, tree),
                             measure_first_estimate(index, model, frames, query, False, tree)))
                caches.keep("before")
            # before: this code, every row from SQLite (its projection cache warmed first)
            caches.use("before")
            measure_open(index, model, query, False)
            caches.keep("before")
            rows.append(("sidecar off", measure_open(index, model, query, False),
                         measure_first_estimate(index, model, frames, query, False)))
            # after, first start: the sidecar (and exact's postings) written, projection fitted
            caches.use("none")
            for f in (*index.parent.glob(index.name + ".*.rows"),
                      *index.parent.glob(index.name + ".*.postings")):
                f.unlink()
            rows.append(("after, first start", measure_open(index, model, query, True), None))
            caches.keep("after")
            rows.append(("after", measure_open(index, model, query, True),
                         measure_first_estimate(index, model, frames, query, True)))
            for label, o, e in rows:
                first = f"{e['first_s']:>15.2f} {e['maxrss_kb'] / 1024:>16.0f}" if e else \
                    f"{'-':>15} {'-':>16}"
                print(f"{n:>7} {query:<9} {label:<22} {o['open_s']:>7.2f} "
                      f"{o['VmHWM'] / 1024:>12.0f} {o['RssAnon'] / 1024:>8.0f} "
                      f"{o['RssFile'] / 1024:>8.0f} {first}", flush=True)
        caches.use("after")
        print(f"{n:>7} files: {_files(index)}; the encoder's load {rows[-1][1]['encoder_s']:.2f} s "
              "(not in 'open')", flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    run(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("work/bench/bench_startup"),
        tuple(int(x) for x in sys.argv[2:]) or SIZES)
