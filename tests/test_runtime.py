"""The on-device runtime: session factory, encoder loading, stream and offline encoding."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("onnx")

from test_graphs_artifact import toy_descriptor, toy_vocab  # noqa: E402

from edge.errors import ConfigError, InputDataError, ModelError  # noqa: E402
from edge.graphs.build import build_model, save_model  # noqa: E402
from edge.graphs.runtime import (  # noqa: E402
    StreamEncoder,
    encode_frames,
    encode_pass,
    load_encoder,
    make_session,
)
from edge.graphs.stream import window_indices  # noqa: E402


def _frames(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (n, 117, 208, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def encoders(tmp_path_factory):
    """Saved toy models: window 1 (HA), 3 (VLAD, symmetric), 4 (HA, even window, symmetric),
    5 (none, replicate), "5s" (HA, symmetric)."""
    root = tmp_path_factory.mktemp("models")
    specs = {
        1: ("sf_gabor", "ha", toy_vocab(), {}),
        3: ("st_gabor", "vlad", toy_vocab(6, method="st_gabor"), {}),
        4: ("st_gauss", "ha", toy_vocab(method="st_gauss"), {}),
        5: ("lw_color", "none", None, {"single": True}),
        "5s": ("st_gauss", "ha", toy_vocab(method="st_gauss"), {}),
    }
    paths = {}
    for window, (method, encoding, vocab, kw) in specs.items():
        w = int(str(window).rstrip("s"))
        model = build_model(method, encoding, vocab, descriptor=toy_descriptor(w, seed=w, **kw))
        paths[window] = root / f"{method}_{encoding}.onnx"
        save_model(model, paths[window])
    return paths


def test_encoder_exposes_its_description(encoders):
    enc = load_encoder(encoders[3])
    assert (enc.method, enc.encoding, enc.scoring, enc.window, enc.dim) == (
        "st_gabor", "vlad", "hellinger", 3, 6 * 16)
    assert enc.vocabulary["trained_on"] == ["C1_P01", "C1_P02"]
    out = enc.encode(_frames(3))
    assert out.shape == (96,) and out.dtype == np.float32
    assert np.linalg.norm(out) == pytest.approx(1.0, abs=1e-5)
    assert enc.temporal_pad == "symmetric"
    lw = load_encoder(encoders[5])
    assert (lw.encoding, lw.scoring, lw.dim, lw.vocabulary) == ("none", "euclidean", 16, None)
    assert lw.temporal_pad == "replicate"


def test_encode_rejects_wrong_frames(encoders):
    enc = load_encoder(encoders[3])
    with pytest.raises(InputDataError, match=r"st_gabor encoder takes frames of shape \(3, 117, 208, 3\)"):
        enc.encode(_frames(2))
    with pytest.raises(InputDataError, match="float32"):
        enc.encode(_frames(3).astype(np.float32))
    one = load_encoder(encoders[1])
    np.testing.assert_array_equal(one.encode(_frames(1)[0]), one.encode(_frames(1)))


def test_load_encoder_refuses_a_tampered_model(encoders, tmp_path):
    path = tmp_path / "m.onnx"
    path.write_bytes(encoders[1].read_bytes()[:-1] + b"\x00")
    (tmp_path / "m.onnx.json").write_bytes(encoders[1].with_name(encoders[1].name + ".json").read_bytes())
    with pytest.raises(ModelError, match=r"m\.onnx does not match its manifest"):
        load_encoder(path)


def test_load_encoder_refuses_a_graph_that_is_not_an_encoder(tmp_path):
    path = tmp_path / "plain.onnx"
    save_model(toy_descriptor(), path)
    with pytest.raises(ModelError, match=r"plain\.onnx is not an edge encoder graph"):
        load_encoder(path)


def test_make_session_options_and_errors(encoders):
    data = encoders[1].read_bytes()
    for threads in (1, 2):
        for level in ("disable", "all"):
            s = make_session(data, threads=threads, optimisation=level)
            assert s.get_inputs()[0].name == "frames"
    assert make_session(str(encoders[1]), warmup=False).get_outputs()[0].name == "encoding"
    with pytest.raises(ConfigError, match="threads must be at least 1"):
        make_session(data, threads=0)
    with pytest.raises(ConfigError, match="unknown optimisation level 'max'"):
        make_session(data, optimisation="max")
    with pytest.raises(ModelError, match="onnxruntime cannot load model <model bytes>"):
        make_session(b"not a model")


def test_window_indices_fill_the_ends():
    np.testing.assert_array_equal(window_indices(10, 0, 5, "replicate"), [0, 0, 0, 1, 2])
    np.testing.assert_array_equal(window_indices(10, 9, 5, "replicate"), [7, 8, 9, 9, 9])
    np.testing.assert_array_equal(window_indices(10, 0, 5, "symmetric"), [1, 0, 0, 1, 2])
    np.testing.assert_array_equal(window_indices(10, 4, 4, "replicate"), [2, 3, 4, 5])
    np.testing.assert_array_equal(window_indices(1, 0, 3, "replicate"), [0, 0, 0])
    with pytest.raises(InputDataError, match="outside the pass of 10 frames"):
        window_indices(10, 10, 3)


def _stream(enc, frames):
    stream = StreamEncoder(enc)
    got = []
    for f in frames:
        got += stream.push(f)
    tail = stream.flush()
    return got, tail


@pytest.mark.parametrize("window", [1, 3, 4, 5, "5s"])
@pytest.mark.parametrize("n", [1, 2, 7])
def test_stream_gives_one_encoding_per_frame_equal_to_offline(encoders, window, n):
    enc = load_encoder(encoders[window])
    frames = _frames(n, seed=n)
    got, tail = _stream(enc, frames)
    assert len(tail) == min(n, enc.window - 1 - enc.window // 2)  # only the look-ahead waits for flush
    indices = [i for i, _ in got + tail]
    assert indices == list(range(n))
    offline = encode_frames(enc, frames, show_progress=False)
    assert offline.shape == (n, enc.dim)
    np.testing.assert_array_equal(np.stack([e for _, e in got + tail]), offline)
    # frame 0's window really is the first frame replicated
    np.testing.assert_array_equal(offline[0], enc.encode(frames[window_indices(n, 0, enc.window, enc.temporal_pad)]))


def test_stream_resets_after_flush(encoders):
    enc = load_encoder(encoders[3])
    stream = StreamEncoder(enc)
    frames = _frames(4)
    first = [i for f in frames for i, _ in stream.push(f)] + [i for i, _ in stream.flush()]
    assert stream.pending == 0
    second = [i for f in frames for i, _ in stream.push(f)] + [i for i, _ in stream.flush()]
    assert first == second == [0, 1, 2, 3]
    assert stream.flush() == []


def test_stream_keeps_its_own_copy_of_a_reused_frame_buffer(encoders):
    enc = load_encoder(encoders[3])
    frames = _frames(5, seed=9)
    buffer = np.empty_like(frames[0])
    stream, got = StreamEncoder(enc), []
    for f in frames:
        buffer[...] = f  # a camera refilling one buffer
        got += stream.push(buffer)
    got += stream.flush()
    np.testing.assert_array_equal(np.stack([e for _, e in got]),
                                  encode_frames(enc, frames, show_progress=False))


def test_stream_rejects_non_thumbnails(encoders):
    stream = StreamEncoder(load_encoder(encoders[1]))
    with pytest.raises(InputDataError, match="thumbnails of shape"):
        stream.push(np.zeros((120, 160, 3), np.uint8))
    with pytest.raises(InputDataError, match="thumbnails must be"):
        encode_frames(load_encoder(encoders[1]), np.zeros((2, 117, 208), np.uint8))


def _write_pass(path, frames):
    from edge.passes import PassWriter

    with PassWriter(path, {"route": "C1", "metres_per_tick": 0.1}, durable=False) as w:
        for i, f in enumerate(frames):
            w.add_frame(f, 0.1 * i, 1.7e9 + 0.1 * i)
            w.add_wheel(0.1 * i + 0.05, i)
    return path


@pytest.mark.parametrize("window", [1, 5, "5s"])
def test_encode_pass_equals_encode_frames_across_chunks(encoders, tmp_path, window):
    from edge.passes import open_pass

    frames = _frames(9, seed=3)
    reader = open_pass(_write_pass(tmp_path / "C1_P03.pass", frames))
    enc = load_encoder(encoders[window])
    expect = encode_frames(enc, reader.thumbnails(), show_progress=False)
    np.testing.assert_array_equal(encode_pass(enc, reader, chunk=2, show_progress=False), expect)
    np.testing.assert_array_equal(encode_pass(enc, tmp_path / "C1_P03.pass", show_progress=False), expect)


def test_runtime_imports_neither_onnx_nor_build_libraries():
    code = ("import sys, edge.graphs.runtime, edge.graphs.stream, edge.graphs.artifact, edge.vocab; "
            "bad = [m for m in ('onnx', 'sklearn', 'scipy', 'matplotlib', 'tqdm', 'dask', 'distributed') if m in sys.modules]; "
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_device_path_loads_and_encodes_without_onnx(encoders):
    code = (
        "import sys\n"
        "for m in ('onnx', 'sklearn', 'scipy'): sys.modules[m] = None  # not installed on a device\n"
        "import numpy as np\n"
        "from edge.graphs.runtime import load_encoder, StreamEncoder\n"
        f"enc = load_encoder({str(encoders[3])!r})\n"
        "s = StreamEncoder(enc)\n"
        "frames = np.zeros((4, 117, 208, 3), np.uint8)\n"
        "out = [i for f in frames for i, _ in s.push(f)] + [i for i, _ in s.flush()]\n"
        "print(out, enc.dim)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[0, 1, 2, 3] 96"


class _FrameIdEncoder:
    """Stands in for an Encoder: the 'encoding' is the ids of the window's frames
    (each test frame carries its index in its first pixel)."""

    def __init__(self, window: int, mode: str) -> None:
        self.window, self.dim, self.temporal_pad = window, window, mode

    def encode(self, frames):
        assert frames.shape == (self.window, 117, 208, 3)
        return frames[:, 0, 0, 0].astype(np.float32)


def _id_frames(n):
    frames = np.zeros((n, 117, 208, 3), np.uint8)
    frames[:, 0, 0, 0] = np.arange(n)
    return frames


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 40), window=st.integers(1, 23), mode=st.sampled_from(["replicate", "symmetric"]),
       flush_early=st.booleans())
def test_stream_windows_are_the_pass_rule_at_every_frame(n, window, mode, flush_early):
    enc = _FrameIdEncoder(window, mode)
    frames = _id_frames(n)
    stream = StreamEncoder(enc)
    got = []
    for f in frames:
        got += stream.push(f)
    assert stream.pending == min(n, window - 1 - window // 2)
    got += stream.flush()
    assert [i for i, _ in got] == list(range(n))
    for i, e in got:
        np.testing.assert_array_equal(e, window_indices(n, i, window, mode))
    np.testing.assert_array_equal(encode_frames(enc, frames, show_progress=False),
                                  np.stack([e for _, e in got]))


@pytest.fixture(scope="module")
def synthetic_route(tmp_path_factory):
    from edge.synth import generate

    out = tmp_path_factory.mktemp("synth")
    return generate(out, corridors=1, passes=5, seed=1, scale="mini", jobs=2, lengths=[30.0],
                    show_progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("method, encoding, k", [("dsift", "ha", 64), ("sf_gabor", "ha", 64),
                                                 ("dsift", "vlad", 16)])
def test_held_out_pass_localizes_on_a_synthetic_route(synthetic_route, tmp_path, method, encoding, k):
    """Vocabulary from four passes -> model -> encode all five -> match the held-out one."""
    from edge.errors import ModelError
    from edge.passes import open_pass
    from edge.scoring import score
    from edge.vocab import ensure_not_trained_on, train_vocabulary

    train, query = synthetic_route[:4], synthetic_route[4]
    vocab = train_vocabulary(train, method, k, frames_per_pass=20, descriptors_per_frame=100,
                             show_progress=False)
    save_model(build_model(method, encoding, vocab), tmp_path / "m.onnx")
    enc = load_encoder(tmp_path / "m.onnx")
    q = open_pass(query)
    ensure_not_trained_on(enc, q.meta["pass_id"])
    with pytest.raises(ModelError):
        ensure_not_trained_on(enc, open_pass(train[0]).meta["pass_id"])
    db = [open_pass(p) for p in train]
    qe = encode_pass(enc, q, show_progress=False)
    de = np.concatenate([encode_pass(enc, r, show_progress=False) for r in db])
    qp, dp = q.positions(), np.concatenate([r.positions() for r in db])
    err = np.array([abs(qp[i] - dp[np.argmax(score(enc.scoring, qe[i], de))]) for i in range(len(qe))])
    chance = np.median(np.abs(qp[:, None] - dp[None, :]))
    assert np.median(err) < 0.5 * chance
