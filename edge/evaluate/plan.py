"""Before a long evaluation: what each kind of task costs here, and the wall time it projects.

:func:`plan_evaluation` makes a run someone can plan (``edge evaluate --plan``,
printed first by every ``--preset paper`` run and by ``make evaluate-full``):

1. :func:`count_tasks` lists the tasks of stages 1-4 exactly as
   :mod:`edge.evaluate.pipeline` makes them, each with its size: frames
   described (samples), point-word distances times iterations (k-means),
   frames times vocabularies (encodings), query times database frames
   (matching);
2. :func:`measure_rates` runs a small piece of real work of every kind on this
   machine, on one thread, and takes its CPU time per unit: each method's
   descriptor graph on a few frames of the first pass (a ring method's
   encodings, ST_GABOR, ST_GAUSS and HOG3D: a few frames through the
   device's ring after its first window), each encoder graph of
   the preset's vocabulary sizes on those descriptors (words drawn from them,
   as the k-means starts), the Lloyd iterations of the k-means on samples of
   them, and the matching kernel with a real encoding as the query (chi2
   touches only the query's words) against random database rows.  The core's sgemm rate is measured in the same run, so the
   figures carry over to a machine of another speed (seconds x GFLOPS);
3. :func:`project` turns the sizes into CPU seconds and the wall time on 1,
   ``jobs``, 8 and 64 workers: each stage's tasks are dealt longest first
   to the least loaded worker (LPT), and the stages run one after another.

It is a projection: k-means may stop before its last iteration, the
matching's temporal filter and file reading are not in the probe, and
``ha_cells`` encodings are costed as HA's.  ``results.json`` of the run then
holds what every task really cost (``meta.task_costs``).
"""

from __future__ import annotations

import heapq
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.evaluate import cache
from edge.evaluate.config import Preset, Row
from edge.evaluate.dataset import PassInfo
from edge.evaluate.protocol import leave_one_journey_out

#: Worker counts the projection is printed for (besides this run's ``jobs``).
WORKERS = (1, 8, 64)
#: Frames of the first pass described by the probe (after one warm-up frame).
PROBE_FRAMES = 4


@dataclass(frozen=True)
class Task:
    """One task of a stage and its parts: ``(rate key, size in that rate's unit)`` each.

    An encoding task is one pass described and encoded under each vocabulary,
    e.g. ``(("describe/sf_gabor", 1442), ("encode/sf_gabor/ha", 14420))``.
    """

    stage: str
    parts: tuple[tuple[str, float], ...]

    def cost(self, rates: dict[str, float]) -> float:
        """CPU seconds of the task at ``rates`` (CPU seconds per unit of each rate key)."""
        return sum(units * rates.get(rate, 0.0) for rate, units in self.parts)


def count_tasks(passes: list[PassInfo], rows: list[Row], preset: Preset, route_id: bool = True,
                frame_stride: int = 1, backend: str = "graph") -> list[Task]:
    """Every task of stages 1-4, with sizes (see the module docstring).

    A ring method's encodings (graph backend) are described through the
    device's ring, rate key ``stream/<method>`` (a frame at ``frame_stride``);
    its samples, like every other method's, one whole window a frame
    (``describe/<method>``).
    """
    from edge.evaluate.features import uses_ring

    by_route: dict[str, list[PassInfo]] = defaultdict(list)
    for p in passes:
        by_route[p.route].append(p)
    splits = leave_one_journey_out({r: [p.pass_id for p in ps] for r, ps in by_route.items()})
    info = {p.pass_id: p for p in passes}
    coded = sorted({r.method for r in rows if r.encoding in ("ha", "vlad")})
    raw = sorted({r.method for r in rows if r.encoding == "none"})
    encs_of = {m: sorted({r.encoding for r in rows if r.method == m and r.encoding != "none"})
               for m in coded}
    fast = {r.method for r in rows if r.fast}
    frames = lambda p: -(-p.n_frames // frame_stride)  # noqa: E731
    tasks: list[Task] = []
    for m in coded:
        for _p in passes:
            tasks.append(Task("samples", ((f"describe/{m}", preset.frames_per_pass),)))
    per_pass = preset.frames_per_pass * preset.descriptors_per_frame
    for m in coded:
        for _route, _held, train_ids in splits:
            for enc in encs_of[m]:
                k = preset.k_ha if enc == "ha" else preset.k_vlad
                tasks.append(Task("vocabularies", ((
                    f"kmeans/{m}/{enc}", len(train_ids) * per_pass * k * preset.kmeans_iterations),)))
    others = len(by_route) - 1 if route_id else 0
    for m in coded:
        encs = encs_of[m] + (["ha"] if m in fast else [])   # cells costed as HA
        describe = f"stream/{m}" if uses_ring(m, backend) else f"describe/{m}"
        for p in passes:
            n = frames(p)
            vocabs = len(by_route[p.route]) + others
            tasks.append(Task("encodings", ((describe, n),) + tuple(
                (f"encode/{m}/{enc}", n * vocabs) for enc in encs)))
    for m in raw:
        for p in passes:
            tasks.append(Task("encodings", ((f"describe/{m}", frames(p)),)))
    for row in rows:
        if row.method == "random":
            continue
        for _route, q, train_ids in splits:
            db = sum(frames(info[t]) for t in train_ids)
            tasks.append(Task("matching", ((f"match/{row.method}/{row.encoding}",
                                            frames(info[q]) * db),)))
    return tasks


def sgemm_gflops(n: int = 512, repeats: int = 5) -> float:
    """This core's float32 matrix-multiply rate on one thread (GFLOPS, median of CPU times)."""
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n), dtype=np.float32)
    b = rng.standard_normal((n, n), dtype=np.float32)
    times = []
    with threadpool_limits(1):
        a @ b
        for _ in range(repeats):
            t0 = time.process_time()
            a @ b
            times.append(time.process_time() - t0)
    return 2 * n**3 / max(float(np.median(times)), 1e-9) / 1e9


def _cpu(fn, *args) -> float:
    t0 = time.process_time()
    fn(*args)
    return time.process_time() - t0


def measure_rates(passes: list[PassInfo], rows: list[Row], preset: Preset,
                  backend: str = "graph", log=print, frame_stride: int = 1) -> dict[str, float]:
    """CPU seconds per unit of every rate key :func:`count_tasks` uses, measured here now."""
    from threadpoolctl import threadpool_limits

    from edge.evaluate.features import (
        _descriptor_facts,
        _thumbnails,
        describer,
        frame_windows,
        uses_ring,
    )
    from edge.evaluate.kernels import kernel
    from edge.graphs.encoders import encoder_model
    from edge.graphs.runtime import make_session

    rng = np.random.default_rng(0)
    first = passes[0]
    thumbs = _thumbnails(first)
    rates: dict[str, float] = {}
    with threadpool_limits(1):
        for m in sorted({r.method for r in rows if r.method != "random"}):
            describe = describer(m, backend)
            windows = frame_windows(len(thumbs), describe.window, m)
            picks = np.linspace(0, len(thumbs) - 1, PROBE_FRAMES + 1).astype(int)
            describe(thumbs[windows[picks[0]]])          # warm-up: graph and session
            parts = []
            t0 = time.process_time()
            for i in picks[1:]:
                parts.append(describe(thumbs[windows[i]]))
            rates[f"describe/{m}"] = (time.process_time() - t0) / PROBE_FRAMES
            if uses_ring(m, backend):
                rates[f"stream/{m}"] = _stream_rate(m, thumbs, frame_stride)
            real = np.ascontiguousarray(np.concatenate(parts), dtype=np.float32)
            real = real[np.linalg.norm(real, axis=1) > 0]
            desc = np.ascontiguousarray(parts[-1], dtype=np.float32)
            dim = desc.shape[1]
            for enc in sorted({r.encoding for r in rows if r.method == m} - {"none"}):
                k = preset.k_ha if enc == "ha" else preset.k_vlad
                # words drawn from real descriptors, as the k-means initialises them
                words = real[rng.integers(0, len(real), size=k)] \
                    + rng.normal(0, 1e-3, (k, dim)).astype(np.float32)
                opset, _ = _descriptor_facts(m) if backend == "graph" else (17, dim)
                session = make_session(encoder_model(enc, words, dim=dim, opset=opset)
                                       .SerializeToString(), threads=1)
                code = session.run(None, {"descriptors": desc})[0]
                spent = sum(_cpu(session.run, None, {"descriptors": desc}) for _ in range(3))
                rates[f"encode/{m}/{enc}"] = spent / 3
                rates[f"kmeans/{m}/{enc}"] = _lloyd_rate(real, k, rng)
                # chi2 touches only the query's words: a real encoding as the query
                q = np.tile(np.asarray(code, np.float32).reshape(1, -1), (32, 1))
                db = np.abs(rng.standard_normal((1024, q.shape[1]))).astype(np.float32)
                scoring = next(r.scoring for r in rows if r.method == m and r.encoding == enc)
                rates[f"match/{m}/{enc}"] = _cpu(kernel, scoring, q, db) / (32 * 1024)
            if any(r.method == m and r.encoding == "none" for r in rows):
                q = rng.standard_normal((32, desc.size)).astype(np.float32)
                db = rng.standard_normal((1024, desc.size)).astype(np.float32)
                rates[f"match/{m}/none"] = _cpu(kernel, "euclidean", q, db) / (32 * 1024)
    return rates


def _stream_rate(method: str, thumbs: np.ndarray, stride: int) -> float:
    """CPU seconds a frame of a ring method's encodings: every ``stride``-th frame of a run of
    consecutive frames through the device's ring, after its first window filled it."""
    from edge.evaluate.features import frame_windows, ring_describer

    rd = ring_describer(method)
    ring = rd.stream()
    windows = frame_windows(len(thumbs), rd.window, method)
    picks = [min(len(thumbs) - 1, len(thumbs) // 2 + j * stride) for j in range(PROBE_FRAMES + 1)]
    ring.encode(windows[picks[0]], thumbs.__getitem__)       # warm-up: session and first maps
    t0 = time.process_time()
    for i in picks[1:]:
        ring.encode(windows[i], thumbs.__getitem__)
    return (time.process_time() - t0) / PROBE_FRAMES


def _lloyd_rate(descriptors: np.ndarray, k: int, rng) -> float:
    """CPU seconds per point-word of one Lloyd iteration of :func:`edge.vocab.fit.kmeans`.

    The difference of a 3-iteration and a 1-iteration fit (by the fits' own
    iteration counts), so the initialisation and the final assignment are
    left out.  The samples are Gaussian with the descriptors' dimension and
    spread: real descriptors drawn from a few frames repeat, and k-means on
    them stops after an iteration.
    """
    import warnings

    from edge.vocab.fit import kmeans

    n = max(4 * k, 8000)
    d = descriptors.shape[1]
    samples = (rng.standard_normal((n, d)) * descriptors.std(axis=0)
               + descriptors.mean(axis=0)).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.process_time()
        _, one = kmeans(samples, k, 0, 1)
        t1 = time.process_time()
        _, three = kmeans(samples, k, 0, 3)
        t3 = time.process_time()
    extra = three["n_iter"] - one["n_iter"]
    if extra > 0 and (t3 - t1) > (t1 - t0):
        return ((t3 - t1) - (t1 - t0)) / (n * k * extra)
    return (t3 - t1) / (n * k * max(three["n_iter"], 1))


def makespan(costs: list[float], workers: int) -> float:
    """Wall seconds of ``costs`` (seconds) dealt longest first to the least loaded of ``workers``."""
    if not costs:
        return 0.0
    loads = [0.0] * max(1, min(workers, len(costs)))
    heapq.heapify(loads)
    for c in sorted(costs, reverse=True):
        heapq.heappush(loads, heapq.heappop(loads) + c)
    return max(loads)


def project(tasks: list[Task], rates: dict[str, float], workers: tuple[int, ...]) -> dict:
    """Per stage: tasks, CPU seconds, mean and longest task; wall seconds on each worker count."""
    stage_costs: dict[str, list[float]] = defaultdict(list)
    for t in tasks:
        stage_costs[t.stage].append(t.cost(rates))
    stages = {}
    for stage in ("samples", "vocabularies", "encodings", "matching"):
        costs = stage_costs.get(stage, [])
        stages[stage] = {
            "tasks": len(costs), "cpu_s": float(sum(costs)),
            "task_s_mean": float(np.mean(costs)) if costs else 0.0,
            "task_s_max": float(max(costs)) if costs else 0.0,
            "wall_s": {str(w): makespan(costs, w) for w in workers},
        }
    total = {str(w): sum(s["wall_s"][str(w)] for s in stages.values()) for w in workers}
    return {"stages": stages, "wall_s": total,
            "cpu_s": float(sum(s["cpu_s"] for s in stages.values()))}


def _hours(s: float) -> str:
    return f"{s / 3600:.1f} h" if s >= 3600 else f"{s / 60:.1f} min" if s >= 60 else f"{s:.0f} s"


def plan_evaluation(out: Path, passes: list[PassInfo], rows: list[Row], preset: Preset,
                    jobs: int = 1, seed: int = 0, route_id: bool = True, backend: str = "graph",
                    frame_stride: int = 1, log=print) -> Path:
    """Measure, project and print; writes and returns ``OUT/plan.json``."""
    from edge.evaluate.pipeline import method_status

    live = [r for r in rows if not method_status(r.method, backend)]
    if not live or not passes:
        raise_empty(rows, passes)
    t0 = time.perf_counter()
    gflops = sgemm_gflops()
    rates = measure_rates(passes, live, preset, backend, log, frame_stride)
    probe_s = time.perf_counter() - t0
    tasks = count_tasks(passes, live, preset, route_id, frame_stride, backend)
    workers = tuple(sorted({*WORKERS, jobs}))
    proj = project(tasks, rates, workers)
    routes = sorted({p.route for p in passes})
    frames = sum(-(-p.n_frames // frame_stride) for p in passes)
    log(f"edge evaluate plan: {len(passes)} passes of {len(routes)} route(s), {frames} frames "
        f"evaluated (stride {frame_stride}), {len(live)} rows, HA-{preset.k_ha} / "
        f"VLAD-{preset.k_vlad} on {preset.frames_per_pass} x {preset.descriptors_per_frame}")
    log(f"  measured on this machine in {probe_s:.0f} s, one thread; core sgemm {gflops:.1f} "
        "GFLOPS (a core of another speed: scale by the ratio of its rate)")
    head = f"  {'stage':<13}{'tasks':>7}{'mean task':>11}{'longest':>10}{'CPU':>10}"
    log(head + "".join(f"{f'{w} worker' + ('s' if w > 1 else ''):>13}" for w in workers))
    for stage, s in proj["stages"].items():
        log(f"  {stage:<13}{s['tasks']:>7}{_hours(s['task_s_mean']):>11}"
            f"{_hours(s['task_s_max']):>10}{_hours(s['cpu_s']):>10}"
            + "".join(f"{_hours(s['wall_s'][str(w)]):>13}" for w in workers))
    log(f"  {'total':<13}{len(tasks):>7}{'':>11}{'':>10}{_hours(proj['cpu_s']):>10}"
        + "".join(f"{_hours(proj['wall_s'][str(w)]):>13}" for w in workers))
    measured = _ledger_lines(Path(out) / "cache" / "costs.jsonl")
    for line in measured:
        log(line)
    log("  cut it down with --routes, --methods, --frame-stride (or smaller --k-ha / --k-vlad)")
    plan = {"passes": len(passes), "routes": routes, "frames": frames,
            "frame_stride": frame_stride, "rows": [r.label for r in live],
            "preset": preset.__dict__, "jobs": jobs, "sgemm_gflops": gflops,
            "probe_s": probe_s, "rates_cpu_s_per_unit": rates, "projection": proj,
            "seed": seed}
    return cache.save_json(Path(out) / "plan.json", plan)


def _ledger_lines(path: Path) -> list[str]:
    """What the tasks of earlier runs in this cache really cost (its ledger), per kind."""
    from edge.batch.engine import read_ledger

    costs = read_ledger(path)
    if not costs:
        return []
    by_kind: dict[str, list[float]] = defaultdict(list)
    for c in costs:
        by_kind[c.kind].append(c.cpu_s)
    lines = [f"  measured by earlier runs in this cache ({path}):"]
    for kind, cpu in by_kind.items():
        lines.append(f"  {kind:<13}{len(cpu):>7}{_hours(float(np.mean(cpu))):>11}"
                     f"{_hours(max(cpu)):>10}{_hours(sum(cpu)):>10}")
    return lines


def raise_empty(rows: list[Row], passes: list[PassInfo]) -> None:
    """Refuse a plan of nothing."""
    from edge.errors import EvaluationError

    what = "no passes" if not passes else "no row whose descriptor runs in this build"
    raise EvaluationError(f"nothing to plan: {what} ({len(rows)} rows asked for)")
