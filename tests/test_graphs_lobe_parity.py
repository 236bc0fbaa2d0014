"""The SF_GABOR / ST_GABOR / ST_GAUSS graphs equal their NumPy references.

Maximum absolute differences and timings are printed (run with ``-s``), not
asserted on timing.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from edge.descriptors import get_method  # noqa: E402
from edge.descriptors.lobes import grid_shape  # noqa: E402
from edge.descriptors.temporal import pad_window  # noqa: E402

TOL = 1e-4
METHODS = ("sf_gabor", "st_gabor", "st_gauss")
_MODELS: dict = {}


def _graph_module(name):
    import importlib

    return importlib.import_module(f"edge.graphs.desc_{name}")


def _model(name, **params):
    key = (name, tuple(sorted(params.items())))
    if key not in _MODELS:
        _MODELS[key] = _graph_module(name).build(**params)
    return _MODELS[key]


def _session(model, threads=1, level=None):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    if level is not None:
        opts.graph_optimization_level = level
    return ort.InferenceSession(model.SerializeToString(), opts,
                                providers=["CPUExecutionProvider"])


def _run(model, frames, threads=1):
    return _session(model, threads).run(["descriptors"], {"frames": frames})[0]


def _synthetic(kind: str, window: int, seed: int = 0) -> np.ndarray:
    """Synthetic ``(window, 117, 208, 3) uint8`` clips of a few kinds."""
    import cv2

    rng = np.random.default_rng(seed)
    if kind == "noise":
        return rng.integers(0, 256, (window, 117, 208, 3), dtype=np.uint8)
    if kind == "constant":
        return np.full((window, 117, 208, 3), 93, np.uint8)
    # a smooth textured scene drifting right by one pixel per frame, with a flicker
    base = cv2.GaussianBlur(rng.random((117, 260, 3)), (0, 0), 2.0)
    base = (base - base.min()) / np.ptp(base)
    yy, xx = np.mgrid[0:117, 0:260]
    base += 0.3 * (np.sin(xx / 5.0 + yy / 9.0) > 0)[..., None]
    clip = []
    for t in range(window):
        img = base[:, t:t + 208] * (200 + 10 * np.sin(t)) + 20
        clip.append(np.clip(img, 0, 255).astype(np.uint8))
    return np.stack(clip)


def _nordland(shared_data, window: int, start: int = 100) -> np.ndarray:
    import cv2

    from edge.frames import to_thumbnail

    folder = shared_data / "nordland" / "summer"
    files = sorted(folder.glob("images-*.png"))[start:start + window]
    if len(files) < window:
        pytest.skip(f"fewer than {window} Nordland frames in {folder}")
    return np.stack([to_thumbnail(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB))
                     for f in files])


def _compare(name, frames, **params):
    ref = get_method(name).describe(frames, **params)
    out = _run(_model(name, **params), frames)
    assert out.shape == ref.shape and out.dtype == np.float32
    diff = float(np.abs(out - ref).max())
    print(f"\n{name} {params or 'defaults'}: max |graph - reference| = {diff:.2e}")
    assert diff < TOL
    return ref, out


@pytest.mark.parametrize("name", METHODS)
@pytest.mark.parametrize("kind", ["noise", "scene"])
def test_graph_equals_reference_on_synthetic_frames(name, kind):
    mod = get_method(name)
    ref, out = _compare(name, _synthetic(kind, mod.WINDOW))
    rows, cols = grid_shape(117, 208, 6 if name == "sf_gabor" else 9)
    assert out.shape == (rows * cols, mod.DIM)
    norms = np.linalg.norm(out, axis=1)
    assert np.all((np.abs(norms - 1) < 1e-5) | (norms == 0))
    assert (norms > 0).mean() > 0.99


@pytest.mark.parametrize("name", METHODS)
def test_graph_without_onnxruntime_optimisations(name):
    """The graph as written (no fusions, no blocked layouts) is already the reference."""
    frames = _synthetic("scene", get_method(name).WINDOW, seed=2)
    ref = get_method(name).describe(frames)
    sess = _session(_model(name), level=ort.GraphOptimizationLevel.ORT_DISABLE_ALL)
    out = sess.run(["descriptors"], {"frames": frames})[0]
    diff = float(np.abs(out - ref).max())
    print(f"\n{name} unoptimised: max |graph - reference| = {diff:.2e}")
    assert diff < TOL


@pytest.mark.parametrize("name", METHODS)
def test_graph_on_constant_frames_gives_zeros(name):
    mod = get_method(name)
    frames = _synthetic("constant", mod.WINDOW)
    assert not _run(_model(name), frames).any()
    assert not mod.describe(frames).any()


@pytest.mark.parametrize("name", METHODS)
def test_graph_equals_reference_on_real_frames(name, shared_data):
    mod = get_method(name)
    ref, out = _compare(name, _nordland(shared_data, mod.WINDOW))
    assert (np.linalg.norm(out, axis=1) > 0).mean() > 0.9


@pytest.mark.parametrize(
    "name, params",
    [
        ("sf_gabor", {"border": 2, "stride": 4}),  # pooling folds past the frame
        ("sf_gabor", {"lobe_form": "paper", "eps": 0.5}),
        ("st_gabor", {"border": 3, "undefined_azimuth": "bin0"}),
        ("st_gauss", {"border": 1, "stride": 5}),
    ],
)
def test_graph_equals_reference_with_other_parameters(name, params):
    mod = get_method(name)
    frames = _synthetic("scene", mod.WINDOW, seed=5)
    ref, out = _compare(name, frames, **params)
    assert len(mod.grid_points(117, 208, **params)) == out.shape[0]


def test_st_gabor_graph_where_the_azimuth_is_undefined():
    """Flat blocks that flicker: gx = gy = 0 exactly but gt != 0, in both modes."""
    t = np.arange(19)[:, None, None]
    blocks = (np.arange(208)[None, None, :] // 40 + np.arange(117)[None, :, None] // 30) % 3
    grey = np.round(60 + 40 * blocks + 15 * np.sin(t * (1 + blocks))).astype(np.uint8)
    frames = np.repeat(grey[..., None], 3, axis=3)
    zero, _ = _compare("st_gabor", frames, undefined_azimuth="zero")
    bin0, _ = _compare("st_gabor", frames, undefined_azimuth="bin0")
    assert np.abs(zero - bin0).max() > 0.1  # the clip does exercise the undefined case


@settings(max_examples=6, deadline=None)
@given(name=st.sampled_from(METHODS), height=st.integers(14, 40), width=st.integers(14, 40),
       border=st.integers(0, 9), stride=st.integers(1, 5), seed=st.integers(0, 2**16))
def test_graph_equals_reference_on_any_small_frame(name, height, width, border, stride, seed):
    """Every frame size, border and stride: the symmetric folds of the graph match."""
    from edge.errors import ConfigError

    mod = get_method(name)
    try:
        n = len(mod.grid_points(height, width, border=border, stride=stride))
    except ConfigError:
        return  # no grid point fits: both refuse
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, 256, (mod.WINDOW, height, width, 3), dtype=np.uint8)
    model = _graph_module(name).build(height, width, border=border, stride=stride)
    out = _run(model, frames)
    ref = mod.describe(frames, border=border, stride=stride)
    assert out.shape == ref.shape == (n, mod.DIM)
    assert float(np.abs(out - ref).max()) < TOL


@pytest.mark.parametrize("name", METHODS)
def test_graph_at_the_ends_of_a_pass(name):
    """A window padded at the first frame of a pass encodes the same way in both."""
    mod = get_method(name)
    clip = _synthetic("scene", 12, seed=3)
    _compare(name, pad_window(clip, 0, mod.WINDOW))


@pytest.mark.parametrize("name", METHODS)
def test_graph_interface_and_metadata(name):
    mod = get_method(name)
    model = _model(name)
    onnx.checker.check_model(model)
    assert model.opset_import[0].version == 17
    assert not any(t.data_location == onnx.TensorProto.EXTERNAL for t in model.graph.initializer)
    assert {n.domain for n in model.graph.node} <= {""}
    (inp,) = model.graph.input
    assert inp.name == "frames" and inp.type.tensor_type.elem_type == onnx.TensorProto.UINT8
    assert [d.dim_value for d in inp.type.tensor_type.shape.dim] == [mod.WINDOW, 117, 208, 3]
    (out,) = model.graph.output
    n = len(mod.grid_points())
    assert [d.dim_value for d in out.type.tensor_type.shape.dim] == [n, mod.DIM]
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["method"] == name and int(meta["dim"]) == mod.DIM
    assert int(meta["window"]) == mod.WINDOW
    assert json.loads(meta["grid"])[0] * json.loads(meta["grid"])[1] == n
    params = json.loads(meta["params"])
    assert params["stride"] == 3
    frames = _synthetic("scene", mod.WINDOW)
    np.testing.assert_array_equal(mod.describe(frames, **params), mod.describe(frames))


def test_graph_rejects_bad_parameters():
    from edge.errors import ConfigError

    for name in METHODS:
        with pytest.raises(ConfigError, match="stride 0"):
            _graph_module(name).build(stride=0)
        with pytest.raises(ConfigError, match="eps -1"):
            _graph_module(name).build(eps=-1)
        with pytest.raises(ConfigError, match="'cubic'"):
            _graph_module(name).build(lobe_form="cubic")
    with pytest.raises(ConfigError, match="undefined_azimuth"):
        _graph_module("st_gabor").build(undefined_azimuth="nan")


@pytest.mark.parametrize("name", METHODS)
def test_print_timing(name):
    """ms per frame of the reference and of the graph at 1 and 2 threads (printed only)."""
    mod = get_method(name)
    frames = _synthetic("scene", mod.WINDOW, seed=1)
    mod.describe(frames)
    t = time.perf_counter()
    mod.describe(frames)
    ref_ms = (time.perf_counter() - t) * 1e3
    line = [f"{name}: reference {ref_ms:.1f} ms"]
    for threads in (1, 2):
        s = _session(_model(name), threads)
        s.run(None, {"frames": frames})
        t = time.perf_counter()
        for _ in range(5):
            s.run(None, {"frames": frames})
        line.append(f"graph {threads} thread(s) {(time.perf_counter() - t) / 5 * 1e3:.1f} ms")
    print("\n" + ", ".join(line))


@pytest.mark.parametrize("indices", [
    [0, 0, 1, 2, 3, 4, 5, 6, 6, 5],        # a symmetric fold at both ends
    [2, 1, 0, 0, 1, 2, 3, 4, 5, 6, 6],     # a descending run down to index 0
    [3, 4, 5, 6],                          # one run: a plain Slice
    [6, 5, 4, 3, 2, 1, 0],                 # the axis reversed
    [0, 2, 4, 6, 1, 3, 5, 0],              # too many runs: a Gather
])
def test_take_cuts_folds_into_slices_and_equals_numpy(indices):
    from onnx import TensorProto

    from edge.graphs.builder import GraphBuilder
    from edge.graphs.lobe_ops import MAX_FOLD_RUNS, runs, take

    idx = np.array(indices)
    parts = runs(idx)
    assert np.array_equal(np.concatenate([np.arange(a, b + s, s) for a, b, s in parts]), idx)
    g = GraphBuilder("take")
    x = g.input("x", TensorProto.FLOAT, [3, 7, 7])
    g.output(take(g, x, 2, idx), "y", TensorProto.FLOAT, [3, 7, len(idx)])
    model = g.model()
    ops = {n.op_type for n in model.graph.node}
    assert ("Gather" in ops) == (len(parts) > MAX_FOLD_RUNS)
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    a = np.random.default_rng(0).random((3, 7, 7)).astype(np.float32)
    assert np.array_equal(sess.run(None, {"x": a})[0], a[:, :, idx])
