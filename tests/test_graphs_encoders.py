"""HA and VLAD graph stages against their NumPy references."""

from __future__ import annotations

import numpy as np
import pytest

from edge.encodings import ha_assign, ha_encode, normalised_words, vlad_assign, vlad_encode
from edge.graphs.encoders import ha_model, vlad_model

ort = pytest.importorskip("onnxruntime")


def _run(model, descriptors, threads=1):
    from edge.graphs.runtime import make_session

    s = make_session(model.SerializeToString(), threads=threads)
    return s.run(None, {"descriptors": descriptors})[0]


def _unit(x):
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(7)
    words = rng.standard_normal((300, 64)).astype(np.float32) * rng.uniform(0.5, 2.0, (300, 1)).astype(np.float32)
    desc = _unit(np.abs(rng.standard_normal((2500, 64))))
    return words, desc


def _clear_margin(scores, margin=1e-4):
    top2 = np.sort(scores, axis=1)[:, -2:]
    return (top2[:, 1] - top2[:, 0]) > margin


def test_ha_histogram_equals_numpy_reference(data):
    words, desc = data
    clear = _clear_margin(desc @ normalised_words(words).T)
    assert clear.mean() > 0.95  # the comparison below is not vacuous
    d = desc[clear]
    out = _run(ha_model(words), d)
    assert out.shape == (300,) and out.dtype == np.float32
    np.testing.assert_array_equal(out, ha_encode(d, words))
    assert out.sum() == len(d)


def test_ha_uses_normalised_words_not_raw_distance():
    # Word 1 is closer in Euclidean distance but word 0 has the larger normalised dot product.
    words = np.array([[10.0, 0.0], [0.3, 0.3]], np.float32)
    d = _unit(np.array([[0.95, 0.31]], np.float32))
    assert ha_assign(d, words)[0] == 0
    assert vlad_assign(d, words)[0] == 1
    np.testing.assert_array_equal(_run(ha_model(words), d), [1.0, 0.0])


def test_vlad_equals_numpy_reference_and_is_unit_norm(data):
    words, desc = data
    w = words[:32]
    clear = _clear_margin(desc @ w.T - 0.5 * (w * w).sum(1))
    d = desc[clear]
    out = _run(vlad_model(w), d)
    assert out.shape == (32 * 64,) and out.dtype == np.float32
    np.testing.assert_allclose(out, vlad_encode(d, w), atol=2e-6)
    assert np.linalg.norm(out) == pytest.approx(1.0, abs=1e-5)


def test_vlad_layout_is_word_major_residual_sums():
    words = np.array([[1.0, 0.0], [0.0, 1.0]], np.float32)
    d = np.array([[0.8, 0.6], [0.6, 0.8], [1.0, 0.0]], np.float32)
    # word 0 gets rows 0 and 2 (residuals (-0.2, 0.6) and (0, 0)), word 1 gets row 1 ((0.6, -0.2))
    expect = np.array([-0.2, 0.6, 0.6, -0.2])
    expect /= np.linalg.norm(expect)
    np.testing.assert_allclose(_run(vlad_model(words), d), expect, atol=1e-6)
    np.testing.assert_allclose(vlad_encode(d, words), expect, atol=1e-6)


def test_vlad_is_deterministic_with_two_threads(data):
    # Guards against scatter kernels that race on repeated indices.
    words, desc = data
    ref = _run(vlad_model(words[:16]), desc, threads=1)
    for _ in range(3):
        np.testing.assert_array_equal(_run(vlad_model(words[:16]), desc, threads=2), ref)


def test_zero_descriptors_are_not_counted_unless_asked(data):
    words, desc = data
    d = desc[:100].copy()
    d[:10] = 0
    h = _run(ha_model(words), d)
    assert h.sum() == 90
    np.testing.assert_array_equal(h, ha_encode(d, words))
    h_all = _run(ha_model(words, count_zero=True), d)
    assert h_all.sum() == 100 and h_all[0] >= 10
    np.testing.assert_array_equal(h_all, ha_encode(d, words, count_zero=True))
    np.testing.assert_allclose(_run(vlad_model(words[:8]), d), vlad_encode(d, words[:8]), atol=2e-6)
    np.testing.assert_allclose(_run(vlad_model(words[:8], count_zero=True), d),
                               vlad_encode(d, words[:8], count_zero=True), atol=2e-6)


def test_no_valid_descriptor_gives_zero_encodings(data):
    words, _ = data
    d = np.zeros((5, 64), np.float32)
    assert not _run(ha_model(words), d).any()
    v = _run(vlad_model(words[:4]), d)
    assert np.all(np.isfinite(v)) and not v.any()


def test_bad_words_are_model_errors():
    from edge.errors import ModelError

    with pytest.raises(ModelError, match="shape"):
        ha_model(np.zeros(10, np.float32))
    with pytest.raises(ModelError, match="NaN"):
        vlad_model(np.full((3, 2), np.nan, np.float32))


def _nordland_thumbs(root, n):
    import cv2

    from edge.frames import THUMB_H, THUMB_W

    files = sorted((root / "nordland" / "summer").glob("images-*.png"))[::40]
    images = [cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB) for f in files]
    images = sorted(images, key=lambda im: -float(im.std()))[:n]  # skip dark tunnel frames
    return [cv2.resize(im, (THUMB_W, THUMB_H), interpolation=cv2.INTER_LINEAR) for im in images]


@pytest.mark.parametrize("method", ["sf_gabor", "dsift"])
def test_ha_graph_agrees_with_reference_on_real_descriptors(method, shared_data):
    """Descriptor graph + HA versus reference describe + NumPy assignment, on real frames."""
    from edge.descriptors import get_method
    from edge.graphs.build import build_model
    from edge.graphs.runtime import make_session
    from edge.vocab import Vocabulary

    ref = get_method(method)
    thumbs = _nordland_thumbs(shared_data, 6)
    descs = [ref.describe(t[None]) for t in thumbs]
    # Words as k-means makes them: averages of real descriptors (here of random groups of 4).
    train = np.concatenate(descs[:3])
    train = train[np.linalg.norm(train, axis=1) > 0]
    groups = np.random.default_rng(0).choice(len(train), size=(200, 4))
    vocab = Vocabulary(train[groups].mean(axis=1), method, ["nordland_summer"], "nordland")
    session = make_session(build_model(method, "ha", vocab).SerializeToString())
    total = agree = 0
    for t, d in zip(thumbs, descs, strict=True):
        h_graph = session.run(None, {"frames": t[None]})[0]
        h_ref = ha_encode(d, vocab.words)
        total += h_ref.sum()
        agree += np.minimum(h_graph, h_ref).sum()  # lower bound on agreeing assignments
    assert total > 5000
    assert agree / total >= 0.999
