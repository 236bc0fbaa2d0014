"""Compact VLAD queries: PCA-reduced rows, exact Hellinger re-ranking (edge.index.vlad_compact)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edge import scoring
from edge.errors import ConfigError, IndexStoreError, ModelError
from edge.index import Matcher, make_matcher, open_index
from edge.index.choose import check_query
from edge.index.store import EncodingSet
from edge.index.vlad_compact import (
    CompactVladMatcher,
    DenseRowFile,
    WindowedCompactVladMatcher,
    exact_recall,
    hellinger_rows,
    open_dense_rows,
    write_dense_rows,
)

pytestmark = pytest.mark.device

WORDS, D = 16, 12  # a small VLAD: 16 words x 12 dimensions
E = WORDS * D


def place_vlad(rng, n, places=30, noise=0.6):
    """``(n, E)`` VLAD-like rows (signed, unit L2 norm) along a route of ``places`` places:
    a place's vector plus a visit's noise, so every pass of a place looks alike."""
    base = np.random.default_rng(123).standard_normal((places, E)) * \
        np.repeat(np.random.default_rng(7).gamma(0.5, 1.0, size=(places, WORDS)), D, axis=1)
    place = np.arange(n) * places // n
    x = base[place] + noise * rng.standard_normal((n, E)) * np.abs(base[place]).mean()
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32), place


@pytest.fixture(scope="module")
def index(tmp_path_factory):
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("vlad") / "site.sqlite"
    sha = "e" * 64
    with open_index(path, create=True) as ix:
        ix.add_model(sha, method="sf_gabor", encoding="vlad", scoring="hellinger", dim=E)
        for route in ("C1", "C2"):
            for p in range(3):
                pid = f"{route}_P{p + 1:02d}"
                ix.add_pass({"pass_id": pid, "route": route}, np.arange(60) * 0.2, None,
                            np.linspace(0, 30, 60))
                ix.add_encodings(pid, sha, place_vlad(rng, 60)[0])
        db = ix.load_encodings(sha)
    queries, _ = place_vlad(np.random.default_rng(9), 60)
    return db, queries


def test_hellinger_rows_are_the_exact_matchers_rows(index):
    db, _ = index
    x = hellinger_rows(np.array(db.dense[:50]))
    np.testing.assert_allclose(x, scoring.hellinger_normalise(db.dense[:50]), atol=1e-7)
    assert Matcher(db)._x[:50].tobytes() == x.tobytes()  # the same float32 values


def test_reranked_rows_score_the_exact_hellinger(index):
    db, queries = index
    exact = Matcher(db)
    m = CompactVladMatcher(db, dims=24, rerank=15)
    for q in queries[::7]:
        s, e = m.scores(q), exact.scores(q)
        top, _ = m.candidates(q)
        assert top.size == 15
        np.testing.assert_allclose(s[top], e[top], rtol=0, atol=1e-6)
        np.testing.assert_allclose(s[top], scoring.hellinger(q, db.dense)[top], atol=1e-6)
        assert np.all(np.delete(s, top) <= s[top].min())  # calibrated, never above them
        np.testing.assert_allclose(m.exact_scores(q, top), e[top], atol=1e-6)


def test_best_match_equals_exact_on_easy_queries(index):
    db, queries = index
    exact = Matcher(db)
    m = CompactVladMatcher(db, dims=32, rerank=20)
    for i in (3, 17, 150, 301):  # rows of the index itself: their own row is the best
        assert m.query(db.dense[i]).matches[0].row == exact.query(db.dense[i]).matches[0].row == i
    same = [m.query(q).position_m == exact.query(q).position_m for q in queries]
    assert np.mean(same) >= 0.9
    recall, ratio = exact_recall(m, queries[::3], exact)
    assert recall >= 0.9 and ratio > 0.99
    everything = CompactVladMatcher(db, dims=8, rerank=len(db))  # re-rank all: exhaustive
    for q in queries[::11]:
        np.testing.assert_allclose(everything.scores(q), exact.scores(q), atol=1e-6)


def test_query_semantics_route_and_reference(index):
    db, queries = index
    m = CompactVladMatcher(db, dims=16, rerank=10, reference_rows=64)
    res = m.query(queries[5], k=4, route="C2")
    assert res.route == "C2" and all(x.route == "C2" for x in res.matches) and len(res.matches) == 4
    assert np.all(np.isneginf(res.scores[db.routes == "C1"]))
    assert [x.score for x in res.matches] == sorted((x.score for x in res.matches), reverse=True)
    assert 0 < res.confidence <= 1 and np.isfinite(res.reference)
    with pytest.raises(ConfigError, match="route 'C9' is not in the index.*C1, C2"):
        m.query(queries[0], route="C9")
    with pytest.raises(ModelError, match=f"query encoding has 5 values.*makes {E}"):
        m.query(np.ones(5))


def test_whitened_rows_serve_queries(index):
    db, queries = index
    exact = Matcher(db)
    m = CompactVladMatcher(db, dims=24, rerank=20, whiten=0.5)
    assert np.allclose(np.linalg.norm(m._z, axis=1), 1.0, atol=1e-5)
    assert m.query(db.dense[40]).matches[0].row == 40
    top, _ = m.candidates(queries[0])
    np.testing.assert_allclose(m.scores(queries[0])[top], exact.scores(queries[0])[top], atol=1e-6)


def test_windowed_query_scores_the_window_only(index):
    db, queries = index
    full = CompactVladMatcher(db, dims=16, rerank=10)
    w = WindowedCompactVladMatcher.from_matcher(full)
    built = make_matcher(db, "windowed", dims=16, rerank=10)
    assert type(built) is WindowedCompactVladMatcher and built.name == "windowed"
    np.testing.assert_array_equal(built._z, full._z)
    q = queries[20]
    res = w.query(q)  # a full search first: the spread later windows are held to
    assert res.rows is None and res.position_m == full.query(q).position_m
    rows = np.flatnonzero((db.routes == res.route) &
                          (np.abs(db.positions - res.position_m) < 3.0))
    win = w.query(q, rows=rows)
    assert win.rows is not None and np.array_equal(np.sort(win.rows), rows)
    assert np.all(np.isneginf(np.delete(win.scores, rows)))
    exact = Matcher(db).scores(q)
    best = win.matches[0].row
    assert best in rows and np.isclose(win.scores[best], exact[best], atol=1e-6)


def test_rows_read_from_a_file_not_memory(index, tmp_path):
    db, queries = index
    path = tmp_path / "rows.npy"
    write_dense_rows(path, (db.dense[i:i + 100] for i in range(0, len(db), 100)), len(db), E)
    mapped, rows = open_dense_rows(path, "key-of-these-rows")
    assert isinstance(rows, DenseRowFile) and rows.rows == len(db)
    np.testing.assert_array_equal(rows.read_rows(np.array([5, 6, 7, 300, 2])),
                                  db.dense[[5, 6, 7, 300, 2]])
    on_file = EncodingSet(**{**vars(db), "dense": mapped, "sidecar": rows})
    a = CompactVladMatcher(on_file, dims=16, rerank=10, cache=tmp_path / "p.npz")
    b = CompactVladMatcher(db, dims=16, rerank=10)
    np.testing.assert_allclose(a._z, b._z, atol=1e-5)
    a._rows.dense = None  # every re-ranked row now comes from the file
    for q in queries[::13]:
        top, _ = a.candidates(q)
        np.testing.assert_allclose(a.scores(q)[top], Matcher(db).scores(q)[top], atol=1e-6)
    # the cache is keyed by the rows' content key, not by reading them
    again = CompactVladMatcher(on_file, dims=16, rerank=10, cache=tmp_path / "p.npz")
    assert again.cache_status == "loaded"
    renamed = EncodingSet(**{**vars(on_file), "sidecar": DenseRowFile(
        "another key", rows.path, rows.offset, rows.rows, rows.dim)})
    assert CompactVladMatcher(renamed, dims=16, rerank=10,
                              cache=tmp_path / "p.npz").cache_status == "saved"
    with open(path, "r+b") as fh:  # cut short: named, not a wrong answer
        fh.truncate(rows.offset + 4 * E * 10)
    with pytest.raises(IndexStoreError, match="rows.npy.*shorter than its"):
        rows.read_rows(np.array([200]))
    with pytest.raises(IndexStoreError, match="rows.npy holds .* not C-order float32 rows"):
        open_dense_rows(path, "k")


def test_cache_reuse_and_damaged_cache_refit(index, tmp_path, capsys):
    db, queries = index
    cache = tmp_path / "site.sqlite.eeeeeeeeeeee.projection.npz"
    first = CompactVladMatcher(db, dims=16, rerank=10, cache=cache)
    assert first.cache_status == "saved" and cache.is_file()
    again = CompactVladMatcher(db, dims=16, rerank=10, cache=cache)
    assert again.cache_status == "loaded"
    np.testing.assert_array_equal(again._z, first._z)
    for q in queries[:3]:
        np.testing.assert_array_equal(again.scores(q), first.scores(q))
    # other parameters or other rows: fitted again, and the file now holds those
    assert CompactVladMatcher(db, dims=8, rerank=10, cache=cache).cache_status == "saved"
    assert CompactVladMatcher(db, dims=8, rerank=10, whiten=1.0,
                              cache=cache).cache_status == "saved"
    fewer = EncodingSet(**{**vars(db), **{f: getattr(db, f)[:-1] for f in (
        "frame_ids", "frame_idx", "pass_ids", "routes", "positions", "dense")}})
    assert CompactVladMatcher(fewer, dims=8, cache=cache).cache_status == "saved"
    for damage in (b"not an npz", cache.read_bytes()[:200]):  # damaged: fitted again
        cache.write_bytes(damage)
        refit = CompactVladMatcher(db, dims=16, rerank=10, cache=cache)
        assert refit.cache_status == "saved"
        np.testing.assert_array_equal(refit._z, first._z)
    (tmp_path / "a-file").write_text("")  # a directory that cannot be made, even by root
    m = CompactVladMatcher(db, dims=8, rerank=10, cache=tmp_path / "a-file" / "p.npz")
    assert m.cache_status == "unwritable"
    assert "cannot keep the VLAD query's projection" in capsys.readouterr().err
    assert m.query(queries[0]).matches
    assert not list(tmp_path.glob("*.tmp*"))


def test_refusals(index):
    db, _ = index
    chi2 = EncodingSet(**{**vars(db), "model": {**db.model, "scoring": "chi2"}})
    with pytest.raises(ConfigError, match="serves Hellinger-scored VLAD rows, not 'chi2'"):
        CompactVladMatcher(chi2)
    for bad in ({"dims": 0}, {"rerank": -1}, {"fit_rows": 2.5}, {"dims": True}):
        with pytest.raises(ConfigError, match="must be a positive integer"):
            CompactVladMatcher(db, **bad)
    with pytest.raises(ConfigError, match=r"whiten must lie in \[0, 1\].*got 2.0"):
        CompactVladMatcher(db, whiten=2)
    with pytest.raises(ConfigError, match="power must be a non-negative integer"):
        CompactVladMatcher(db, power=-1)
    with pytest.raises(ConfigError, match="needs the filter"):
        make_matcher(db, "windowed", use_filter=False)
    assert type(make_matcher(db, "projected", dims=8)) is CompactVladMatcher
    assert type(make_matcher(db, "exact")) is Matcher
    check_query("projected", "hellinger", "vlad", "sf_gabor")
    check_query("windowed", "hellinger", "vlad", "dsift")
    with pytest.raises(ConfigError) as err:
        check_query("projected", "euclidean", "none", "lw_color", model="lw.onnx")
    text = str(err.value)
    assert "--query projected serves chi2-scored histograms" in text
    assert "and Hellinger-scored VLAD" in text and "model lw.onnx" in text
    assert "lw_color/none with euclidean scoring" in text and "--query exact" in text
    empty = EncodingSet(**{**vars(db), **{f: getattr(db, f)[:0] for f in (
        "frame_ids", "frame_idx", "pass_ids", "routes", "positions", "dense")}})
    with pytest.raises(ModelError, match="holds no encodings of this model"):
        CompactVladMatcher(empty)
    wrong = DenseRowFile("k", Path(__file__), 0, len(db) + 1, E)
    with pytest.raises(IndexStoreError, match=f"holds {len(db) + 1} rows of {E} values"):
        CompactVladMatcher(EncodingSet(**{**vars(db), "sidecar": wrong}))
