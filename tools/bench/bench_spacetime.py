"""Space-time descriptors before and after the ring of per-frame channel maps.

``run(work)`` prints, from one run on this machine with the core's sgemm
rate measured in it (:func:`bench_realtime.sgemm_gflops`):

- per method (ST_GABOR, ST_GAUSS, HOG3D), the descriptor's CPU ms a frame
  (median of ``time.process_time``, one onnxruntime thread, BLAS at one
  thread): **before**, the whole-window graph (``desc_<method>.build``: every
  frame's channels of the window computed again for each encoded frame);
  **after**, one channel map (``build_frame``) plus the window part over the
  ring (``build_window``), what a stream runs a frame;
- GFLOP a run counted from the graphs (``bench_graphs.count_flops``), and the
  frame's cost in sgemm-GFLOP (CPU ms x GFLOPS / 1000), with the frames per
  second it gives a Raspberry Pi 4 core (14.4 GFLOPS: ``14.4 / sgemm-GFLOP``,
  an *estimate*, not a measurement);
- every time is a median of 21 calls, the before and after calls taken in
  turn so that the machine's other jobs weigh on both alike; the sgemm rate
  is measured at the start and at the end and the figures use its mean;
- the stream encoder's whole frame (``StreamEncoder.push`` of the fast model:
  descriptor and 32 word cells of a random 4000-word vocabulary), with the
  whole-window model against the ring model.

Figures go to ``work/bench_spacetime.json``.
"""

from __future__ import annotations

import importlib.util
import json
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
METHODS = ("st_gabor", "st_gauss", "hog3d")
PI4_GFLOPS = 14.4
K = 4000
REPS = 21


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _session(model):
    from edge.graphs.runtime import make_session

    return make_session(model.SerializeToString(), threads=1, warmup=False)


def interleaved(fns, reps: int = REPS) -> list[tuple[float, float]]:
    """``(cpu_ms, wall_ms)`` medians of each of ``fns``, called in turn ``reps`` times
    after one warm-up each, so that the machine's other jobs weigh on all alike."""
    for fn in fns:
        fn()
    cpu, wall = [[] for _ in fns], [[] for _ in fns]
    for _ in range(reps):
        for k, fn in enumerate(fns):
            c, w = time.process_time(), time.perf_counter()
            fn()
            cpu[k].append(time.process_time() - c)
            wall[k].append(time.perf_counter() - w)
    return [(1e3 * float(np.median(c)), 1e3 * float(np.median(w))) for c, w in zip(cpu, wall,
                                                                                 strict=True)]


def descriptor_rows(method: str, frames, rt, bg) -> dict:
    """CPU ms and GFLOP of ``method``'s descriptor a frame, whole window against ring."""
    import importlib

    gm = importlib.import_module(f"edge.graphs.desc_{method}")
    whole, frame, window = gm.build(), gm.build_frame(), gm.build_window()
    w, span = int(gm.ref.WINDOW), int(gm.FRAME_SPAN)
    maps = w - span + 1
    sw, sf, sr = _session(whole), _session(frame), _session(window)
    win = frames[:w]
    ring = np.stack([sf.run(None, {"frames": win[j:j + span]})[0] for j in range(maps)])
    slots = np.eye(maps, dtype=np.float32)
    before, part, pool = interleaved([lambda: sw.run(None, {"frames": win}),
                                      lambda: sf.run(None, {"frames": win[:span]}),
                                      lambda: sr.run(None, {"ring": ring, "slots": slots})])
    gw = sum(bg.count_flops(whole).values()) / 1e9
    gf = sum(bg.count_flops(frame).values()) / 1e9
    gr = sum(bg.count_flops(window, {"S": maps}).values()) / 1e9
    return {"method": method, "window": w, "span": span, "maps": maps,
            "before_cpu": before[0], "before_wall": before[1], "before_gflop": gw,
            "frame_cpu": part[0], "window_cpu": pool[0], "after_cpu": part[0] + pool[0],
            "after_wall": part[1] + pool[1], "after_gflop": gf + gr}


def stream_rows(method: str, frames, rt, work: Path) -> dict:
    """CPU ms of ``StreamEncoder.push`` a frame: the whole-window fast model against the ring."""
    from edge.descriptors import get_method
    from edge.graphs.build import descriptor_graph, save_model
    from edge.graphs.cells import _join, build_cells_model
    from edge.graphs.runtime import load_encoder
    from edge.graphs.stream import StreamEncoder
    from edge.vocab import Vocabulary
    from edge.vocab.cells import FAST_CELLS, FAST_SPILL, word_cells

    rng = np.random.default_rng(0)
    words = np.abs(rng.standard_normal((K, get_method(method).DIM))).astype(np.float32)
    cells = word_cells(Vocabulary(words, method, ["bench"], "bench"), FAST_CELLS, seed=0,
                       max_iter=5, spill=FAST_SPILL)
    paths = {"whole": work / f"{method}_cells_whole.onnx", "ring": work / f"{method}_cells_ring.onnx"}
    save_model(_join(method, cells, False, None, descriptor=descriptor_graph(method)), paths["whole"])
    save_model(build_cells_model(method, "ha", cells), paths["ring"])
    streams = {kind: StreamEncoder(load_encoder(path, threads=1)) for kind, path in paths.items()}
    w = max(s.window for s in streams.values())
    cpu = {kind: [] for kind in streams}
    for i, f in enumerate(frames):
        for kind, stream in streams.items():
            c = time.process_time()
            n = len(stream.push(f))
            if i >= w + 2:  # past the stream's start: one encoding a frame
                assert n == 1
                cpu[kind].append(time.process_time() - c)
    return {f"{kind}_push_cpu": 1e3 * float(np.median(c)) for kind, c in cpu.items()}


def run(work: Path) -> None:
    """Measure and print (module docstring), BLAS limited to one thread."""
    from threadpoolctl import threadpool_limits

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    rt, bg = _module("bench_realtime"), _module("bench_graphs")
    with threadpool_limits(limits=1):
        first = rt._print_core()
        frames = bg._frames(48)
        rows = []
        for method in METHODS:
            row = descriptor_rows(method, frames, rt, bg)
            row.update(stream_rows(method, frames, rt, work))
            rows.append(row)
            print(f"  measured {method}", flush=True)
        last = rt.sgemm_gflops()
    peak = (first + last) / 2
    print(f"core: sgemm {last:.1f} GFLOPS at the end; the figures below use the mean, {peak:.1f}")
    head = (f"{'method':<9} {'path':<27} {'cpu ms':>7} {'wall ms':>8} {'GFLOP':>7} "
            f"{'sgemm-GFLOP':>11} {'Pi 4 fps (estimate)':>19}")
    print("\nspace-time descriptor a frame, one thread: before = whole window, after = ring")
    print(head)
    print("-" * len(head))
    for r in rows:
        for label, cpu, wall, g in (("before: whole window", r["before_cpu"], r["before_wall"],
                                     r["before_gflop"]),
                                    (f"after: 1 map + {r['maps']}-map window", r["after_cpu"],
                                     r["after_wall"], r["after_gflop"])):
            sg = cpu * peak / 1e3
            print(f"{r['method']:<9} {label:<27} {cpu:>7.2f} {wall:>8.2f} {g:>7.3f} {sg:>11.3f} "
                  f"{PI4_GFLOPS / sg:>19.1f}")
        print(f"{'':<9}   of which one map {r['frame_cpu']:.2f} ms (reads {r['span']} frames), "
              f"window part {r['window_cpu']:.2f} ms")
    print("\nstream encoder a frame (StreamEncoder.push, fast model: descriptor + 32 word cells)")
    print(f"{'method':<9} {'whole-window model ms':>22} {'ring model ms':>14} {'ratio':>6}")
    for r in rows:
        print(f"{r['method']:<9} {r['whole_push_cpu']:>22.2f} {r['ring_push_cpu']:>14.2f} "
              f"{r['whole_push_cpu'] / r['ring_push_cpu']:>6.2f}")
    print(f"sgemm-GFLOP = CPU ms x {peak:.1f} GFLOPS / 1000; Pi 4 fps = {PI4_GFLOPS} / sgemm-GFLOP "
          "(estimates by FLOP rate, not measured on a Pi)")
    rt.write_text(work / "bench_spacetime.json", json.dumps(
        {"sgemm_gflops": peak, "sgemm_first_last": [first, last], "pi4_gflops": PI4_GFLOPS, "rows": rows}, indent=2))
