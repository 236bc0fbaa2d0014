"""Graph benchmark: per method, reference versus ONNX graph speed, FLOPs and memory.

``run(work)`` measures, for every descriptor method whose graph module
``edge/graphs/desc_<name>.py`` exists (missing ones get a line saying so):

- ``ref ms``: the NumPy reference ``describe`` of one window (median of a few runs);
- ``desc ms``: the descriptor graph alone, onnxruntime, 1 thread;
- ``enc ms 1t / 2t``: the whole frames-to-encoding graph (HA-4000, or "none"
  for LW_COLOR) with 1 and 2 intra-op threads; ``vlad ms``: VLAD-256, 1 thread;
- ``desc/frame`` and ``D``; ``GFLOP``: floating-point operations per frame of
  the HA-4000 graph, counted from the graph (Conv, MatMul, Gemm as 2 x MACs,
  element-wise and reduction ops one per element, shapes from
  ``onnx.shape_inference``);
- ``RSS MB``: peak resident memory (``VmHWM``, else ``getrusage`` max RSS) of a fresh process
  that loads the HA-4000 model with the device runtime and encodes 5 windows,
  and, for comparison, of a process that only imports NumPy and onnxruntime.

Then the HA-4000 and VLAD-256 assignment alone (2275 x 136 descriptors, the
SF_GABOR shape), the time of k-means training at K = 256 and 400, and, where
VLFeat's shared library is installed, dense SIFT against VLFeat's ``vl_dsift``.  Vocabularies are random (speed does not depend on the
words); frames are smoothed noise.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from edge.atomic import write_text

METHODS = ("sf_gabor", "dsift", "st_gabor", "st_gauss", "hog3d", "lw_color")
HA_K, VLAD_K = 4000, 256
_ELEMENTWISE = {"Add", "Sub", "Mul", "Div", "Relu", "Max", "Min", "Sqrt", "Pow", "Abs", "Neg",
                "Exp", "Log", "Sign", "Cos", "Sin", "Atan", "Acos", "Greater", "Less", "Where",
                "Clip", "Floor", "Round", "Cast", "Equal", "Not", "And", "Or", "Sigmoid", "Tanh"}


def _numel(shape) -> int:
    if shape is None or any(not isinstance(d, int) or d < 0 for d in shape):
        return 0
    return int(np.prod(shape, dtype=np.int64)) if shape else 1


def count_flops(model, dims: dict[str, int] | None = None) -> dict[str, int]:
    """Floating-point operations per run of ``model``, by operator type.

    Conv: ``2 * out_elements * (C_in / group) * prod(kernel)``; MatMul:
    ``2 * out_elements * K``; Gemm: ``2 * M * N * K``; element-wise ops and
    reductions: one per output (element-wise) or input (reduce) element.
    Unknown shapes count as zero; ``dims`` gives symbolic input dimensions
    values (e.g. ``{"N": 2275}``).
    """
    import onnx
    from onnx import shape_inference

    if dims:
        model = onnx.ModelProto.FromString(model.SerializeToString())
        for vi in model.graph.input:
            for d in vi.type.tensor_type.shape.dim:
                if d.dim_param in dims:
                    d.dim_value = int(dims[d.dim_param])
    inferred = shape_inference.infer_shapes(model, data_prop=True)
    shapes = {}
    for vi in list(inferred.graph.value_info) + list(inferred.graph.input) + list(inferred.graph.output):
        dims = vi.type.tensor_type.shape.dim
        shapes[vi.name] = [d.dim_value if d.HasField("dim_value") else None for d in dims]
    for init in inferred.graph.initializer:
        shapes[init.name] = list(init.dims)
    out: dict[str, int] = {}
    for node in inferred.graph.node:
        o = shapes.get(node.output[0]) if node.output else None
        ins = [shapes.get(i) for i in node.input]
        n = 0
        if node.op_type == "Conv" and o and ins[1]:
            # the weights' second dimension is already C_in / group
            n = 2 * _numel(o) * (ins[1][1] if ins[1][1] else 0) * _numel(ins[1][2:])
        elif node.op_type == "MatMul" and o and ins[0]:
            n = 2 * _numel(o) * (ins[0][-1] or 0)
        elif node.op_type == "Gemm" and o and ins[0]:
            trans_a = next((a.i for a in node.attribute if a.name == "transA"), 0)
            n = 2 * _numel(o) * (ins[0][0] if trans_a else ins[0][-1])
        elif node.op_type in _ELEMENTWISE:
            n = _numel(o)
        elif node.op_type.startswith("Reduce") or node.op_type in ("ArgMax", "ScatterElements"):
            n = _numel(ins[0]) if node.op_type != "ScatterElements" else _numel(ins[2])
        if n:
            out[node.op_type] = out.get(node.op_type, 0) + int(n)
    return out


def _median_ms(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000.0 * float(np.median(times))


def _frames(n: int, seed: int = 0) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (n, 24, 42, 3), dtype=np.uint8)
    return np.stack([cv2.resize(s, (208, 117), interpolation=cv2.INTER_CUBIC) for s in small])


_RSS_CODE = """
import resource, sys
import numpy as np
import onnxruntime
if len(sys.argv) > 1:
    from edge.graphs.runtime import load_encoder
    enc = load_encoder(sys.argv[1], threads=1)
    frames = np.zeros((enc.window, 117, 208, 3), np.uint8)
    for _ in range(5):
        enc.encode(frames)
# VmHWM is this process's own peak; ru_maxrss keeps the parent's peak across exec on Linux.
try:
    hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]
except (OSError, IndexError):
    hwm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(hwm)
"""


def peak_rss_mb(model_path: Path | None) -> float:
    """Peak RSS (MB) of a fresh process loading ``model_path`` and encoding 5 windows."""
    argv = [sys.executable, "-c", _RSS_CODE] + ([str(model_path)] if model_path else [])
    out = subprocess.run(argv, capture_output=True, text=True, check=True)
    return int(out.stdout.strip().splitlines()[-1]) / 1024.0


def _bench_method(method: str, work: Path, frames: np.ndarray, rng) -> dict:
    from edge.descriptors import get_method
    from edge.graphs.build import build_model, descriptor_graph, save_model
    from edge.graphs.runtime import make_session
    from edge.vocab import Vocabulary

    ref = get_method(method)
    window = frames[: ref.WINDOW]
    row = {"method": method, "window": ref.WINDOW}
    reps_ref = 3 if method in ("sf_gabor", "st_gabor", "st_gauss") else 5
    row["ref_ms"] = _median_ms(lambda: ref.describe(window), reps_ref)
    desc = descriptor_graph(method)
    s_desc = make_session(desc.SerializeToString(), threads=1)
    d = s_desc.run(None, {"frames": window})[0]
    row["n"], row["dim"] = d.shape
    row["desc_ms"] = _median_ms(lambda: s_desc.run(None, {"frames": window}), 7)
    if method == "lw_color":
        model, vlad = build_model(method, "none"), None
    else:
        words = np.abs(rng.standard_normal((HA_K, ref.DIM))).astype(np.float32)
        model = build_model(method, "ha", Vocabulary(words, method, ["bench"], "bench"))
        vlad = build_model(method, "vlad", Vocabulary(words[:VLAD_K], method, ["bench"], "bench"))
    path = work / f"{method}_{'none' if vlad is None else 'ha'}.onnx"
    save_model(model, path)
    data = model.SerializeToString()
    for threads in (1, 2):
        s = make_session(data, threads=threads)
        row[f"enc_ms_{threads}t"] = _median_ms(lambda s=s: s.run(None, {"frames": window}), 7)
    if vlad is not None:
        s = make_session(vlad.SerializeToString(), threads=1)
        row["vlad_ms"] = _median_ms(lambda: s.run(None, {"frames": window}), 7)
    flops = count_flops(model)
    row["gflop"] = sum(flops.values()) / 1e9
    row["flops_by_op"] = dict(sorted(flops.items(), key=lambda kv: -kv[1])[:4])
    row["rss_mb"] = peak_rss_mb(path)
    return row


def _fmt(v, spec=".1f") -> str:
    return "-" if v is None else format(v, spec)


def run(work: Path) -> None:
    """Measure and print the table (see the module docstring)."""
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    frames = _frames(21)
    rows = []
    print(f"{'method':9} {'W':>2} {'desc/frame':>10} {'D':>4} {'ref ms':>8} {'desc ms':>8} "
          f"{'enc ms 1t':>9} {'enc ms 2t':>9} {'vlad ms':>8} {'GFLOP':>6} {'RSS MB':>7}", flush=True)
    for method in METHODS:
        if importlib.util.find_spec(f"edge.graphs.desc_{method}") is None:
            print(f"{method:9} skipped: edge/graphs/desc_{method}.py is not in this checkout", flush=True)
            continue
        try:
            r = _bench_method(method, work, frames, rng)
        except Exception as exc:  # a benchmark reports a broken method and goes on
            print(f"{method:9} failed: {type(exc).__name__}: {exc}", flush=True)
            continue
        rows.append(r)
        print(f"{method:9} {r['window']:>2} {r['n']:>10} {r['dim']:>4} {r['ref_ms']:>8.1f} "
              f"{r['desc_ms']:>8.1f} {r['enc_ms_1t']:>9.1f} {r['enc_ms_2t']:>9.1f} "
              f"{_fmt(r.get('vlad_ms')):>8} {r['gflop']:>6.2f} {r['rss_mb']:>7.0f}", flush=True)
    print(f"(enc = descriptor graph + HA-{HA_K}, or 'none' for lw_color; vlad = VLAD-{VLAD_K}; "
          f"RSS of a process importing only numpy + onnxruntime: {peak_rss_mb(None):.0f} MB)")
    for r in rows:
        ops = ", ".join(f"{k} {v / 1e9:.2f}" for k, v in r["flops_by_op"].items())
        print(f"  {r['method']}: GFLOP by op: {ops}")

    # The assignment stage alone, at the SF_GABOR shape: the yardstick's 100 ms.
    from edge.graphs.encoders import ha_model, vlad_model
    from edge.graphs.runtime import make_session

    desc = np.abs(rng.standard_normal((2275, 136))).astype(np.float32)
    words = rng.standard_normal((HA_K, 136)).astype(np.float32)
    for name, model in ((f"HA-{HA_K}", ha_model(words)), (f"VLAD-{VLAD_K}", vlad_model(words[:VLAD_K]))):
        for threads in (1, 2):
            s = make_session(model.SerializeToString(), threads=threads)
            ms = _median_ms(lambda s=s: s.run(None, {"descriptors": desc}), 9)
            print(f"{name} assignment of 2275 x 136 descriptors, {threads} thread(s): {ms:.1f} ms "
                  f"({sum(count_flops(model, {'N': 2275}).values()) / 1e9:.2f} GFLOP)")

    # Vocabulary training cost (edge.vocab.fit.kmeans: random init, 20 Lloyd iterations).
    from edge.vocab.fit import kmeans

    samples = np.abs(rng.standard_normal((40_000, 136))).astype(np.float32)
    samples /= np.linalg.norm(samples, axis=1, keepdims=True)
    for k in (256, 400):
        t = time.perf_counter()
        _, facts = kmeans(samples, k, seed=0, threads=1)
        print(f"k-means K={k} on 40,000 x 136 samples, 1 thread: {time.perf_counter() - t:.1f} s "
              f"({facts['n_iter']} iterations)")

    # Dense SIFT against VLFeat, where its library is installed.
    try:
        from edge.descriptors import vlfeat_ref
    except ImportError:
        vlfeat_ref = None
    if vlfeat_ref is None or not vlfeat_ref.available():
        print("dense SIFT vs VLFeat: skipped (VLFeat's libvl not found; Debian package libvlfeat1)")
    else:
        from edge.frames import to_grey

        grey = to_grey(frames[0])
        ms = _median_ms(lambda: vlfeat_ref.dsift(grey, step=3, bin_size=3, smooth=1.2), 9)
        ours = next((r for r in rows if r["method"] == "dsift"), None)
        extra = (f"; edge reference {ours['ref_ms']:.1f} ms, graph {ours['desc_ms']:.1f} ms"
                 if ours else "")
        print(f"dense SIFT, VLFeat vl_dsift (Gaussian window, smoothing 1.2): {ms:.1f} ms/frame{extra}")
    write_text(work / "bench_graphs.json", json.dumps(rows, indent=2))
