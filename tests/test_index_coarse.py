"""Coarse cells of the projected rows (edge.index.coarse) and the windowed matcher's coarse
full searches: the same best row as a full projected search, a kidnapped wearer found again;
and the cheaper parts of the projected query keep its answers."""

from __future__ import annotations

import copy

import numpy as np
import pytest

pytestmark = pytest.mark.device

K, PLACES, PASSES, STEP_M, DRAWS, ROUTES = 300, 200, 3, 0.1, 800, 6


@pytest.fixture(scope="module")
def campus():
    """Six 20 m routes of two buildings (each its own word topics); every place its own
    word distribution, changing smoothly along the route."""
    from edge.index.store import EncodingSet

    rng = np.random.default_rng(0)
    dists, rows, routes, pos, passes = {}, [], [], [], []
    for b in range(2):
        topics = rng.gamma(0.1, 1.0, size=(24, K)) + 1e-9
        topics /= topics.sum(axis=1, keepdims=True)
        for r in range(ROUTES // 2):
            name = f"C{b * (ROUTES // 2) + r + 1}"
            raw = rng.gamma(0.2, 1.0, size=(PLACES + 8, 24))
            smooth = np.exp(-0.5 * (np.arange(-4, 5) / 1.5) ** 2)
            w = np.stack([np.convolve(raw[:, t], smooth, "valid") for t in range(24)], axis=1)
            dists[name] = (w / w.sum(axis=1, keepdims=True)) @ topics
            for p in range(PASSES):
                for i in range(PLACES):
                    rows.append(np.bincount(rng.choice(K, DRAWS, p=dists[name][i]), minlength=K))
                    routes.append(name)
                    pos.append(i * STEP_M)
                    passes.append(f"{name}_P{p}")
    x = np.array(rows, np.float32)
    nz = [np.flatnonzero(v) for v in x]
    db = EncodingSet(model={"sha256": "c" * 64, "scoring": "chi2", "encoding": "ha"},
                     kind="sparse", dim=K, frame_ids=np.arange(len(x)),
                     frame_idx=np.arange(len(x)) % PLACES, pass_ids=np.array(passes, object),
                     routes=np.array(routes, object), positions=np.array(pos),
                     indptr=np.r_[0, np.cumsum([v.size for v in nz])].astype(np.int64),
                     words=np.concatenate(nz).astype(np.uint32),
                     values=np.concatenate([v[i] for v, i in zip(x, nz, strict=True)]))
    from edge.index.fast import ProjectedMatcher

    return {"db": db, "dists": dists, "projected": ProjectedMatcher(db, dims=16, rerank=30)}


def visit(campus, route: str, place: int, rng) -> np.ndarray:
    return np.bincount(rng.choice(K, DRAWS, p=campus["dists"][route][place]),
                       minlength=K).astype(np.float32)


def test_cells_hold_every_row_once_and_round_trip(campus, tmp_path):
    from edge.index.coarse import CoarseCells

    z = campus["projected"]._z
    cells = CoarseCells.fit(z, 24, key="k1")
    assert cells.cells == 24 and cells.starts[0] == 0 and cells.starts[-1] == len(z)
    assert np.array_equal(np.sort(cells.order), np.arange(len(z)))
    assert np.all(cells.sizes > 0)
    cells.save(tmp_path / "c.npz")
    back = CoarseCells.load(tmp_path / "c.npz", "k1", len(z))
    assert np.array_equal(back.order, cells.order) and np.array_equal(back.starts, cells.starts)
    assert CoarseCells.load(tmp_path / "c.npz", "other", len(z)) is None  # another key: fit
    assert CoarseCells.load(tmp_path / "c.npz", "k1", len(z) + 1) is None
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    assert CoarseCells.load(tmp_path / "bad.npz", "k1", len(z)) is None
    every = cells.probe(np.ones(z.shape[1], np.float32), cells.cells)
    assert np.array_equal(np.sort(every), np.arange(len(z)))


def test_coarse_full_search_finds_the_full_searchs_best_row(campus):
    from edge.index.windowed import WindowedMatcher

    pm = copy.copy(campus["projected"])
    pm.probe = None  # a coarse full search re-ranks by compact score only, so does this one
    wm = WindowedMatcher.from_matcher(pm, cells=24, probes=4)
    rng = np.random.default_rng(1)
    probed, scored = 0, []
    for i in range(24):
        route = f"C{i % ROUTES + 1}"
        q = visit(campus, route, int(rng.integers(0, PLACES)), rng)
        full = pm.query(q)
        wm.reset()
        coarse = wm.query(q)
        assert coarse.rows is not None and wm.full_searches == i + 1
        scored.append(coarse.rows.size / pm.n)
        if full.matches[0].row in set(coarse.rows.tolist()):
            probed += 1
            # the full search's best row was a candidate here too (its compact rank among
            # fewer rows is no lower): the same row, or one of higher exact chi2
            assert coarse.score >= full.score - 1e-12
    assert probed >= 22, probed  # the full search's best row lies in the probed cells
    assert np.mean(scored) < 0.3  # a few cells of 24, not the index


@pytest.mark.parametrize("groups", [None, 2])
def test_coarse_windowed_localizer_finds_a_kidnapped_wearer(campus, groups):
    from edge.index.windowed import WindowedMatcher
    from edge.localize.pipeline import Localizer

    class Lookup:
        window, dim = 1, K

        def __init__(self, codes):
            self.codes = iter(codes)

        def encode(self, frames):
            return next(self.codes)

    wm = WindowedMatcher.from_matcher(campus["projected"], cells=24, probes=4, groups=groups)
    rng = np.random.default_rng(2)
    # 1.3 m/s at 15 fps is 0.87 places of 0.1 m a frame
    walk = [("C2", 20 + int(i * 0.87)) for i in range(60)] + \
        [("C5", 40 + int(i * 0.87)) for i in range(90)]  # frame 60: carried to C5, 4 m
    codes = [visit(campus, r, p, rng) for r, p in walk]
    loc = Localizer(Lookup(codes), wm, use_filter=True)
    thumb = np.zeros((117, 208, 3), np.uint8)
    out = [e for i in range(len(codes)) for e in loc.push(thumb, i / 15.0)]
    ok = np.array([e.route == r and abs(e.position_m - p * STEP_M) <= 2.0
                   for e, (r, p) in zip(out, walk, strict=True)])
    assert ok[30:60].mean() > 0.9  # locked on before the jump
    back = int(np.flatnonzero(ok[60:])[0])
    assert back <= 45, back  # found again within 3 s of walking at 15 fps
    assert ok[-30:].mean() > 0.9
    assert wm.window_searches > wm.full_searches  # tracking is windowed between full searches


def test_local_projections_score_each_row_by_its_groups_projection(campus):
    from edge.index.coarse import LocalProjections
    from edge.index.windowed import WindowedMatcher

    pm = campus["projected"]
    wm = WindowedMatcher.from_matcher(pm, cells=24, probes=4, groups=2)
    local = wm.local
    assert isinstance(local, LocalProjections) and local.groups == 2
    assert local.z.shape == pm._z.shape and set(np.unique(local.group_of)) == {0, 1}
    rng = np.random.default_rng(6)
    a, _ = wm.prepare(visit(campus, "C4", 90, rng))
    phi = wm.feature_vector(a)
    rows = rng.choice(pm.n, 500, replace=False)
    want = np.array([local.z[r] @ (phi @ local.projections[local.group_of[r]]) for r in rows])
    np.testing.assert_allclose(local.compact(phi, rows), want, rtol=1e-4, atol=1e-6)
    # each group's own projection scores the exact kernel at least as closely as the global
    exact = wm._exact(a, rows)
    glob = pm._z[rows] @ (phi @ pm.projection)
    assert np.corrcoef(local.compact(phi, rows), exact)[0, 1] >= \
        np.corrcoef(glob, exact)[0, 1] - 0.02
    with pytest.raises(Exception, match="needs coarse cells"):
        WindowedMatcher.from_matcher(pm, groups=2)


def test_a_kept_windowed_result_is_not_changed_by_the_next_query(campus):
    from edge.index.windowed import WindowedMatcher

    wm = WindowedMatcher.from_matcher(campus["projected"])
    rng = np.random.default_rng(3)
    q = visit(campus, "C1", 50, rng)
    wm.query(q)  # a full search sets the margin
    first = wm.query(q, rows=np.arange(100, 400))
    kept = first.scores.copy()
    second = wm.query(visit(campus, "C1", 120, rng), rows=np.arange(900, 1200))
    assert np.array_equal(first.scores, kept, equal_nan=True)
    assert np.all(np.isneginf(np.delete(second.scores, np.arange(900, 1200))))
    del first, kept
    third = wm.query(q, rows=np.arange(100, 400))  # the buffer is reused, reset in full
    assert np.all(np.isneginf(np.delete(third.scores, np.arange(100, 400))))
    assert np.all(np.isfinite(third.scores[100:400]))


def test_top_rows_are_argpartitions_rows():
    from edge.index.fast import top_rows

    rng = np.random.default_rng(4)
    for n, r in ((90_000, 100), (7_000, 100), (50, 100), (20_000, 1)):
        c = rng.standard_normal(n).astype(np.float32)
        want = np.sort(np.argpartition(c, max(0, n - r))[max(0, n - r):]) if r < n \
            else np.arange(n)
        assert np.array_equal(np.sort(top_rows(c, r)), want)
    c = np.zeros(20_000, np.float32)
    c[::7] = 1.0  # ties: any r of the best
    got = top_rows(c, 100)
    assert got.size == 100 and np.all(c[got] == 1.0)


def test_fast_confidence_and_near_rows_are_the_exhaustive_ones(campus):
    from edge.index.query import confidence, likelihoods

    pm = campus["projected"]
    db = campus["db"]
    rng = np.random.default_rng(5)
    for route in ("C1", None):
        q = visit(campus, "C1", 77, rng)
        res = pm.query(q, route=route)
        s = res.scores
        near = (db.routes == res.route) & (np.abs(db.positions - res.position_m) <= 2.0)
        assert np.array_equal(pm.near_rows(res.route, res.position_m, 2.0), np.flatnonzero(near))
        lik = np.zeros(len(s))
        ok = np.isfinite(s)
        lik[ok] = likelihoods(s[ok], 8.0, res.reference)
        assert res.confidence == pytest.approx(confidence(lik, near), rel=1e-5)


def test_a_coarse_full_search_re_ranks_the_word_probes_rows(campus):
    from edge.index.windowed import WindowedMatcher

    pm = campus["projected"]
    assert pm.probe is not None
    wm = WindowedMatcher.from_matcher(pm, cells=24, probes=2)
    rng = np.random.default_rng(3)
    q = visit(campus, "C2", 40, rng)
    a, _ = wm.prepare(q)
    found = wm.probe.top(a, wm.rerank, wm.probe_words)
    res = wm.query(q)
    assert set(found.tolist()) <= set(res.rows.tolist())  # added to the probed cells' rows
    assert res.rows.size == np.unique(res.rows).size
    # those reaching the lowest exact score of the compact candidates keep their exact score
    from edge.index.fast import top_rows

    c = wm._z[res.rows] @ wm.prepare(q)[1]
    low = wm.exact_scores(q, res.rows[top_rows(c, wm.rerank)]).min()
    exact = wm.exact_scores(q, found)
    assert (exact >= low).any()
    np.testing.assert_allclose(res.scores[found[exact >= low]], exact[exact >= low], rtol=1e-6)
    assert np.all(res.scores[found[exact < low]] <= low + 1e-12)  # the others: not re-ranked
    assert not wm._mark.any()  # the marks are cleared for the next search
    wm.reset()
    on_c3 = wm.query(q, route="C3")
    assert set(wm.db.routes[on_c3.rows]) == {"C3"}
    mine = found[wm.db.routes[found] == "C3"]
    assert set(mine.tolist()) <= set(on_c3.rows.tolist())
