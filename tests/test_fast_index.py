"""Projected chi2 queries with exact re-ranking (edge.index.fast)."""

from __future__ import annotations

import numpy as np
import pytest

from edge import scoring
from edge.errors import ConfigError, ModelError
from edge.index import Matcher, open_index
from edge.index.fast import ProjectedMatcher, fit_projection

pytestmark = pytest.mark.device


def place_histograms(rng, n, k=400, m=300, places=30):
    """``(n, k)`` histograms of ``m`` words along a route of ``places`` places, rows of one
    place alike in every pass (so queries have true neighbours)."""
    base = np.random.default_rng(123).gamma(0.3, 1.0, size=(places, k))
    place = np.arange(n) * places // n
    out = np.zeros((n, k), np.float32)
    for i in range(n):
        p = base[place[i]] * rng.gamma(2.0, 0.5, size=k)
        out[i] = np.bincount(rng.choice(k, size=m, p=p / p.sum()), minlength=k)
    return out, place


@pytest.fixture(scope="module")
def index(tmp_path_factory):
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("fast") / "site.sqlite"
    sha = "f" * 64
    rows = {}
    with open_index(path, create=True) as ix:
        ix.add_model(sha, method="sf_gabor", encoding="ha_cells", scoring="chi2", dim=400)
        for route in ("C1", "C2"):
            for p in range(3):
                pid = f"{route}_P{p + 1:02d}"
                t = np.arange(60) * 0.2
                ix.add_pass({"pass_id": pid, "route": route}, t, None, np.linspace(0, 30, 60))
                enc, _ = place_histograms(rng, 60)
                ix.add_encodings(pid, sha, enc)
                rows[pid] = enc
        db = ix.load_encodings(sha)
    dense = np.concatenate([rows[p] for p in sorted(rows)])
    queries, _ = place_histograms(np.random.default_rng(9), 60)
    return db, dense, queries


def test_ha_cells_rows_are_stored_sparse(index):
    db, dense, _ = index
    assert db.kind == "sparse"
    np.testing.assert_array_equal(db.to_dense(), dense)


def test_exact_scores_of_rows_equal_the_chi2_kernel(index):
    db, dense, queries = index
    m = ProjectedMatcher(db, dims=16, rerank=10)
    rows = np.array([0, 5, 77, 359, 200])
    for q in queries[:5]:
        np.testing.assert_allclose(m.exact_scores(q, rows), scoring.chi2_kernel(q, dense[rows]),
                                   rtol=1e-5)


@pytest.mark.parametrize("feature", ["chi2", "hellinger"])
def test_prepared_query_is_its_dense_feature_map_projected(index, feature):
    db, _, queries = index
    m = ProjectedMatcher(db, dims=16, rerank=10, feature=feature)
    for q in (*queries[:3], np.zeros_like(queries[0])):  # an empty frame projects to zero
        a, v = m.prepare(q)
        assert v.shape == (m.dims,)
        np.testing.assert_allclose(v, m.feature_vector(a) @ m.projection, rtol=1e-5, atol=1e-6)


def test_rerank_everything_is_exhaustive(index):
    db, dense, queries = index
    m = ProjectedMatcher(db, dims=8, rerank=len(db))
    for q in queries[:5]:
        np.testing.assert_allclose(m.scores(q), scoring.chi2_kernel(q, dense), rtol=1e-5)
    assert m.recall_at(queries[:10]) == 1.0


def test_candidates_carry_exact_scores_and_stay_on_top(index):
    db, dense, queries = index
    m = ProjectedMatcher(db, dims=16, rerank=20)
    for q in queries[:10]:
        top, _ = m.candidates(q)
        s = m.scores(q)
        exact = scoring.chi2_kernel(q, dense)
        np.testing.assert_allclose(s[top], exact[top], rtol=1e-5)
        others = np.setdiff1d(np.arange(len(db)), top)
        assert s[others].max() <= s[top].min() + 1e-12
        res = m.query(q, k=3)
        assert res.matches[0].row == top[np.argmax(exact[top])]
        assert 0.0 <= res.confidence <= 1.0 and res.scores.shape == (len(db),)


def test_compact_scores_find_the_exact_best_most_of_the_time(index):
    db, _, queries = index
    m = ProjectedMatcher(db, dims=32, rerank=30)
    assert m.recall_at(queries) >= 0.9
    # and the answers are places as near as the exhaustive search's
    exact = Matcher(db)
    place = (np.arange(len(db)) % 60) * 30 // 60
    q_place = np.arange(len(queries)) * 30 // len(queries)
    fast_ok = [place[m.query(q).matches[0].row] == p for q, p in zip(queries, q_place, strict=True)]
    exact_ok = [place[exact.query(q).matches[0].row] == p
                for q, p in zip(queries, q_place, strict=True)]
    assert np.mean(exact_ok) > 0.9 and np.mean(fast_ok) >= np.mean(exact_ok) - 0.05


def test_route_restriction(index):
    db, dense, queries = index
    m = ProjectedMatcher(db, dims=16, rerank=15)
    exact = Matcher(db)
    for q in queries[:5]:
        res = m.query(q, route="C2")
        assert res.route == "C2"
        assert np.all(np.isinf(res.scores[db.routes == "C1"]))
        best = exact.query(q, route="C2")
        assert res.matches[0].score <= best.matches[0].score * (1 + 1e-6)
    with pytest.raises(ConfigError, match="C9"):
        m.query(queries[0], route="C9")


def test_projection_spans_the_leading_directions():
    rng = np.random.default_rng(1)
    basis = np.linalg.qr(rng.normal(size=(50, 3)))[0]
    x = (rng.normal(size=(400, 3)) * [10, 5, 2]) @ basis.T + 0.01 * rng.normal(size=(400, 50))
    p = fit_projection(x.astype(np.float32), 3)
    assert p.shape == (50, 3)
    np.testing.assert_allclose(np.linalg.svd(basis.T @ p, compute_uv=False), 1.0, atol=1e-3)


def test_refusals(index):
    db, _, queries = index
    m = ProjectedMatcher(db, dims=8, rerank=5)
    with pytest.raises(ModelError, match="400"):
        m.query(np.ones(10))
    with pytest.raises(ModelError, match="non-negative"):
        m.scores(-queries[0])
    with pytest.raises(ConfigError, match="dims"):
        ProjectedMatcher(db, dims=0)
    vlad = type(db)(**{**db.__dict__, "model": {**db.model, "scoring": "hellinger"}})
    with pytest.raises(ConfigError, match="hellinger"):
        ProjectedMatcher(vlad)


def test_projected_kernel_matrix(index):
    from edge.index.fast import projected_kernel

    _, dense, queries = index
    k = projected_kernel(queries[:6], dense, dims=16, rerank=len(dense))
    assert k.shape == (6, len(dense)) and k.dtype == np.float32
    exact = np.stack([scoring.chi2_kernel(q, dense) for q in queries[:6]])
    np.testing.assert_allclose(k, exact, rtol=1e-5)
    fast = projected_kernel(queries, dense, dims=16, rerank=20)
    assert np.mean(np.argmax(fast, axis=1) == np.argmax(
        np.stack([scoring.chi2_kernel(q, dense) for q in queries]), axis=1)) >= 0.8
    with pytest.raises(ModelError, match="same vocabulary"):
        projected_kernel(queries[:, :10], dense)


def test_chi2_feature_map_approximates_the_kernel_terms():
    from edge.index.fast import feature_map

    x = np.array([0.01, 0.05, 0.2, 0.5, 1.0], np.float32)
    f = feature_map(x)
    assert f.shape == (5, 3)
    exact = 2 * np.outer(x, x) / (x[:, None] + x[None, :])
    near = np.abs(np.log(x[:, None] / x[None, :])) <= np.log(10.0)  # within a decade
    np.testing.assert_allclose((f @ f.T)[near], exact[near], rtol=0.1)
    np.testing.assert_allclose(feature_map(x, "hellinger")[:, 0] ** 2, x, rtol=1e-6)


def test_both_feature_maps_serve_queries(index):
    db, dense, queries = index
    for feature in ("chi2", "hellinger"):
        m = ProjectedMatcher(db, dims=16, rerank=30, feature=feature)
        assert m.recall_at(queries[:20]) >= 0.8
    with pytest.raises(ConfigError, match="feature"):
        ProjectedMatcher(db, feature="cosine")


def test_full_query_reports_the_sampled_median_as_reference(index):
    db, _, queries = index
    m = ProjectedMatcher(db, dims=8, rerank=10, reference_rows=64)
    res = m.query(queries[0])
    s = m.scores(queries[0])
    assert res.reference == pytest.approx(float(np.median(s[m._ref_rows])))
    assert len(m._ref_rows) == min(64, len(db))
    assert abs(res.reference - float(np.median(s))) < 0.2 * (s.max() - np.median(s))


def test_projection_cache_round_trip_and_invalidation(index, tmp_path, capsys):
    db, _, queries = index
    cache = tmp_path / "site.sqlite.proj.npz"
    first = ProjectedMatcher(db, dims=16, rerank=10, cache=cache)
    assert first.cache_status == "saved" and cache.is_file()
    again = ProjectedMatcher(db, dims=16, rerank=10, cache=cache)
    assert again.cache_status == "loaded"
    np.testing.assert_array_equal(again._z, first._z)
    for q in queries[:3]:
        np.testing.assert_array_equal(again.scores(q), first.scores(q))
    # other parameters or other rows: fitted again, and the file now holds those
    assert ProjectedMatcher(db, dims=8, rerank=10, cache=cache).cache_status == "saved"
    from edge.index.store import EncodingSet

    fewer = EncodingSet(model=db.model, kind="sparse", dim=db.dim, frame_ids=db.frame_ids[:-1],
                        frame_idx=db.frame_idx[:-1], pass_ids=db.pass_ids[:-1],
                        routes=db.routes[:-1], positions=db.positions[:-1],
                        indptr=db.indptr[:-1], words=db.words[:db.indptr[-2]],
                        values=db.values[:db.indptr[-2]])
    assert ProjectedMatcher(fewer, dims=8, rerank=10, cache=cache).cache_status == "saved"
    cache.write_bytes(b"not an npz")  # damaged: fitted again, never an error
    assert ProjectedMatcher(db, dims=8, rerank=10, cache=cache).cache_status == "saved"
    (tmp_path / "a-file").write_text("")  # a directory that cannot be made, even by root
    m = ProjectedMatcher(db, dims=8, rerank=10, cache=tmp_path / "a-file" / "p.npz")
    assert m.cache_status == "unwritable"
    assert "cannot keep the query's projection" in capsys.readouterr().err
    assert m.query(queries[0]).matches
    assert not list(tmp_path.glob("*.tmp*"))


def test_every_matcher_refuses_an_unknown_route_naming_the_index_routes(index):
    from edge.index.windowed import WindowedMatcher

    db, _, queries = index
    fast = ProjectedMatcher(db, dims=8, rerank=10)
    for m in (Matcher(db), fast, WindowedMatcher.from_matcher(fast)):
        with pytest.raises(ConfigError, match=r"route 'C9' is not in the index \(routes: C1, C2\)"):
            m.query(queries[0], route="C9")
    with pytest.raises(ConfigError, match="route 'C9'"):
        WindowedMatcher.from_matcher(fast).query(queries[0], route="C9", rows=np.arange(5))


def test_cells_histograms_of_earlier_models_are_still_sparse():
    from edge.index.codec import kind_for

    assert kind_for("ha_tree") == kind_for("ha_cells") == kind_for("ha") == "sparse"
    assert kind_for("vlad") == "dense"
