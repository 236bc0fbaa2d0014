"""The rare words' postings (edge.index.word_probe): the rarest words kept, the chi2 terms of a
query's rarest-weighted words summed exactly, kept beside the projection's cache, and the
projected query re-ranking what they find."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import ConfigError
from edge.index.word_probe import RareWordProbe

pytestmark = pytest.mark.device

K = 200


def _csr(seed=0, n=300):
    rng = np.random.default_rng(seed)
    p = rng.gamma(0.3, 1.0, K)
    p /= p.sum()
    rows = [np.bincount(rng.choice(K, 120, p=p), minlength=K).astype(np.float32) for _ in range(n)]
    nz = [np.flatnonzero(r) for r in rows]
    indptr = np.r_[0, np.cumsum([v.size for v in nz])].astype(np.int64)
    words = np.concatenate(nz).astype(np.uint32)
    values = np.concatenate([r[i] for r, i in zip(rows, nz, strict=True)])
    return np.stack(rows), indptr, words, values


def test_the_rarest_words_are_kept_with_normalised_values():
    dense, indptr, words, values = _csr()
    inv = 1.0 / np.linalg.norm(dense, axis=1)
    probe = RareWordProbe.build(indptr, words, values, inv, K, share=0.2, block=64)
    df = (dense > 0).sum(axis=0)
    kept = np.flatnonzero(np.diff(probe.ptr) > 0)
    assert probe.rows.size <= 0.2 * df.sum()
    assert df[kept].max() <= np.min(df[np.setdiff1d(np.flatnonzero(df), kept)])  # the rarest
    for w in kept[:20]:
        lo, hi = probe.ptr[w], probe.ptr[w + 1]
        np.testing.assert_array_equal(probe.rows[lo:hi], np.flatnonzero(dense[:, w]))  # ascending
        np.testing.assert_allclose(probe.vals[lo:hi], (dense[:, w] * inv)[dense[:, w] > 0],
                                   rtol=1e-6)
    assert np.all(probe.idf[np.setdiff1d(np.arange(K), kept)] == 0)
    whole = RareWordProbe.build(indptr, words, values, inv, K, share=0.2, block=10 ** 6)
    np.testing.assert_array_equal(whole.ptr, probe.ptr)  # blocks change nothing
    np.testing.assert_array_equal(whole.rows, probe.rows)
    np.testing.assert_array_equal(whole.vals, probe.vals)
    with pytest.raises(ConfigError, match="share"):
        RareWordProbe.build(indptr, words, values, inv, K, share=0.0)


def test_top_rows_are_those_of_the_picked_words_chi2_terms():
    dense, indptr, words, values = _csr(1)
    inv = 1.0 / np.linalg.norm(dense, axis=1)
    probe = RareWordProbe.build(indptr, words, values, inv, K, share=0.3)
    a = (dense[7] / np.linalg.norm(dense[7])).astype(np.float32)
    weight = a * probe.idf
    pick = np.argsort(-weight, kind="stable")[:5]
    pick = pick[weight[pick] > 0]
    b = dense * inv[:, None]
    terms = np.where(b[:, pick] > 0, a[pick] * b[:, pick] / (a[pick] + b[:, pick] + 1e-30), 0)
    brute = terms.sum(axis=1)
    got = probe.top(a, 10, words=5)
    assert got.size == 10 and 7 in got  # the row itself shares every picked word
    assert np.min(brute[got]) >= np.sort(brute)[-10] - 1e-6
    assert probe.top(np.zeros(K, np.float32), 10).size == 0


def test_postings_are_kept_and_refused_when_they_do_not_fit(tmp_path):
    dense, indptr, words, values = _csr(2)
    inv = 1.0 / np.linalg.norm(dense, axis=1)
    probe = RareWordProbe.build(indptr, words, values, inv, K, key="k1")
    path = tmp_path / "p.postings"
    probe.save(path)
    got = RareWordProbe.load(path, "k1", len(dense))
    assert got is not None
    np.testing.assert_array_equal(got.rows, probe.rows)
    np.testing.assert_array_equal(got.ptr, probe.ptr)
    assert RareWordProbe.load(path, "k2", len(dense)) is None  # another index's
    assert RareWordProbe.load(path, "k1", len(dense) + 1) is None
    data = bytearray(path.read_bytes())
    data[-100] ^= 0xFF  # a flipped byte in the postings: refused, built again
    path.write_bytes(bytes(data))
    assert RareWordProbe.load(path, "k1", len(dense)) is None
    path.write_bytes(b"not an array file")
    assert RareWordProbe.load(path, "k1", len(dense)) is None
    assert RareWordProbe.load(tmp_path / "missing.npz", "k1", len(dense)) is None


def test_projected_query_re_ranks_the_probes_rows_and_keeps_them_beside_its_cache(tmp_path):
    from edge.index.fast import ProjectedMatcher
    from edge.index.query import Matcher
    from edge.index.store import EncodingSet

    dense, indptr, words, values = _csr(3, n=600)
    n = len(dense)
    db = EncodingSet(model={"sha256": "d" * 64, "scoring": "chi2", "encoding": "ha"},
                     kind="sparse", dim=K, frame_ids=np.arange(n), frame_idx=np.arange(n),
                     pass_ids=np.full(n, "P", object), routes=np.full(n, "C1", object),
                     positions=np.arange(n) * 0.1, indptr=indptr, words=words, values=values)
    exact = Matcher(db)
    cache = tmp_path / "proj.npz"
    probed = ProjectedMatcher(db, dims=4, rerank=10, cache=cache)
    plain = ProjectedMatcher(db, dims=4, rerank=10, probe_words=0)
    assert probed.probe is not None and plain.probe is None
    assert (tmp_path / "proj.npz.probe-0.1.postings").is_file()
    again = ProjectedMatcher(db, dims=4, rerank=10, cache=cache)
    np.testing.assert_array_equal(again.probe.rows, probed.probe.rows)
    rng = np.random.default_rng(4)
    hits = {"probed": 0, "plain": 0}
    for row in rng.choice(n, 30, replace=False):
        q = rng.poisson(dense[row] * 0.5).astype(np.float32) + (dense[row] > 0)
        best = int(np.argmax(exact.scores(q)))
        for name, m in (("probed", probed), ("plain", plain)):
            cand, _ = m.candidates(q)
            hits[name] += best in set(cand.tolist())
            s = m.scores(q)
            np.testing.assert_allclose(s[cand], exact.scores(q)[cand], rtol=1e-5)
            assert np.all(np.delete(s, cand) <= s[cand].min())
    assert hits["probed"] > hits["plain"], hits
    with pytest.raises(ConfigError, match="probe_words"):
        ProjectedMatcher(db, probe_words=-1)
    with pytest.raises(ConfigError, match="probe_share"):
        ProjectedMatcher(db, probe_share=2.0)
