"""The fast path end to end: a cells model indexed with `index_passes`, replayed through the
live Localizer with a ProjectedMatcher, against the exact path on the same index."""

from __future__ import annotations

import numpy as np
import pytest
from toy_passes import strip, write_pass


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    from edge.graphs.build import build_model, save_model
    from edge.graphs.cells import build_cells_model
    from edge.graphs.runtime import load_encoder
    from edge.index import index_passes, open_index
    from edge.index.build import model_sha256
    from edge.passes import open_pass
    from edge.vocab import Vocabulary
    from edge.vocab.cells import word_cells
    from edge.vocab.fit import kmeans
    from edge.vocab.train import describer

    root = tmp_path_factory.mktemp("fastsite")
    texture = strip(14.0, 3)
    passes = [write_pass(root, texture, k) for k in (1, 2, 3)]
    describe, _ = describer("sf_gabor", {}, "graph")
    train = np.concatenate([describe(t[None])[::4] for p in passes[:2]
                            for t in open_pass(p).thumbnails()[::2]])
    words, _ = kmeans(train[train.any(axis=1)], 96, seed=0, max_iter=10)
    vocab = Vocabulary(words, "sf_gabor", ["C1_P01", "C1_P02"], "C1")
    models = {"exact": root / "exact.onnx", "fast": root / "fast.onnx"}
    save_model(build_model("sf_gabor", "ha", vocab), models["exact"])
    save_model(build_cells_model("sf_gabor", "ha", word_cells(vocab, cells=6)), models["fast"])
    index = root / "site.sqlite"
    dbs = {}
    for name, path in models.items():
        index_passes(index, passes[:2], path, show_progress=False)
        with open_index(index) as ix:
            dbs[name] = ix.load_encodings(model_sha256(path))
    return {"passes": passes, "models": models, "dbs": dbs,
            "encoders": {n: load_encoder(p) for n, p in models.items()}}


def replay(encoder, matcher, pass_path):
    from edge.localize.pipeline import Localizer
    from edge.passes import open_pass

    loc = Localizer(encoder, matcher, use_filter=True)
    with open_pass(pass_path) as p:
        out = [e for t, th in zip(p.times(), p.thumbnails(), strict=True)
               for e in loc.push(th, float(t))]
        return out, p.positions()


def test_cells_model_is_indexed_sparse_with_its_own_encoding(site):
    db = site["dbs"]["fast"]
    assert db.model["encoding"] == "ha_cells" and db.model["scoring"] == "chi2"
    assert db.kind == "sparse" and db.dim == 96 and len(db) == len(site["dbs"]["exact"])


def test_fast_path_localizes_like_the_exact_path(site):
    from edge.index import Matcher
    from edge.index.fast import ProjectedMatcher

    query = site["passes"][2]
    exact, truth = replay(site["encoders"]["exact"], Matcher(site["dbs"]["exact"]), query)
    fast, _ = replay(site["encoders"]["fast"], ProjectedMatcher(site["dbs"]["fast"], dims=8,
                                                                rerank=20), query)
    assert len(fast) == len(exact) == len(truth)
    err_exact = np.abs(np.array([e.match_position_m for e in exact]) - truth)
    err_fast = np.abs(np.array([e.match_position_m for e in fast]) - truth)
    assert np.median(err_exact) < 1.0
    assert np.median(err_fast) < 1.0
    assert err_fast.mean() <= 1.5 * err_exact.mean() + 0.2
    filt = np.abs(np.array([e.position_m for e in fast]) - truth)
    assert np.median(filt[len(filt) // 2:]) < 1.5  # the filter locks on
