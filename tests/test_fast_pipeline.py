"""The fast path end to end: a cells model indexed with `index_passes`, replayed through the
live Localizer with a ProjectedMatcher, against the exact path on the same index."""

from __future__ import annotations

import numpy as np
import pytest

PPM = 24  # strip pixels per metre


def strip(length_m: float, seed: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    w = int(length_m * PPM) + 216
    base = rng.uniform(0, 255, size=(30, w // 6 + 1, 3)).astype(np.float32)
    img = cv2.resize(base, (w, 117), interpolation=cv2.INTER_CUBIC)
    for _ in range(int(length_m * 6)):
        x0, y0 = int(rng.uniform(0, w - 20)), int(rng.uniform(5, 100))
        img[y0:y0 + int(rng.uniform(3, 15)), x0:x0 + int(rng.uniform(3, 20))] = rng.uniform(0, 255, 3)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_pass(root, texture, k: int, length_m: float = 12.0, fps: float = 4.0):
    from edge.passes import PassWriter

    rng = np.random.default_rng(k)
    n = int(length_m / 1.2 * fps)
    pos = np.minimum(np.arange(n) * 1.2 / fps * rng.uniform(0.95, 1.05), length_m)
    path = root / f"C1_P{k:02d}.pass"
    meta = {"route": "C1", "site": "toy", "device_profile": "handheld", "fps": fps}
    with PassWriter(path, meta, durable=False, thumb_codec="raw") as w:
        for i in range(n):
            x = int(pos[i] * PPM)
            crop = texture[:, x:x + 208].astype(np.float32) * rng.uniform(0.85, 1.15)
            crop += rng.normal(0, 5, crop.shape)
            w.add_frame(np.clip(crop, 0, 255).astype(np.uint8), 10.0 + i / fps, 1.7e9 + i / fps)
        w.set_positions(pos)
    return path


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    from edge.graphs.build import build_model, save_model
    from edge.graphs.runtime import load_encoder
    from edge.graphs.tree import build_tree_model
    from edge.index import index_passes, open_index
    from edge.index.build import model_sha256
    from edge.passes import open_pass
    from edge.vocab import Vocabulary
    from edge.vocab.train import describer, kmeans
    from edge.vocab.tree import word_cells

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
    save_model(build_tree_model("sf_gabor", word_cells(vocab, cells=6)), models["fast"])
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
    assert db.model["encoding"] == "ha_tree" and db.model["scoring"] == "chi2"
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
