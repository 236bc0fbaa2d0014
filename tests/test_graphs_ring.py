"""Ring models of the space-time methods: each frame's channels once, the same encodings.

The two halves of ST_GABOR, ST_GAUSS and HOG3D (``build_frame``, ``build_window``)
against the whole-window descriptor graph and the NumPy reference; the ring
model (``edge.graphs.ring_build``) through ``StreamEncoder``, ``encode_frames``
and ``encode_pass`` against the whole-window model (``ring=False``) on streams
of frames, their mirrored or replicated start and end included; and the
model's description.  Maximum absolute differences are printed (``-s``).
"""

from __future__ import annotations

import importlib
import json

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")

from test_graphs_lobe_parity import _synthetic  # noqa: E402

from edge.descriptors import get_method  # noqa: E402
from edge.graphs.build import build_model, save_model  # noqa: E402
from edge.graphs.runtime import load_encoder  # noqa: E402
from edge.graphs.stream import StreamEncoder, encode_frames, encode_pass  # noqa: E402
from edge.vocab import Vocabulary  # noqa: E402

METHODS = ("st_gabor", "st_gauss", "hog3d")
#: |ring - whole-window| on unit-norm descriptors and encodings (float32, other summation order).
TOL = 1e-5
#: |graph - reference|, as the parity tests of the whole-window graphs.
REF_TOL = 1e-4


def _session(model):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])


def _stream(n: int, seed: int = 0) -> np.ndarray:
    """``(n, 117, 208, 3) uint8``: a drifting, flickering scene (the lobe parity tests')."""
    return _synthetic("scene", n, seed=seed) if n <= 40 else np.concatenate(
        [_synthetic("scene", 40, seed=seed), _synthetic("scene", n - 40, seed=seed + 1)])


@pytest.mark.parametrize("name", METHODS)
def test_halves_equal_the_whole_window_graph_and_the_reference(name):
    mod, gm = get_method(name), importlib.import_module(f"edge.graphs.desc_{name}")
    frames = _synthetic("scene", mod.WINDOW, seed=2)
    span = gm.FRAME_SPAN
    maps = mod.WINDOW - span + 1
    frame, window = _session(gm.build_frame()), _session(gm.build_window())
    channels = np.stack([frame.run(None, {"frames": frames[j:j + span]})[0] for j in range(maps)])
    # the ring in any slot order: slots[j, s] = 1 where position j's map is kept
    order = np.random.default_rng(1).permutation(maps)
    slots = np.zeros((maps, maps), np.float32)
    slots[order, np.arange(maps)] = 1
    ring = window.run(None, {"ring": channels[order], "slots": slots})[0]
    whole = _session(gm.build()).run(None, {"frames": frames})[0]
    ref = mod.describe(frames)
    d_whole, d_ref = float(np.abs(ring - whole).max()), float(np.abs(ring - ref).max())
    print(f"\n{name}: max |ring - whole| = {d_whole:.2e}, max |ring - reference| = {d_ref:.2e}")
    assert ring.shape == whole.shape == ref.shape
    assert d_whole < TOL and d_ref < REF_TOL


@pytest.mark.parametrize("name", METHODS)
def test_halves_equal_the_reference_on_real_frames(name, shared_data):
    from test_graphs_lobe_parity import _nordland

    mod, gm = get_method(name), importlib.import_module(f"edge.graphs.desc_{name}")
    frames = _nordland(shared_data, mod.WINDOW)
    span = gm.FRAME_SPAN
    maps = mod.WINDOW - span + 1
    frame = _session(gm.build_frame())
    ring = np.stack([frame.run(None, {"frames": frames[j:j + span]})[0] for j in range(maps)])
    out = _session(gm.build_window()).run(None, {"ring": ring, "slots": np.eye(maps, dtype=np.float32)})[0]
    diff = float(np.abs(out - mod.describe(frames)).max())
    print(f"\n{name} on Nordland frames: max |ring - reference| = {diff:.2e}")
    assert diff < REF_TOL and (np.linalg.norm(out, axis=1) > 0).mean() > 0.9


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """Per method: the whole-window and the ring VLAD-16 encoders (random words)."""
    root = tmp_path_factory.mktemp("ring")
    out = {}
    for name in METHODS:
        rng = np.random.default_rng(0)
        words = np.abs(rng.standard_normal((16, get_method(name).DIM))).astype(np.float32)
        vocab = Vocabulary(words, name, ["C1_P01"], "C1")
        pair = []
        for ring in (False, True):
            path = root / f"{name}_{'ring' if ring else 'whole'}.onnx"
            save_model(build_model(name, "vlad", vocab, ring=ring), path)
            pair.append(load_encoder(path))
        out[name] = tuple(pair)
    return out


def _pushed(stream, frames):
    got = []
    for f in frames:
        got += stream.push(f)
    return got + stream.flush()


class _Reader:
    """A pass reader's two methods encode_pass needs."""

    def __init__(self, frames) -> None:
        self.frames = frames

    def __len__(self) -> int:
        return len(self.frames)

    def thumbnails(self, indices):
        return self.frames[np.asarray(indices)]


@pytest.mark.parametrize("name", METHODS)
def test_ring_stream_equals_the_whole_window_model(name, models):
    whole, ring = models[name]
    w = ring.window
    frames = _stream(w + 6, seed=3)  # start padding, frames inside, end padding
    want = encode_frames(whole, frames, show_progress=False)
    stream = StreamEncoder(ring)
    got = _pushed(stream, frames)
    assert [i for i, _ in got] == list(range(len(frames)))
    got = np.stack([e for _, e in got])
    offline = encode_frames(ring, frames, show_progress=False)
    chunked = encode_pass(ring, _Reader(frames), chunk=5, show_progress=False)
    diffs = [float(np.abs(x - want).max()) for x in (got, offline, chunked)]
    print(f"\n{name}: max |ring - whole| stream / offline / by chunks = "
          + " / ".join(f"{d:.2e}" for d in diffs))
    assert max(diffs) < TOL
    # and the same stream again after the flush: the ring was reset with the indices
    again = np.stack([e for _, e in _pushed(stream, frames)])
    assert float(np.abs(again - want).max()) < TOL


@pytest.mark.parametrize("name", METHODS)
def test_ring_on_streams_shorter_than_the_window(name, models):
    whole, ring = models[name]
    for n in (1, 2, ring.window // 2 + 1):
        frames = _stream(n, seed=n)
        want = encode_frames(whole, frames, show_progress=False)
        got = np.stack([e for _, e in _pushed(StreamEncoder(ring), frames)])
        assert got.shape == want.shape and float(np.abs(got - want).max()) < TOL


@pytest.mark.parametrize("name", METHODS)
def test_each_pushed_frame_computes_one_channel_map(name, models):
    _, ring = models[name]
    w, maps = ring.window, ring.ring["maps"]
    stream = StreamEncoder(ring)
    frames = _stream(w + 5, seed=4)
    pushed = 0
    while not stream.push(frames[pushed]):  # until the first window is complete
        pushed += 1
    first = stream.ring.computed
    assert first <= maps  # the first window's maps (fewer where padding repeats a map)
    for k, f in enumerate(frames[pushed + 1:], start=1):
        assert len(stream.push(f)) == 1
        assert stream.ring.computed == first + k
    whole_window = ring.encode(frames[:w])  # a window alone computes all its maps
    assert whole_window.shape == (ring.dim,)


@pytest.mark.parametrize("name", METHODS)
def test_ring_model_describes_itself(name, models):
    whole, ring = models[name]
    gm = importlib.import_module(f"edge.graphs.desc_{name}")
    assert whole.ring is None and whole.meta["format"] == "edge-encoder/1"
    assert ring.meta["format"] == "edge-encoder/2"
    assert (ring.window, ring.dim, ring.temporal_pad) == (whole.window, whole.dim, whole.temporal_pad)
    info = ring.ring
    assert info["span"] == gm.FRAME_SPAN and info["maps"] == ring.window - gm.FRAME_SPAN + 1
    manifest = json.loads(ring.path.with_name(ring.path.name + ".json").read_text())
    assert [i["name"] for i in manifest["inputs"]] == ["frames", "ring", "slots"]
    assert [o["name"] for o in manifest["outputs"]] == ["channels", "encoding"]
    assert json.loads(manifest["metadata"]["edge.ring"]) == info
    assert json.loads(manifest["metadata"]["edge.input_shape"]) == [gm.FRAME_SPAN, 117, 208, 3]
    frames = _stream(ring.window, seed=5)
    assert ring.channels(frames[:info["span"]]).shape == tuple(info["channels"])
    assert float(np.abs(ring.encode(frames) - whole.encode(frames)).max()) < TOL


def test_whole_window_models_stay_as_they_were(models):
    """``ring=False`` builds the model of earlier releases, byte for byte the same graph."""
    whole, _ = models["st_gabor"]
    assert "edge.ring" not in dict(whole.session.get_modelmeta().custom_metadata_map)
    assert [i.name for i in whole.session.get_inputs()] == ["frames"]


def test_cells_models_of_space_time_methods_are_ring_models(tmp_path):
    from edge.graphs.cells import build_cells_model
    from edge.vocab.cells import word_cells

    rng = np.random.default_rng(0)
    words = np.abs(rng.standard_normal((64, get_method("hog3d").DIM))).astype(np.float32)
    vocab = Vocabulary(words, "hog3d", ["C1_P01"], "C1")
    cells = word_cells(vocab, 4, seed=0, max_iter=3, spill=1.0)
    save_model(build_cells_model("hog3d", "ha", cells), tmp_path / "fast.onnx")
    save_model(build_model("hog3d", "ha", vocab, ring=False), tmp_path / "flat.onnx")
    fast, flat = load_encoder(tmp_path / "fast.onnx"), load_encoder(tmp_path / "flat.onnx")
    assert fast.ring is not None and fast.encoding == "ha_cells"
    frames = _stream(12, seed=6)
    a = np.stack([e for _, e in _pushed(StreamEncoder(fast), frames)])
    b = encode_frames(flat, frames, show_progress=False)
    assert a.shape == b.shape and np.allclose(a.sum(axis=1), b.sum(axis=1))
    assert np.abs(a - b).sum() <= 0.4 * b.sum()  # cells move some words, not the counts
