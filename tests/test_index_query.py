"""Index queries equal brute-force scoring with edge.scoring."""

from __future__ import annotations

import numpy as np
import pytest

from edge import scoring
from edge.errors import ConfigError, ModelError
from edge.index import Matcher, likelihoods, open_index

pytestmark = pytest.mark.device


def make_index(path, kind, n_passes=3, n_frames=40, dim=300, seed=0):
    """An index of ``n_passes`` passes over two routes with random encodings."""
    rng = np.random.default_rng(seed)
    encoding, score = {"ha": ("ha", "chi2"), "vlad": ("vlad", "hellinger"),
                       "lw": ("none", "euclidean")}[kind]
    sha = f"{kind:0<64}"
    truth = {}
    with open_index(path, create=True) as ix:
        ix.add_model(sha, method="sf_gabor", encoding=encoding, scoring=score, dim=dim)
        for route in ("C1", "C2"):
            for p in range(n_passes):
                pid = f"{route}_P{p + 1:02d}"
                t = np.arange(n_frames) * 0.2
                pos = np.linspace(0, 20, n_frames)
                meta = {"pass_id": pid, "route": route, "site": "s", "device_profile": "handheld"}
                ix.add_pass(meta, t, t + 1.7e9, pos)
                if kind == "ha":
                    enc = rng.poisson(0.3, size=(n_frames, dim)).astype(np.float32)
                elif kind == "vlad":
                    enc = rng.normal(size=(n_frames, dim)).astype(np.float32)
                else:
                    enc = rng.normal(size=(n_frames, dim)).astype(np.float32)
                ix.add_encodings(pid, sha, enc)
                truth[pid] = enc
    return sha, truth


@pytest.mark.parametrize("kind", ["ha", "vlad", "lw"])
def test_scores_equal_brute_force(tmp_path, kind):
    path = tmp_path / "site.sqlite"
    sha, truth = make_index(path, kind)
    with open_index(path) as ix:
        db = ix.load_encodings(sha)
    m = Matcher(db)
    dense = np.concatenate([truth[p] for p in sorted(truth)])
    assert np.array_equal(db.to_dense(), dense)
    rng = np.random.default_rng(5)
    for _ in range(5):
        if kind == "ha":
            q = rng.poisson(0.3, size=dense.shape[1]).astype(np.float32)
        else:
            q = rng.normal(size=dense.shape[1]).astype(np.float32)
        expected = scoring.score(m.scoring, q, dense)
        np.testing.assert_allclose(m.scores(q), expected, rtol=1e-5, atol=1e-6)
        res = m.query(q, k=4)
        assert res.matches[0].row == int(np.argmax(expected))
        assert [x.row for x in res.matches] == list(np.argsort(-expected, kind="stable")[:4])
        assert 0.0 <= res.confidence <= 1.0


def test_chi2_of_words_absent_from_the_index_is_zero(tmp_path):
    path = tmp_path / "site.sqlite"
    sha, truth = make_index(path, "ha", dim=200)
    with open_index(path) as ix:
        db = ix.load_encodings(sha)
    dense = db.to_dense()
    unused = np.flatnonzero(dense.sum(axis=0) == 0)
    q = np.zeros(200, np.float32)
    if unused.size:
        q[unused] = 3.0
        assert not Matcher(db).scores(q).any()
    q[:] = 0
    assert not Matcher(db).scores(q).any()     # an empty histogram matches nothing


def test_query_finds_its_own_frame_and_route(tmp_path):
    path = tmp_path / "site.sqlite"
    sha, truth = make_index(path, "ha")
    with open_index(path) as ix:
        db = ix.load_encodings(sha)
    m = Matcher(db)
    q = truth["C2_P02"][17]
    res = m.query(q)
    assert res.route == "C2"
    assert res.matches[0].pass_id == "C2_P02" and res.matches[0].frame_idx == 17
    assert res.position_m == pytest.approx(np.linspace(0, 20, 40)[17])
    within = m.query(q, route="C1")
    assert within.route == "C1" and all(x.route == "C1" for x in within.matches)
    assert within.score < res.score


def test_load_restricts_routes_and_excludes_passes(tmp_path):
    path = tmp_path / "site.sqlite"
    sha, _ = make_index(path, "vlad")
    with open_index(path) as ix:
        db = ix.load_encodings(sha, routes=["C1"], exclude_passes=["C1_P02"])
    assert set(db.routes) == {"C1"} and set(db.pass_ids) == {"C1_P01", "C1_P03"}


def test_query_errors(tmp_path):
    path = tmp_path / "site.sqlite"
    sha, _ = make_index(path, "ha", dim=50)
    with open_index(path) as ix:
        m = Matcher(ix.load_encodings(sha))
    with pytest.raises(ModelError, match="50"):
        m.scores(np.ones(49))
    with pytest.raises(ConfigError, match="C9"):
        m.query(np.ones(50), route="C9")
    with pytest.raises(ModelError, match="non-negative"):
        m.scores(-np.ones(50))


def test_likelihoods_are_scale_free():
    s = np.array([0.1, 0.5, 0.2, 0.9, 0.3])
    a = likelihoods(s)
    assert a.max() == 1.0 and np.argmax(a) == 3
    np.testing.assert_allclose(likelihoods(10 * s - 3), a)
    assert np.all(likelihoods(np.zeros(4)) == 1.0)


def test_hellinger_in_place_saves_the_copy(tmp_path):
    path = tmp_path / "site.sqlite"
    sha, truth = make_index(path, "vlad", dim=64)
    with open_index(path) as ix:
        db = ix.load_encodings(sha)
    raw = db.dense.copy()
    q = raw[5]
    a = Matcher(db).scores(q)
    np.testing.assert_array_equal(db.dense, raw)           # the default leaves db alone
    b = Matcher(db, copy=False).scores(q)
    np.testing.assert_allclose(a, b, rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(db.dense, axis=1), 1.0, rtol=1e-5)
