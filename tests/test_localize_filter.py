"""The temporal grid filter: motion model, convergence, route switching."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import ConfigError
from edge.localize.filter import FilterConfig, GridFilter

pytestmark = pytest.mark.device


def database(routes=("C1", "C2"), n_passes=3, length=40.0, spacing=0.2):
    r, p = [], []
    for route in routes:
        for _ in range(n_passes):
            pos = np.arange(0.0, length + 1e-9, spacing)
            r += [route] * pos.size
            p.append(pos)
    return np.array(r, dtype=object), np.concatenate(p)


def noisy_scores(rng, routes, positions, true_route, true_pos, outlier):
    """Scores peaked at the true place, or (an outlier frame) at a random wrong place."""
    if outlier:
        true_route = routes[rng.integers(routes.size)]
        true_pos = rng.uniform(0, positions.max())
    d = np.abs(positions - true_pos)
    s = np.exp(-0.5 * (d / 1.0) ** 2) * (routes == true_route)
    return s + rng.normal(0, 0.05, size=s.size)


def test_motion_moves_each_speed_exactly():
    routes, pos = database()
    f = GridFilter(routes, pos, FilterConfig(cell_m=0.25))
    for dt in (0.04, 0.37, 2.0):
        k, back = f.motion_kernel(dt)          # averaged over the speeds 0..2 m/s
        offsets = (np.arange(k.size) - back) * 0.25
        assert k.sum() == pytest.approx(1.0)
        assert (k * offsets).sum() == pytest.approx(1.0 * dt, rel=1e-9, abs=1e-12)
    pure = FilterConfig(cell_m=0.25, reinit_per_s=0, route_switch_per_s=0,
                        speed_reset_per_s=0, revert_s=0)
    f = GridFilter(routes, pos, pure)
    f.belief[:] = 0
    f.belief[20, 6] = 1.0                      # 5 m, walking at 1.5 m/s
    for _ in range(5):
        f.predict(0.2)
    cells = f.belief.sum(axis=1)
    assert (cells * f.cell_pos).sum() == pytest.approx(5.0 + 1.5, abs=0.02)


def test_speed_is_estimated_and_cadence_informs_it():
    rng = np.random.default_rng(7)
    routes, pos = database()
    f = GridFilter(routes, pos)
    for i in range(100):
        f.update(noisy_scores(rng, routes, pos, "C1", 2 + 0.1 * i, False), dt=0.1)
    assert f.estimate().speed_mps == pytest.approx(1.0, abs=0.25)
    g = GridFilter(routes, pos)
    g.update(noisy_scores(rng, routes, pos, "C1", 2, False))
    for _ in range(3):
        est = g.update(noisy_scores(rng, routes, pos, "C1", 2, False), dt=0.1, step_hz=2.5)
    assert est.speed_mps == pytest.approx(1.75, abs=0.3)   # 2.5 steps/s x 0.7 m


def test_filter_converges_and_beats_single_frame():
    rng = np.random.default_rng(3)
    routes, pos = database()
    f = GridFilter(routes, pos)
    fps, speed = 10.0, 1.2
    single, filtered, converged, route_ok = [], [], [], []
    for i in range(300):
        true = min(1.0 + speed * i / fps, 39.0)
        s = noisy_scores(rng, routes, pos, "C2", true, outlier=rng.random() < 0.3)
        best = int(np.argmax(s))
        single.append(abs(pos[best] - true) if routes[best] == "C2" else 40.0)
        est = f.update(s, dt=1 / fps)
        filtered.append(abs(est.position_m - true))
        converged.append(est.converged)
        route_ok.append(est.route == "C2")
    single, filtered = np.array(single), np.array(filtered)
    assert np.mean(filtered[50:]) < 0.5 * np.mean(single[50:])
    assert np.median(filtered[50:]) < 1.0
    assert all(converged[50:]) and all(route_ok[50:])
    assert f.estimate().uncertainty_m < 2.0


def test_filter_is_unsure_before_evidence():
    routes, pos = database()
    f = GridFilter(routes, pos)
    est = f.estimate()
    assert not est.converged and est.uncertainty_m > 5.0
    assert est.route_probability == pytest.approx(0.5, abs=0.02)


def test_filter_follows_a_switch_of_route():
    rng = np.random.default_rng(4)
    routes, pos = database()
    f = GridFilter(routes, pos)
    for i in range(100):
        f.update(noisy_scores(rng, routes, pos, "C1", 5 + 0.1 * i, False), dt=0.1)
    assert f.estimate().route == "C1"
    switched_at = None
    for i in range(200):
        est = f.update(noisy_scores(rng, routes, pos, "C2", 30 + 0.1 * i, False), dt=0.1)
        if est.route == "C2" and abs(est.position_m - (30 + 0.1 * i)) < 1.5:
            switched_at = i
            break
    assert switched_at is not None and switched_at < 50


def test_config_rejects_unknown_and_bad_values():
    with pytest.raises(ConfigError, match="cel_m"):
        FilterConfig.from_dict({"cel_m": 0.5})
    with pytest.raises(ConfigError, match="v_max"):
        FilterConfig(v_max=-1.0)
    with pytest.raises(ConfigError, match="cell_m"):
        FilterConfig(cell_m=0.0)


def test_cell_likelihood_is_the_best_rows_and_takes_a_known_reference():
    from edge.index.query import likelihoods

    rng = np.random.default_rng(3)
    routes = np.repeat(np.array(["A", "B"], object), [300, 200])
    pos = np.r_[np.sort(rng.uniform(0, 30, 300)), np.sort(rng.uniform(0, 12, 200))]
    f = GridFilter(routes, pos)
    s = rng.random(500)
    s[::7] = -np.inf  # rows a route restriction left unscored
    lik = likelihoods(s, f.config.sharpness)
    want = np.zeros(f.n_cells)
    np.maximum.at(want, f._row_cell, lik)
    np.testing.assert_allclose(f.cell_likelihoods(s), want + f.config.floor, rtol=1e-12)
    med = float(np.median(s))
    np.testing.assert_allclose(f.cell_likelihoods(s, reference=med), want + f.config.floor,
                               rtol=1e-12)
    other = f.cell_likelihoods(s, reference=med - 0.1)  # another median, another scale
    assert not np.allclose(other, want + f.config.floor)
    flat = f.cell_likelihoods(np.zeros(500))  # no row better than another: no evidence
    assert np.all(flat[f._row_cell] == 1.0 + f.config.floor)


def _move_by_convolution(f, b, kernels, k_back):
    """The motion step one route and one speed at a time (np.convolve), as a reference."""
    out = np.empty_like(b)
    for off, n in zip(f._offsets, f._sizes, strict=True):
        for s_i, kernel in enumerate(kernels):
            full = np.convolve(b[off:off + n, s_i], kernel)
            moved = full[k_back:k_back + n].copy()
            moved[0] += full[:k_back].sum()
            moved[-1] += full[k_back + n:].sum()
            out[off:off + n, s_i] = moved
    return out


@pytest.mark.parametrize("dt", [0.0, 1 / 30, 1 / 15, 0.5, 3.0])
def test_vectorised_motion_step_equals_per_route_convolution(dt):
    # routes of 1, 2 and many cells: a kernel longer than a route piles its mass on the ends
    routes = np.array(["a"] * 3 + ["b"] * 2 + ["c"] * 40 + ["d"], dtype=object)
    positions = np.r_[0.0, 0.1, 0.2, 0.0, 0.6, np.linspace(0, 19.5, 40), 0.0]
    f = GridFilter(routes, positions)
    rng = np.random.default_rng(3)
    b = rng.random((f.n_cells, f.speeds.size))
    _, kernels, k_back = f._motion(dt)
    np.testing.assert_allclose(f._move(b, kernels, k_back),
                               _move_by_convolution(f, b, kernels, k_back), rtol=1e-12, atol=1e-15)
    assert f._move(b, kernels, k_back).sum() == pytest.approx(b.sum(), rel=1e-12)  # nothing lost
    y = rng.random(b.shape)
    lhs = float((f._move(b, kernels, k_back) * y).sum())
    rhs = float((b * f._move_adjoint(y, kernels, k_back)).sum())
    assert lhs == pytest.approx(rhs, rel=1e-12)


def test_elapsed_seconds_sum_the_updates_time_steps_and_reset():
    f = GridFilter(np.array(["A"] * 50), np.arange(50) * 0.5)
    scores = np.zeros(50)
    f.update(scores, dt=None)  # the first frame has no time step
    for dt in (0.1, 0.05, 0.0, 0.2):
        f.update(scores, dt=dt)
    assert f.elapsed_s == pytest.approx(0.35)
    f.reset()
    assert (f.frames, f.elapsed_s) == (0, 0.0)


def test_speed_prior_is_a_copy():
    f = GridFilter(np.array(["A"] * 10), np.arange(10) * 0.5)
    prior = f.speed_prior
    prior[:] = 0
    assert f.speed_prior.sum() == pytest.approx(1.0)
    assert f.speeds[-1] == pytest.approx(f.config.v_max)


def test_heaviest_rows_come_from_the_heaviest_cells_first():
    routes, positions = database(length=10.0)
    f = GridFilter(routes, positions)
    f.belief[:] = 0
    c2 = f.cell_route.tolist().index(1)
    heavy = (c2 + 4, 3, c2 + 10)  # C2 at 2 m, C1 at 1.5 m, C2 at 5 m (cells of 0.5 m)
    for cell, mass in zip(heavy, (0.6, 0.3, 0.1), strict=True):
        f.belief[cell, 0] = mass
    of_cell = [np.flatnonzero(f._row_cell == c) for c in heavy]
    n0 = of_cell[0].size
    rows = f.heaviest_rows(n0 + of_cell[1].size)
    assert rows.dtype == np.int64
    assert set(rows[:n0].tolist()) == set(of_cell[0].tolist())  # the heaviest cell first
    assert set(rows[n0:].tolist()) == set(of_cell[1].tolist())
    assert set(routes[rows[:n0]]) == {"C2"} and set(routes[rows[n0:]]) == {"C1"}
    assert np.all(np.abs(positions[rows[:n0]] - 2.0) <= 0.25)
    assert f.heaviest_rows(3).size == 3  # the last cell's rows cut to fit
    everything = f.heaviest_rows(10 ** 6)
    assert everything.size == routes.size and np.unique(everything).size == routes.size
    assert f.heaviest_rows(0).size == 0
