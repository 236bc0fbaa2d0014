"""The real-time fast path's rows in ``edge evaluate``: word-cells encoder, projected query."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.errors import ConfigError
from edge.evaluate.config import FAST_CELLS, FAST_SPILL, Row, add_fast_rows, select_rows
from edge.evaluate.kernels import kernel


def _vocab(k=24, d=16, seed=0):
    from edge.vocab.model import Vocabulary

    rng = np.random.default_rng(seed)
    return Vocabulary(words=rng.random((k, d)).astype(np.float32), method="sf_gabor",
                      trained_on=["P1"], route="C1", seed=0)


def test_word_cells_with_one_cell_is_exact_ha():
    from edge.encodings import ha_encode
    from edge.graphs.encoders import ha_model
    from edge.graphs.runtime import make_session
    from edge.vocab.cells import word_cells

    voc = _vocab()
    d = np.random.default_rng(1).random((300, 16)).astype(np.float32)
    d[:5] = 0.0  # zero descriptors are not counted, as in exact HA
    fast = word_cells(voc, cells=1).encode(d)
    np.testing.assert_array_equal(fast, ha_encode(d, voc.words))
    device = make_session(ha_model(voc.words).SerializeToString(), threads=1)
    np.testing.assert_array_equal(fast, device.run(None, {"descriptors": d})[0])
    assert fast.sum() == 295


def test_fast_encoding_in_encode_pass_matches_word_cells(tmp_path):
    from edge.evaluate.vocabularies import VocabRef, cells_ref
    from edge.vocab.cells import word_cells

    voc = _vocab()
    path = voc.save(tmp_path / "v.npz")
    ref = VocabRef(name="C1-minus-P2-ha24", encoding="ha", path=str(path), key="k")
    samples = np.random.default_rng(3).random((500, 16)).astype(np.float32)
    np.save(tmp_path / "s.npy", samples)
    c = cells_ref(ref, 4, seed=0, spill=0.5, samples=[tmp_path / "s.npy"])
    assert c.encoding == "ha_cells" and c.path == ref.path and c.key != ref.key
    assert c.name != ref.name and c.key != cells_ref(ref, 4, seed=0).key
    from edge.evaluate.features import _word_cells

    d = np.random.default_rng(2).random((200, 16)).astype(np.float32)
    got = _word_cells(c.path, c.cells, c.cells_seed, c.spill, c.samples)
    assert len(got.spill) == 12  # 0.5 x 24 words, chosen on the samples
    want = word_cells(voc, cells=4, seed=0, spill=0.5, descriptors=samples)
    np.testing.assert_array_equal(got.spill, want.spill)
    np.testing.assert_array_equal(got.encode(d), want.encode(d))


def test_add_fast_rows_follows_the_exact_row():
    rows = add_fast_rows(select_rows("sf_gabor,dsift:ha"), "sf_gabor")
    assert [r.key for r in rows] == ["sf_gabor-ha", "sf_gabor-ha-cells",
                                     "sf_gabor-ha-cells-projected", "sf_gabor-vlad", "dsift-ha"]
    assert [r.label for r in rows[:3]] == ["SF_GABOR chi2", "SF_GABOR chi2 fast",
                                           "SF_GABOR chi2 fast+projected"]
    assert rows[2].exact == rows[0]
    assert len(add_fast_rows(select_rows("sf_gabor,dsift"), "all")) == 8
    assert add_fast_rows(select_rows("sf_gabor"), "none") == select_rows("sf_gabor")
    assert add_fast_rows(select_rows("dsift"), "sf_gabor") == select_rows("dsift")
    with pytest.raises(ConfigError):
        add_fast_rows(select_rows("sf_gabor"), "lw_color")


def test_projected_kernel_rows_are_exact_on_the_reranked_rows():
    rng = np.random.default_rng(3)
    db = rng.poisson(0.5, size=(300, 64)).astype(np.float32)
    q = db[rng.integers(0, 300, 12)] + rng.poisson(0.2, size=(12, 64))
    exact = kernel("chi2", q, db)
    fast = kernel("chi2_projected", q, db, seed=7)
    assert fast.shape == exact.shape == (12, 300) and fast.dtype == np.float32
    # the best row is re-ranked exactly, so its score is the exact one
    best = np.argmax(fast, axis=1)
    np.testing.assert_allclose(fast[np.arange(12), best], exact[np.arange(12), best], rtol=1e-4)
    np.testing.assert_array_equal(best, np.argmax(exact, axis=1))


def test_fast_rows_in_results_and_report(tmp_path):
    from test_evaluate_pipeline import TINY, _world

    from edge.evaluate.dataset import list_passes
    from edge.evaluate.pipeline import evaluate, method_status
    from edge.evaluate.report import write_report

    assert method_status("sf_gabor") is None
    world = _world(tmp_path / "world", routes=("C1", "C2"), passes=3, frames=10)
    passes = list_passes(world)
    rows = add_fast_rows([Row("sf_gabor", "ha", "chi2")], "sf_gabor")
    res_path = evaluate(tmp_path / "out", passes, rows, TINY, jobs=1, seed=0)
    res = json.loads(res_path.read_text())
    by = {r["label"]: r for r in res["rows"]}
    exact, enc, proj = (by["SF_GABOR chi2"], by["SF_GABOR chi2 fast"],
                        by["SF_GABOR chi2 fast+projected"])
    for r in (exact, enc, proj):
        assert r["status"] == "ok" and r["settings"]["all"]["n"] == 6 * 10
        assert "all+filter" in r["settings"]
    assert enc["fast"] == "cells" and proj["fast"] == "cells+projected" and exact["fast"] == ""
    cache = tmp_path / "out" / "cache"
    assert list((cache / "encodings" / "sf_gabor").rglob(f"*-cells{FAST_CELLS}-spill{FAST_SPILL:g}-*.npy"))
    assert {p.name for p in (cache / "matches").iterdir()} == {
        "sf_gabor-ha", "sf_gabor-ha-cells", "sf_gabor-ha-cells-projected"}
    # rerun: every stage, the fast ones included, comes from the cache
    stamp = {p: p.stat().st_mtime_ns for p in cache.rglob("*.np*")}
    evaluate(tmp_path / "out", passes, rows, TINY, jobs=1, seed=0)
    assert stamp == {p: p.stat().st_mtime_ns for p in cache.rglob("*.np*")}
    text = write_report(res_path, tmp_path / "out").read_text()
    assert "## Real-time fast path" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| SF_GABOR chi2 | ")
                and ln.count("|") == 11)
    assert f"{exact['settings']['all']['mean_cm']:.1f}" in line
    assert f"{enc['settings']['all']['mean_cm']:.1f}" in line
    assert f"{proj['settings']['all']['mean_cm']:.1f}" in line
