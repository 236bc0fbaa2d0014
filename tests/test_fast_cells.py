"""Word cells of a flat vocabulary: the two-stage search, its graph, its file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.errors import ConfigError, ModelError


def clustered(n=3000, d=12, centres=40, seed=0):
    """Non-negative unit rows around a few directions (like lobe-pooled descriptors)."""
    rng = np.random.default_rng(seed)
    c = np.abs(rng.normal(size=(centres, d)))
    x = c[rng.integers(0, centres, n)] + 0.3 * np.abs(rng.normal(size=(n, d)))
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


@pytest.fixture(scope="module")
def data():
    return {"x": clustered()}


@pytest.fixture(scope="module")
def sf_frames():
    """Real SF_GABOR descriptors of smooth noise frames: ``(frame, descriptors)`` of the third."""
    import cv2

    from edge.graphs.build import descriptor_graph
    from edge.graphs.runtime import make_session

    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, (3, 24, 42, 3), dtype=np.uint8)
    frames = [cv2.resize(s, (208, 117), interpolation=cv2.INTER_CUBIC)[None] for s in small]
    sess = make_session(descriptor_graph("sf_gabor").SerializeToString(), threads=1)
    desc = [sess.run(None, {"frames": f})[0] for f in frames]
    return frames[2], desc[2]


# ----------------------------------------------------------------------------- word cells


@pytest.fixture(scope="module")
def cells(data):
    from edge.vocab.cells import word_cells
    from edge.vocab.fit import kmeans
    from edge.vocab.model import Vocabulary

    words, _ = kmeans(data["x"][:2000], 60, seed=0, max_iter=10)
    vocab = Vocabulary(words, "sf_gabor", ["C1_P02"], "C1")
    # spilled from training descriptors (not the ones the tests judge it on)
    return word_cells(vocab, cells=6, seed=0, spill=0.5, descriptors=data["x"][:2000])


def test_cells_search_matches_a_loop_and_mostly_the_exact_word(data, cells):
    from edge.encodings import normalised_words

    x = data["x"][2000:2300]
    wn = normalised_words(cells.vocabulary.words)
    got = cells.assign(x)
    members = cells.members()
    assert len(cells.spill) > 0
    for d, w in zip(x, got, strict=True):
        c = int(np.argmax(cells.centres @ d))
        assert set(np.flatnonzero(cells.cell == c)) <= set(members[c])
        assert w == members[c][int(np.argmax(wn[members[c]] @ d))]
    assert 0.6 < cells.agreement(x) <= 1.0
    one = type(cells)(cells.vocabulary, cells.centres[:1], np.zeros(cells.k, np.int64))
    assert one.agreement(x) == 1.0  # one cell holding every word is the exact HA


def test_spill_raises_agreement_with_the_exact_word(data, cells):
    from edge.vocab.cells import word_cells

    x = data["x"][2000:3000]
    plain = word_cells(cells.vocabulary, cells=6, seed=0, spill=0.0)
    geometric = word_cells(cells.vocabulary, cells=6, seed=0, spill=0.5)
    assert len(plain.spill) == 0 and len(geometric.spill) == 30  # 0.5 x 60 words
    np.testing.assert_array_equal(plain.cell, cells.cell)  # spilling never moves a home
    assert plain.agreement(x) < geometric.agreement(x)
    assert plain.agreement(x) < cells.agreement(x)
    assert plain.mean_words_searched(x) < cells.mean_words_searched(x) < cells.k
    everything = word_cells(cells.vocabulary, cells=6, seed=0, spill=6.0)
    assert everything.agreement(x) == 1.0  # every word in every cell is the exact HA


def test_cells_graph_equals_numpy(data, cells):
    from edge.graphs.cells import cells_model
    from edge.graphs.runtime import make_session

    x = data["x"][2000:2600].copy()
    x[:3] = 0
    for threads in (1, 2):
        s = make_session(cells_model(cells).SerializeToString(), threads=threads)
        np.testing.assert_array_equal(s.run(None, {"descriptors": x})[0], cells.encode(x))
    s = make_session(cells_model(cells).SerializeToString(), threads=1)
    assert s.run(None, {"descriptors": x[:0]})[0].sum() == 0  # no descriptors at all


def test_cells_round_trip_and_refusals(tmp_path, cells):
    from edge.vocab.cells import WordCells, word_cells

    back = WordCells.load(cells.save(tmp_path / "c.npz"))
    np.testing.assert_array_equal(back.cell, cells.cell)
    np.testing.assert_array_equal(back.spill, cells.spill)
    home = np.stack([cells.cell[:1], [0]], axis=1)
    with pytest.raises(ModelError, match="home cell"):
        WordCells(cells.vocabulary, cells.centres, cells.cell, home)
    with pytest.raises(ModelError, match="does not exist"):
        WordCells(cells.vocabulary, cells.centres, cells.cell, np.array([[99, 0]]))
    with pytest.raises(ConfigError, match="spill"):
        word_cells(cells.vocabulary, cells=4, spill=-1)
    with pytest.raises(ConfigError, match="spill descriptors"):
        word_cells(cells.vocabulary, cells=4, descriptors=np.ones((5, 3), np.float32))
    assert back.vocabulary.words_sha256() == cells.vocabulary.words_sha256()
    with pytest.raises(ModelError, match="every cell a word"):
        WordCells(cells.vocabulary, np.concatenate([cells.centres, cells.centres[:1]]), cells.cell)
    with pytest.raises(ConfigError, match="cells"):
        word_cells(cells.vocabulary, cells=0)
    with pytest.raises(ModelError, match="not found"):
        WordCells.load(tmp_path / "none.npz")


def test_cells_model_is_an_ha_cells_encoder(tmp_path, sf_frames):
    from edge.graphs.build import save_model
    from edge.graphs.cells import build_cells_model
    from edge.graphs.runtime import load_encoder
    from edge.vocab.cells import word_cells
    from edge.vocab.fit import kmeans
    from edge.vocab.model import Vocabulary

    frame, desc = sf_frames
    words, _ = kmeans(desc[desc.any(axis=1)], 50, seed=0, max_iter=5)
    wc = word_cells(Vocabulary(words, "sf_gabor", ["C1_P02"], "C1"), cells=5)
    save_model(build_cells_model("sf_gabor", "ha", wc), tmp_path / "m.onnx")
    enc = load_encoder(tmp_path / "m.onnx")
    assert (enc.encoding, enc.dim) == ("ha_cells", 50)
    assert json.loads(enc.session.get_modelmeta().custom_metadata_map["edge.tree"])["kind"] == "cells"
    np.testing.assert_array_equal(enc.encode(frame), wc.encode(desc))


def test_cells_model_on_a_sparser_grid_than_its_vocabulary(tmp_path, sf_frames):
    """--param stride=4: the vocabulary's words on the descriptors of a coarser grid."""
    from edge.descriptors import sf_gabor
    from edge.graphs.build import save_model
    from edge.graphs.cells import build_cells_model
    from edge.graphs.runtime import load_encoder
    from edge.vocab.cells import word_cells
    from edge.vocab.fit import kmeans
    from edge.vocab.model import Vocabulary

    frame, desc = sf_frames
    words, _ = kmeans(desc[desc.any(axis=1)], 50, seed=0, max_iter=5)
    wc = word_cells(Vocabulary(words, "sf_gabor", ["C1_P02"], "C1"), cells=5)
    save_model(build_cells_model("sf_gabor", "ha", wc, params={"stride": 4}), tmp_path / "m.onnx")
    enc = load_encoder(tmp_path / "m.onnx")
    meta = enc.session.get_modelmeta().custom_metadata_map
    sparse = sf_gabor.describe(frame, stride=4)
    assert json.loads(meta["edge.params"]) == {"stride": 4}
    assert int(meta["edge.descriptors"]) == len(sparse) < len(desc)
    np.testing.assert_array_equal(enc.encode(frame), wc.encode(sparse))
    with pytest.raises(ModelError, match="only the grid's spacing"):
        build_cells_model("sf_gabor", "ha", wc, params={"stride": 4, "border": 9})


def test_cells_model_refuses_another_methods_cells(sf_frames):
    from edge.graphs.cells import build_cells_model
    from edge.vocab.cells import word_cells
    from edge.vocab.fit import kmeans
    from edge.vocab.model import Vocabulary

    _, desc = sf_frames
    words, _ = kmeans(desc[desc.any(axis=1)], 20, seed=0, max_iter=5)
    wc = word_cells(Vocabulary(words, "dsift", ["C1_P02"], "C1"), cells=3)
    with pytest.raises(ModelError, match="dsift"):
        build_cells_model("sf_gabor", "ha", wc)


@pytest.mark.parametrize("content, words", [
    (b"", "empty"), (b"not an archive at all", "neither an .npz"),
    (b"PK\x03\x04 cut short", "not an edge word cells")])
def test_damaged_cells_files_are_named(tmp_path, content, words):
    from edge.vocab.cells import WordCells

    path = tmp_path / "c.npz"
    path.write_bytes(content)
    with pytest.raises(ModelError, match=words) as info:
        WordCells.load(path)
    assert str(path) in str(info.value)


def test_a_vocabulary_is_not_word_cells(tmp_path, cells):
    from edge.vocab.cells import WordCells

    path = cells.vocabulary.save(tmp_path / "v.npz")
    with pytest.raises(ModelError, match="centres"):
        WordCells.load(path)


@pytest.mark.parametrize("signed", [False, True])
def test_cells_graph_skips_zero_descriptors_with_and_without_signed_words(data, signed):
    """Zero rows never vote: non-negative words test a row's sum (one more centre column),
    signed words its squared norm; both give the cells' own histogram."""
    from edge.graphs.cells import cells_model
    from edge.graphs.runtime import make_session
    from edge.vocab.cells import word_cells
    from edge.vocab.fit import kmeans
    from edge.vocab.model import Vocabulary

    x = data["x"][:1500].copy()
    if signed:
        x[:, ::3] *= -1  # signed descriptors, so signed words
    words, _ = kmeans(x[:1000], 30, seed=0, max_iter=5)
    assert bool(np.all(words >= 0)) is not signed
    cells = word_cells(Vocabulary(words, "sf_gabor", ["C1_P02"], "C1"), cells=4, seed=0)
    q = x[1000:1200].copy()
    q[::7] = 0.0
    model = cells_model(cells)
    ops = {n.op_type for n in model.graph.node}
    assert ("ReduceSumSquare" in ops) is signed
    got = make_session(model.SerializeToString(), threads=1).run(None, {"descriptors": q})[0]
    np.testing.assert_array_equal(got, cells.encode(q))
    assert got.sum() == len(q) - len(q[::7])
