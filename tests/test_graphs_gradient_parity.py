"""ONNX graphs of the gradient descriptors equal their NumPy references.

For dense SIFT, HOG3D and LW_COLOR: the output-shape formula, unit norms, the
model's metadata, and the maximum absolute difference to
``edge.descriptors.<name>.describe`` on synthetic and real frames.  A slow test
prints timings (reference, graph with 1 and 2 threads, VLFeat's dsift).
"""

from __future__ import annotations

import importlib
import json
import time

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")

METHODS = ["dsift", "hog3d", "lw_color"]
#: Largest |graph - reference| accepted per method (float32, different summation orders).
#: Dense SIFT's is looser: the smoothed 0..255 image carries ~1e-5 absolute rounding, which
#: faint patches (a few gradients of ~1e-3 grey levels, three or fewer live bins, where the
#: clamp and the MATLAB cap act) amplify to ~3e-3 on their largest bins.  The per-descriptor
#: correlation and the share of descriptors within 1e-4 below hold every method tightly.
TOLERANCE = {"dsift": 5e-3, "hog3d": 1e-4, "lw_color": 1e-5}


def _available(name):
    importlib.import_module(f"edge.graphs.desc_{name}")
    importlib.import_module(f"edge.descriptors.{name}")


@pytest.fixture(scope="module", params=METHODS)
def method(request):
    name = request.param
    _available(name)
    ref = importlib.import_module(f"edge.descriptors.{name}")
    graph = importlib.import_module(f"edge.graphs.desc_{name}")
    model = graph.build()
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    return name, ref, model, sess


def _synthetic_window(window, seed):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:117, :208]
    out = []
    for t in range(window):
        base = 120 + 80 * np.sin((xx + 3 * t) / 6.0) * np.cos((yy - 2 * t) / 9.0)
        img = np.clip(base[:, :, None] + rng.normal(0, 20, (117, 208, 3)), 0, 255)
        img[10 + t:40 + t, 50:90] = (230, 30, 60)  # a moving coloured block
        out.append(img.astype(np.uint8))
    return np.stack(out)


def _real_window(shared_data, window, start):
    import cv2

    from edge.frames import to_thumbnail

    files = sorted((shared_data / "nordland" / "summer").glob("*.png"))
    if len(files) < start + window:
        pytest.skip(f"not enough Nordland frames under {shared_data / 'nordland'}")
    return np.stack([to_thumbnail(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB))
                     for f in files[start:start + window]])


def _compare(name, ref, sess, frames):
    want = ref.describe(frames)
    got = sess.run(["descriptors"], {"frames": frames})[0]
    n = len(ref.grid_points())
    assert want.shape == got.shape == (n, ref.DIM)
    assert got.dtype == np.float32
    norms = np.linalg.norm(got, axis=1)
    live = norms > 0
    np.testing.assert_allclose(norms[live], 1.0, atol=1e-5)
    err = np.abs(want - got).max(axis=1)
    diff = float(err.max())
    assert diff < TOLERANCE[name], f"{name}: graph differs from reference by {diff:.2e}"
    assert np.mean(err > 1e-4) < 0.01, f"{name}: {np.mean(err > 1e-4):.2%} rows differ by > 1e-4"
    a, b = want - want.mean(1, keepdims=True), got - got.mean(1, keepdims=True)
    denom = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    corr = np.sum(a * b, axis=1)[denom > 0] / denom[denom > 0]
    assert corr.size == 0 or corr.min() > 0.9999, f"{name}: row correlation {corr.min():.6f}"
    return diff


def test_metadata(method):
    name, ref, model, _ = method
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["method"] == name
    assert int(meta["dim"]) == ref.DIM and int(meta["window"]) == ref.WINDOW
    assert isinstance(json.loads(meta["params"]), dict)
    (inp,), (out,) = model.graph.input, model.graph.output
    dims = [d.dim_value for d in inp.type.tensor_type.shape.dim]
    assert inp.name == "frames" and dims == [ref.WINDOW, 117, 208, 3]
    assert out.name == "descriptors"
    ops = {n.op_type for n in model.graph.node}
    assert all(n.domain in ("", "ai.onnx") for n in model.graph.node), ops
    assert not any(init.data_location == 1 for init in model.graph.initializer)  # no external data


@pytest.mark.parametrize("seed", [0, 1])
def test_parity_synthetic(method, seed):
    name, ref, _, sess = method
    _compare(name, ref, sess, _synthetic_window(ref.WINDOW, seed))


def test_parity_real(method, shared_data):
    name, ref, _, sess = method
    for start in (100, 270, 600):
        _compare(name, ref, sess, _real_window(shared_data, ref.WINDOW, start))


def test_parity_flat(method):
    name, ref, _, sess = method
    frames = np.full((ref.WINDOW, 117, 208, 3), 77, np.uint8)
    got = sess.run(["descriptors"], {"frames": frames})[0]
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref.describe(frames), atol=TOLERANCE[name])


def _ms(fn, repeat):
    fn()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat * 1e3


@pytest.mark.slow
def test_print_timings(shared_data):
    """Prints ms per frame (run with ``-s``); asserts nothing about speed."""
    rows = []
    for name in METHODS:
        _available(name)
        ref = importlib.import_module(f"edge.descriptors.{name}")
        model = importlib.import_module(f"edge.graphs.desc_{name}").build().SerializeToString()
        frames = _real_window(shared_data, ref.WINDOW, 300)
        row = [name, _ms(lambda ref=ref, frames=frames: ref.describe(frames), 10)]
        for threads in (1, 2):
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = threads
            sess = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
            row.append(_ms(lambda sess=sess, frames=frames: sess.run(None, {"frames": frames}), 20))
        rows.append(row)
    print("\nmethod      reference ms   graph 1 thread ms   graph 2 threads ms")
    for name, r, g1, g2 in rows:
        print(f"{name:<10} {r:12.1f} {g1:19.1f} {g2:20.1f}")
    from edge.descriptors import vlfeat_ref
    from edge.frames import to_grey

    if vlfeat_ref.available():
        grey = to_grey(_real_window(shared_data, 1, 300)[0])
        gauss = _ms(lambda: vlfeat_ref.dsift(grey), 10)
        flat = _ms(lambda: vlfeat_ref.dsift(grey, flat_window=True), 10)
        print(f"VLFeat dsift (incl. vl_imsmooth): Gaussian window {gauss:.1f} ms, flat {flat:.1f} ms")


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("dsift", {"step": 4, "bin_size": 4, "smooth": None, "clip": None, "matlab_cap": False,
                   "min_mass": 0.0}),
        ("dsift", {"step": 2, "bin_size": 2, "smooth": 0.8, "window_size": 1.5}),
        ("hog3d", {"step": 4, "subblock_size": 1}),
        ("lw_color", {"absolute": True, "normalise_kernels": True}),
    ],
)
def test_parity_other_parameters(name, params):
    _available(name)
    ref = importlib.import_module(f"edge.descriptors.{name}")
    model = importlib.import_module(f"edge.graphs.desc_{name}").build(**params)
    meta = {p.key: p.value for p in model.metadata_props}
    assert all(json.loads(meta["params"])[k] == v for k, v in params.items())
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    frames = _synthetic_window(ref.WINDOW, 3)
    want = ref.describe(frames, **params)
    got = sess.run(["descriptors"], {"frames": frames})[0]
    assert got.shape == want.shape == (len(ref.grid_points(**params)), ref.DIM)
    assert np.abs(want - got).max() < TOLERANCE[name]


@pytest.mark.parametrize("name", METHODS)
def test_graph_rejects_bad_parameters(name):
    from edge.errors import ConfigError

    _available(name)
    graph = importlib.import_module(f"edge.graphs.desc_{name}")
    bad = {"dsift": {"step": 0}, "hog3d": {"subblock_size": -1}, "lw_color": {"absolute": 1}}[name]
    with pytest.raises(ConfigError):
        graph.build(**bad)
