"""Vocabulary trees and residual vocabularies: NumPy references, graphs, files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.encodings import ha_assign
from edge.errors import ConfigError, ModelError
from edge.vocab.tree import (
    VocabularyTree,
    check_levels,
    leaves,
    residual_assign,
    train_levels,
    tree_assign,
    tree_encode,
    word_agreement,
)


def clustered(n=3000, d=12, centres=40, seed=0):
    """Non-negative unit rows around a few directions (like lobe-pooled descriptors)."""
    rng = np.random.default_rng(seed)
    c = np.abs(rng.normal(size=(centres, d)))
    x = c[rng.integers(0, centres, n)] + 0.3 * np.abs(rng.normal(size=(n, d)))
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


@pytest.fixture(scope="module")
def data():
    x = clustered()
    return {"x": x, "tree": train_levels(x[:2000], "tree", (4, 4, 4), seed=1, max_iter=10),
            "res": train_levels(x[:2000], "residual", (16, 8), seed=1, max_iter=10)}


def test_tree_descent_matches_a_loop(data):
    lv, x = data["tree"], data["x"][:200]
    words = tree_assign(x, lv)
    for d, w in zip(x, words, strict=True):
        node = 0
        for level in lv:
            node = node * 4 + int(np.argmax(level[node] @ d))
        assert node == w
    assert words.min() >= 0 and words.max() < 64


def test_residual_assignment_matches_a_loop(data):
    lv, x = data["res"], data["x"][:200]
    words = residual_assign(x, lv)
    unit = lv[0] / np.linalg.norm(lv[0], axis=1, keepdims=True)
    for d, w in zip(x, words, strict=True):
        c0 = int(np.argmax(unit @ d))
        r = d - lv[0][c0]
        c1 = int(np.argmin(((lv[1] - r) ** 2).sum(axis=1)))
        assert w == c0 * 8 + c1
    np.testing.assert_allclose(leaves(lv)[words[0]], lv[0][words[0] // 8] + lv[1][words[0] % 8],
                               atol=1e-6)


def test_histogram_counts_non_zero_descriptors(data):
    x = data["x"][:100].copy()
    x[:7] = 0
    h = tree_encode(x, data["tree"])
    assert h.shape == (64,) and h.sum() == 93
    assert tree_encode(x, data["tree"], count_zero=True).sum() == 100


def test_one_level_tree_is_exact_flat_assignment(data):
    lv = train_levels(data["x"][:500], "tree", (8,), seed=0, max_iter=5)
    assert word_agreement(data["x"], lv) == 1.0
    np.testing.assert_array_equal(tree_assign(data["x"], lv), ha_assign(data["x"], leaves(lv)))


def test_deeper_trees_agree_less_than_always(data):
    a = word_agreement(data["x"][2000:], data["tree"])
    assert 0.2 < a < 1.0


def test_tiny_nodes_repeat_their_samples():
    x = clustered(n=20, d=6, centres=3)
    lv = train_levels(x, "tree", (4, 4, 4), seed=0, max_iter=5)
    assert [lv_.shape for lv_ in lv] == [(1, 4, 6), (4, 4, 6), (16, 4, 6)]
    assert np.all(np.isfinite(lv[-1]))
    assert set(tree_assign(x, lv)) <= set(range(64))


@pytest.mark.parametrize("kind", ["tree", "residual"])
def test_save_load_round_trip(tmp_path, data, kind):
    lv = data["tree" if kind == "tree" else "res"]
    t = VocabularyTree.from_levels(lv, "sf_gabor", ["C1_P02", "C1_P03"], "C1", {}, 1)
    path = t.save(tmp_path / "t.npz")
    back = VocabularyTree.load(path)
    assert back.kind == kind and back.sizes == t.sizes and back.k == t.k
    assert back.vocabulary.trained_on == ("C1_P02", "C1_P03")
    assert back.provenance()["extra"]["tree"] == {"kind": kind, "sizes": t.sizes}
    for a, b in zip(back.levels, t.levels, strict=True):
        np.testing.assert_array_equal(a, b)


def test_damaged_file_is_refused(tmp_path, data):
    t = VocabularyTree.from_levels(data["tree"], "sf_gabor", ["C1_P02"], "C1")
    path = t.save(tmp_path / "t.npz")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["level2"] = arrays["level2"] * 0.5
    np.savez(path, **arrays)
    with pytest.raises(ModelError, match="damaged"):
        VocabularyTree.load(path)
    with pytest.raises(ModelError, match="not found"):
        VocabularyTree.load(tmp_path / "missing.npz")


def test_bad_levels_and_parameters():
    with pytest.raises(ModelError, match="level 1"):
        check_levels([np.zeros((1, 4, 3)), np.zeros((3, 4, 3))])
    with pytest.raises(ModelError, match="NaN"):
        check_levels([np.full((1, 2, 3), np.nan)])
    with pytest.raises(ConfigError, match="kind"):
        train_levels(np.ones((10, 3)), "flat", (4,))
    with pytest.raises(ConfigError, match="one branching"):
        train_levels(np.ones((10, 3)), "tree", (4, 8))
    with pytest.raises(ConfigError, match="samples"):
        train_levels(np.ones((3, 3)), "residual", (8, 4))


# ----------------------------------------------------------------------------- graphs


@pytest.mark.parametrize("kind,strategy", [("tree", "gather"), ("tree", "dense"),
                                           ("residual", "gather")])
def test_graph_equals_numpy(data, kind, strategy):
    from edge.graphs.runtime import make_session
    from edge.graphs.tree import tree_model

    lv = data["tree" if kind == "tree" else "res"]
    x = data["x"][2000:2600].copy()
    x[:5] = 0
    s = make_session(tree_model(lv, strategy=strategy).SerializeToString(), threads=1)
    out = s.run(None, {"descriptors": x})[0]
    np.testing.assert_array_equal(out, tree_encode(x, lv))
    s = make_session(tree_model(lv, count_zero=True).SerializeToString(), threads=1)
    assert s.run(None, {"descriptors": x})[0].sum() == len(x)


def test_unknown_strategy():
    from edge.graphs.builder import GraphBuilder
    from edge.graphs.tree import add_tree_ha

    with pytest.raises(ConfigError, match="strategy"):
        add_tree_ha(GraphBuilder("g"), "x", [np.ones((1, 2, 3), np.float32)], strategy="fast")


@pytest.fixture(scope="module")
def sf_tree():
    """A small residual vocabulary of real SF_GABOR descriptors of smooth noise frames."""
    import cv2

    from edge.graphs.build import descriptor_graph
    from edge.graphs.runtime import make_session

    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, (3, 24, 42, 3), dtype=np.uint8)
    frames = [cv2.resize(s, (208, 117), interpolation=cv2.INTER_CUBIC)[None] for s in small]
    sess = make_session(descriptor_graph("sf_gabor").SerializeToString(), threads=1)
    desc = [sess.run(None, {"frames": f})[0] for f in frames]
    lv = train_levels(np.concatenate(desc[:2]), "residual", (32, 8), seed=0, max_iter=5)
    return VocabularyTree.from_levels(lv, "sf_gabor", ["C1_P02"], "C1"), frames[2], desc[2]


def test_whole_model_loads_and_encodes_like_numpy(tmp_path, sf_tree):
    from edge.graphs.build import save_model
    from edge.graphs.runtime import load_encoder
    from edge.graphs.tree import build_tree_model

    tree, frame, desc = sf_tree
    path = tmp_path / "m.onnx"
    save_model(build_tree_model("sf_gabor", tree), path)
    enc = load_encoder(path)
    assert (enc.encoding, enc.scoring, enc.dim, enc.window) == ("ha_tree", "chi2", 256, 1)
    assert enc.vocabulary["trained_on"] == ["C1_P02"]
    meta = enc.session.get_modelmeta().custom_metadata_map
    assert json.loads(meta["edge.tree"]) == {"kind": "residual", "sizes": [32, 8],
                                             "strategy": "gather"}
    np.testing.assert_array_equal(enc.encode(frame), tree.encode(desc))


def test_model_refuses_another_methods_tree(sf_tree):
    from edge.graphs.tree import build_tree_model

    tree = sf_tree[0]
    other = VocabularyTree.from_levels(tree.levels, "dsift", ["C1_P02"], "C1")
    with pytest.raises(ModelError, match="dsift"):
        build_tree_model("sf_gabor", other)


# ----------------------------------------------------------------------------- word cells


@pytest.fixture(scope="module")
def cells(data):
    from edge.vocab.model import Vocabulary
    from edge.vocab.train import kmeans
    from edge.vocab.tree import word_cells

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
    from edge.vocab.tree import word_cells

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
    from edge.graphs.runtime import make_session
    from edge.graphs.tree import tree_model

    x = data["x"][2000:2600].copy()
    x[:3] = 0
    for threads in (1, 2):
        s = make_session(tree_model(cells).SerializeToString(), threads=threads)
        np.testing.assert_array_equal(s.run(None, {"descriptors": x})[0], cells.encode(x))
    s = make_session(tree_model(cells).SerializeToString(), threads=1)
    assert s.run(None, {"descriptors": x[:0]})[0].sum() == 0  # no descriptors at all


def test_cells_round_trip_and_refusals(tmp_path, cells):
    from edge.vocab.tree import WordCells, word_cells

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


def test_cells_model_is_an_ha_tree_encoder(tmp_path, sf_tree):
    from edge.graphs.build import save_model
    from edge.graphs.runtime import load_encoder
    from edge.graphs.tree import build_tree_model
    from edge.vocab.model import Vocabulary
    from edge.vocab.train import kmeans
    from edge.vocab.tree import word_cells

    _, frame, desc = sf_tree
    words, _ = kmeans(desc[desc.any(axis=1)], 50, seed=0, max_iter=5)
    wc = word_cells(Vocabulary(words, "sf_gabor", ["C1_P02"], "C1"), cells=5)
    save_model(build_tree_model("sf_gabor", wc), tmp_path / "m.onnx")
    enc = load_encoder(tmp_path / "m.onnx")
    assert (enc.encoding, enc.dim) == ("ha_tree", 50)
    assert json.loads(enc.session.get_modelmeta().custom_metadata_map["edge.tree"])["kind"] == "cells"
    np.testing.assert_array_equal(enc.encode(frame), wc.encode(desc))
