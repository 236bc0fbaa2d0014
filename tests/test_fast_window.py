"""Windowed queries (edge.index.windowed): the rows scored score as in a full search, full
searches keep coming, and the live Localizer finds the wearer again after a jump."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.device

K, PLACES, PASSES, STEP_M, DRAWS = 300, 200, 3, 0.1, 800


@pytest.fixture(scope="module")
def world():
    """Two 20 m routes; every place has its own word distribution, changing smoothly along the route."""
    from edge.index.store import EncodingSet

    rng = np.random.default_rng(0)
    topics = rng.gamma(0.1, 1.0, size=(24, K)) + 1e-9
    topics /= topics.sum(axis=1, keepdims=True)
    dists, rows, routes, pos = {}, [], [], []
    for r in ("C1", "C2"):
        raw = rng.gamma(0.2, 1.0, size=(PLACES + 8, 24))
        smooth = np.exp(-0.5 * (np.arange(-4, 5) / 1.5) ** 2)
        w = np.stack([np.convolve(raw[:, t], smooth, "valid") for t in range(24)], axis=1)
        dists[r] = (w / w.sum(axis=1, keepdims=True)) @ topics
        for _ in range(PASSES):
            for i in range(PLACES):
                rows.append(np.bincount(rng.choice(K, DRAWS, p=dists[r][i]), minlength=K))
                routes.append(r)
                pos.append(i * STEP_M)
    x = np.array(rows, np.float32)
    nz = [np.flatnonzero(v) for v in x]
    db = EncodingSet(model={"sha256": "e" * 64, "scoring": "chi2", "encoding": "ha"},
                     kind="sparse", dim=K, frame_ids=np.arange(len(x)),
                     frame_idx=np.arange(len(x)) % PLACES,
                     pass_ids=np.array([f"P{i // PLACES}" for i in range(len(x))], object),
                     routes=np.array(routes, object), positions=np.array(pos),
                     indptr=np.r_[0, np.cumsum([v.size for v in nz])].astype(np.int64),
                     words=np.concatenate(nz).astype(np.uint32),
                     values=np.concatenate([v[i] for v, i in zip(x, nz, strict=True)]))
    return {"db": db, "dists": dists}


def visit(world, route: str, place: int, rng) -> np.ndarray:
    return np.bincount(rng.choice(K, DRAWS, p=world["dists"][route][place]),
                       minlength=K).astype(np.float32)


class LookupEncoder:
    """Window-1 encoder whose thumbnail's first two bytes name a prepared encoding."""

    window, dim = 1, K

    def __init__(self, codes):
        self.codes = codes

    def encode(self, frames):
        return self.codes[int(frames[0, 0, 0, 0]) * 256 + int(frames[0, 0, 0, 1])]


def thumb(i: int) -> np.ndarray:
    t = np.zeros((117, 208, 3), np.uint8)
    t[0, 0, 0], t[0, 0, 1] = divmod(i, 256)
    return t


def test_windowed_scores_equal_full_scores_on_the_rows_scored(world):
    from edge.index.windowed import WindowedMatcher

    m = WindowedMatcher(world["db"], dims=16, rerank=30, probe_words=0)  # windows: no probe
    rng = np.random.default_rng(1)
    for place in (10, 120):
        q = visit(world, "C1", place, rng)
        full = m.scores(q)
        cand, _ = m.candidates(q)
        rows = np.union1d(cand, rng.choice(m.n, 300, replace=False))
        s, _, ref = m.window_scores(q, rows)
        np.testing.assert_allclose(s, full[rows], rtol=1e-5, atol=1e-6)
        best = m.query(q).matches[0].row  # a full search first: it sets the best's margin
        res = m.query(q, rows=rows)
        assert res.rows is not None
        np.testing.assert_allclose(res.scores[rows], full[rows], rtol=1e-5, atol=1e-6)
        assert np.all(np.isneginf(np.delete(res.scores, rows)))
        assert res.matches[0].row == best
        assert np.min(full) <= ref <= np.max(full)
        # exact chi2 on the re-ranked window rows
        np.testing.assert_allclose(res.scores[cand], m.exact_scores(q, cand), rtol=1e-6)


def test_window_rows_hold_the_belief_and_widen_by_the_margin(world):
    from edge.localize.filter import GridFilter

    db = world["db"]
    f = GridFilter(db.routes, db.positions)
    f.belief[:] = 0
    cell = f.cell_route.tolist().index(1) + 20  # C2 at 10 m
    f.belief[cell] = 1.0
    rows = f.window_rows(mass=0.99, margin_m=1.0)
    assert set(db.routes[rows]) == {"C2"}
    # cells of 0.5 m at 9.0 ... 11.0 m: the rows within a quarter cell of them
    assert db.positions[rows].min() == pytest.approx(8.8)
    assert db.positions[rows].max() == pytest.approx(11.2)
    assert rows.size == PASSES * 25


def track(world, matcher, places, seed=2, fps=10.0):
    """Replay a walk (route, place) per frame at ``fps`` through the live Localizer."""
    from edge.localize.pipeline import Localizer

    rng = np.random.default_rng(seed)
    codes = [visit(world, r, p, rng) for r, p in places]
    loc = Localizer(LookupEncoder(codes), matcher, use_filter=True)
    out = [e for i in range(len(codes)) for e in loc.push(thumb(i), i / fps)]
    assert len(out) == len(codes)
    return out


def full_search_frames(matcher) -> list[bool]:
    """Spy on ``matcher.query``: the list fills with whether each query searched in full
    (planned so, or a window redone in full)."""
    calls = []
    orig = matcher.query

    def spy(q, *a, rows=None, **kw):
        before = matcher.full_searches
        out = orig(q, *a, rows=rows, **kw)
        calls.append(matcher.full_searches > before)
        return out

    matcher.query = spy
    return calls


@pytest.mark.parametrize("fps", [10.0, 30.0])
def test_full_searches_come_every_half_second_at_any_frame_rate(world, fps):
    from edge.index.windowed import WindowedMatcher

    m = WindowedMatcher(world["db"], dims=16, rerank=30)  # full_every_s=0.5, no frame limit
    assert (m.full_every, m.full_every_s) == (None, 0.5)
    calls = full_search_frames(m)
    places = [("C1", min(PLACES - 1, 20 + int(i * 10 / fps))) for i in range(int(12 * fps))]
    track(world, m, places, fps=fps)
    full = np.flatnonzero(calls)
    gaps = np.diff(np.r_[full, len(calls)])
    # half a second of frames between full searches (one more: the plan sees the time the
    # filter has reached, the frame before), never longer
    assert gaps.max() <= 0.5 * fps + 1, gaps
    assert np.median(gaps[gaps > 1]) >= 0.5 * fps - 1, gaps  # and not much more often
    assert sum(not c for c in calls) > len(calls) // 2


def test_full_search_periods_are_checked():
    from edge.errors import ConfigError
    from edge.index.windowed import WINDOW_DEFAULTS, WindowedMatcher

    class _Stub:  # _window_setup's checks come before anything is read from the matcher
        n = 10

    for bad, words in (({"full_every": None, "full_every_s": None}, "both None"),
                       ({"full_every_s": 0.0}, "full_every_s must be"),
                       ({"full_every_s": "1"}, "full_every_s must be"),
                       ({"full_every": 0}, "full_every must be")):
        with pytest.raises(ConfigError, match=words):
            WindowedMatcher._window_setup(_Stub(), **{**WINDOW_DEFAULTS, **bad})


def walk(route: str, start: int, n: int) -> list[tuple[str, int]]:
    return [(route, min(PLACES - 1, start + i)) for i in range(n)]  # 1 m/s at 10 fps


def test_full_searches_come_every_full_every_frames(world):
    from edge.index.windowed import WindowedMatcher

    m = WindowedMatcher(world["db"], dims=16, rerank=30, full_every=8, full_every_s=None)
    calls = full_search_frames(m)
    out = track(world, m, walk("C1", 20, 120))
    assert calls[0]  # the first frame searches everything
    full = np.flatnonzero(calls)
    assert np.max(np.diff(np.r_[full, len(calls)])) <= 8  # never more than 8 frames apart
    assert sum(not c for c in calls) > len(calls) // 2  # mostly windowed once locked on
    err = np.abs(np.array([e.position_m for e in out]) - 2.0 - np.arange(120) * STEP_M)
    assert np.median(err[30:]) < 0.5
    assert m.window_searches + m.full_searches == len(out)  # one search a frame, in the end


def test_localization_recovers_after_a_kidnapping(world):
    from edge.index.fast import ProjectedMatcher
    from edge.index.windowed import WindowedMatcher

    places = walk("C1", 10, 60) + walk("C2", 100, 90)  # frame 60: carried to C2, 10 m
    truth_route = np.array([r for r, _ in places])
    truth_pos = np.array([p * STEP_M for _, p in places])
    results = {}
    for name, m in (("windowed", WindowedMatcher(world["db"], dims=16, rerank=30,
                                                 full_every=10, full_every_s=None)),
                    ("projected", ProjectedMatcher(world["db"], dims=16, rerank=30))):
        out = track(world, m, places)
        right = np.array([e.route for e in out]) == truth_route
        err = np.abs(np.array([e.position_m for e in out]) - truth_pos)
        results[name] = right & (err < 1.0)
    for name, ok in results.items():
        assert ok[30:60].mean() > 0.9, name  # locked on before the jump
        assert ok[-40:].mean() > 0.9, name  # and again after it
    # the windowed query is back at most two periods of full searches after the full one:
    # a periodic search's best elsewhere starts full searches only by a clear margin
    # (jump_margin), so the first may pass while the filter's belief is still moving
    back = {name: int(np.flatnonzero(ok[60:])[0]) for name, ok in results.items()}
    assert back["windowed"] <= back["projected"] + 2 * 10 + 5, back


def test_a_full_search_scores_the_filters_heaviest_rows_exactly(world):
    from edge.errors import ConfigError
    from edge.index.windowed import WindowedMatcher
    from edge.localize.filter import GridFilter

    db = world["db"]
    rng = np.random.default_rng(4)
    q = visit(world, "C1", 150, rng)  # a place far from where the belief is
    f = GridFilter(db.routes, db.positions)
    f.belief[:] = 0
    c2 = f.cell_route.tolist().index(1)
    f.belief[c2 + 20] = 0.5  # half on C2 at 10 m, half on C1 at 3 m: not converged
    f.belief[6] = 0.5
    f.belief /= f.belief.sum()
    f.frames = 1
    assert not f.estimate().converged
    heavy = f.heaviest_rows(32)
    plain = WindowedMatcher(db, dims=16, rerank=30, belief_rows=0)
    cand, _ = plain.candidates(q)
    outside = np.setdiff1d(heavy, cand)
    assert outside.size > 20  # the compact ranking alone does not re-rank them
    exact = plain.exact_scores(q, outside)
    assert plain.plan(f) is None
    before = plain.query(q).scores[outside]
    assert not np.allclose(before, exact, rtol=1e-5)  # calibrated compact scores there

    m = WindowedMatcher(db, dims=16, rerank=30)  # belief_rows=32, the default
    assert m.belief_rows == 32
    assert m.plan(f) is None
    res = m.query(q)
    assert res.rows is None and m.full_searches == 1
    np.testing.assert_allclose(res.scores[outside], exact, rtol=1e-6)
    np.testing.assert_allclose(res.scores[cand], m.exact_scores(q, cand), rtol=1e-6)
    assert res.matches[0].row == plain.query(q).matches[0].row  # the same best match
    rest = np.setdiff1d(np.arange(m.n), np.union1d(cand, outside))
    assert np.all(res.scores[rest] <= res.scores[cand].min())
    assert m.query(q).scores[outside] == pytest.approx(before)  # a query without a plan: none
    with pytest.raises(ConfigError, match="belief_rows"):
        WindowedMatcher.from_matcher(plain, belief_rows=-1)


def test_projected_query_scores_rows_asked_for_exactly(world):
    from edge.index.fast import ProjectedMatcher

    db = world["db"]
    m = ProjectedMatcher(db, dims=16, rerank=30)
    q = visit(world, "C2", 60, np.random.default_rng(5))
    extra = np.arange(0, m.n, 97)
    res = m.query(q, exact_rows=extra)
    np.testing.assert_allclose(res.scores[extra], m.exact_scores(q, extra), rtol=1e-6)
    assert res.matches[0].row == m.query(q).matches[0].row
    on_c2 = m.query(q, route="C2", exact_rows=extra)
    assert np.all(np.isneginf(on_c2.scores[extra[db.routes[extra] == "C1"]]))


def test_periodic_full_searches_skip_the_word_probe_and_lost_ones_read_it(world):
    from edge.index.windowed import WindowedMatcher

    m = WindowedMatcher(world["db"], dims=16, rerank=30, full_every=8, full_every_s=None)
    assert m.probe is not None
    reads = []
    orig = m.probe.top

    def spy(*a, **kw):
        reads.append(m.full_searches)
        return orig(*a, **kw)

    m.probe.top = spy
    places = walk("C1", 10, 60) + walk("C2", 100, 60)  # frame 60: carried to C2, 10 m
    out = track(world, m, places)
    assert 0 < len(reads) < m.full_searches  # not every full search read the probe
    before_jump = sum(1 for f in reads if f <= 5)  # the first frames, not yet converged
    assert before_jump >= 1
    assert any(f > 8 for f in reads)  # read again after the jump
    right = np.array([e.route == "C2" for e in out[60:]])
    assert right[30:].all()


def test_a_best_elsewhere_starts_full_searches_only_when_it_clearly_beats_the_estimate(world):
    from types import SimpleNamespace

    from edge.errors import ConfigError
    from edge.index.windowed import WindowedMatcher

    db = world["db"]
    m = WindowedMatcher(db, dims=16, rerank=30)  # jump_margin=0.25
    near = (db.routes == "C1") & (np.abs(db.positions - 5.0) <= 2.0)
    scores = np.full(m.n, 4.0)

    def found(best_near: float):
        scores[near] = best_near
        return m._jump(SimpleNamespace(route="C2", position_m=10.0, score=10.0,
                                       reference=5.0, scores=scores))

    m._tracked = ("C1", 5.0, 2.0)  # converged on C1 at 5 m
    assert found(9.0) is None  # 1.0 better than the estimate's best: within 0.25 x 5
    assert found(7.0) == ("C2", 10.0)  # 3.0 better: a jump
    m._tracked = None  # not converged: any full search's best counts
    assert found(9.9) == ("C2", 10.0)
    with pytest.raises(ConfigError, match="jump_margin"):
        WindowedMatcher.from_matcher(m, jump_margin=-1)
