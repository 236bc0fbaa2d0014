"""Forward-backward smoothing on the filter's grid: the transpose, the forward pass, known answers."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import ConfigError
from edge.localize.filter import FilterConfig, GridFilter
from edge.localize.smoother import read_belief, smooth


def _two_routes(cell_m: float = 0.5) -> GridFilter:
    routes = np.array(["A"] * 30 + ["B"] * 20, dtype=object)
    positions = np.r_[np.linspace(0, 14, 30), np.linspace(0, 9, 20)]
    return GridFilter(routes, positions, FilterConfig(cell_m=cell_m))


@pytest.mark.parametrize("dt, step_hz", [(0.1, None), (0.5, 1.8), (1.3, None), (0.0, 2.0)])
def test_the_adjoint_is_the_transpose_of_the_motion_model(dt, step_hz):
    flt = _two_routes()
    rng = np.random.default_rng(1)
    for _ in range(3):
        x, y = rng.random(flt.belief.shape), rng.random(flt.belief.shape)
        lhs = float((flt.transition(x, dt, step_hz) * y).sum())
        rhs = float((x * flt.transition_adjoint(y, dt, step_hz)).sum())
        assert lhs == pytest.approx(rhs, rel=1e-12)


def test_predict_is_the_normalised_transition():
    flt = _two_routes()
    rng = np.random.default_rng(2)
    b = rng.random(flt.belief.shape)
    flt.belief = b / b.sum()
    expected = flt.transition(flt.belief, 0.4)
    flt.predict(0.4)
    np.testing.assert_allclose(flt.belief, expected / expected.sum(), rtol=1e-12)


def _likelihoods(flt: GridFilter, truth: np.ndarray, informative: np.ndarray) -> np.ndarray:
    """Cell likelihoods peaked at ``truth`` on route A where ``informative``, flat elsewhere."""
    lik = np.full((len(truth), flt.n_cells), 1.0)
    on_a = flt.cell_route == 0
    for i, x in enumerate(truth):
        if informative[i]:
            lik[i, on_a] += 50.0 * np.exp(-0.5 * ((flt.cell_pos[on_a] - x) / 0.5) ** 2)
    return lik


def test_the_forward_pass_is_the_live_filter():
    flt = _two_routes()
    t = np.arange(20) * 0.5
    truth = 1.0 + 1.2 * t
    lik = _likelihoods(flt, truth, np.ones(20, bool))
    out = smooth(flt, lik, t)
    live = _two_routes()
    for i in range(20):
        if i:
            live.predict(t[i] - t[i - 1])
        post = live.belief * lik[i][:, None]
        live.belief = post / post.sum()
        live.frames += 1
        est = live.estimate()
        assert out.forward_route[i] == est.route
        assert out.forward_position_m[i] == pytest.approx(est.position_m, abs=1e-9)


def test_smoothing_fills_a_blind_stretch_from_both_ends():
    # a 14 m route walked at 1 m/s; frames 5..9 see nothing (a dark stretch)
    flt = _two_routes()
    t = np.arange(14.0)
    truth = 0.5 + t
    informative = np.ones(14, bool)
    informative[5:10] = False
    out = smooth(flt, _likelihoods(flt, truth, informative), t)
    blind = slice(5, 10)
    assert set(out.route) == {"A"}
    assert np.abs(out.position_m[blind] - truth[blind]).max() < 1.0
    forward_err = np.abs(out.forward_position_m[blind] - truth[blind])
    assert np.abs(out.position_m[blind] - truth[blind]).mean() <= forward_err.mean()
    # the frames after the stretch tell its frames where they were: tighter than forward alone
    assert out.uncertainty_m[7] < 1.5
    assert np.all(out.confidence[informative] > 0.6)


def test_smoothing_matches_brute_force_marginals():
    # a tiny grid where the full transition matrix can be built and smoothing done by hand
    routes = np.array(["A"] * 4, dtype=object)
    flt = GridFilter(routes, np.array([0.0, 1.0, 2.0, 3.0]), FilterConfig(n_speeds=3, cell_m=0.5))
    rng = np.random.default_rng(3)
    t = np.array([0.0, 0.5, 1.1, 1.6, 2.4])
    lik = rng.uniform(0.1, 1.0, (len(t), flt.n_cells))
    shape = flt.belief.shape
    size = shape[0] * shape[1]

    def matrix(dt):
        cols = [flt.transition(np.eye(size)[j].reshape(shape), dt).ravel() for j in range(size)]
        return np.array(cols).T

    prior = np.tile(flt.speed_prior / flt.n_cells, (flt.n_cells, 1)).ravel()
    alphas = []
    a = prior * np.repeat(lik[0], shape[1])
    alphas.append(a / a.sum())
    for i in range(1, len(t)):
        a = np.repeat(lik[i], shape[1]) * (matrix(t[i] - t[i - 1]) @ alphas[-1])
        alphas.append(a / a.sum())
    betas = [np.ones(size)]
    for i in range(len(t) - 2, -1, -1):
        b = matrix(t[i + 1] - t[i]).T @ (np.repeat(lik[i + 1], shape[1]) * betas[0])
        betas.insert(0, b / b.sum())
    out = smooth(flt, lik, t)
    for i in range(len(t)):
        g = (alphas[i] * betas[i]).reshape(shape)
        route, pos, unc, conf, _ = read_belief(flt, g / g.sum())
        # the forward beliefs are kept in float32
        assert out.position_m[i] == pytest.approx(pos, abs=1e-6)
        assert out.uncertainty_m[i] == pytest.approx(unc, abs=1e-6)
        assert out.confidence[i] == pytest.approx(conf, abs=1e-6)


def test_bad_inputs_are_refused():
    flt = _two_routes()
    with pytest.raises(ConfigError, match="likelihoods"):
        smooth(flt, np.ones((3, 5)), np.arange(3.0))
    with pytest.raises(ConfigError, match="never decrease"):
        smooth(flt, np.ones((3, flt.n_cells)), np.array([0.0, 2.0, 1.0]))


def test_row_weights_lower_a_rows_likelihood():
    routes = np.array(["A"] * 20, dtype=object)
    pos = np.linspace(0, 9.5, 20)
    scores = np.linspace(0, 1, 20)
    plain = GridFilter(routes, pos)
    weights = np.ones(20)
    weights[-1] = 0.5
    weighted = GridFilter(routes, pos, row_weights=weights)
    a, b = plain.cell_likelihoods(scores), weighted.cell_likelihoods(scores)
    cell = plain._row_cell[-1]
    floor = plain.config.floor
    assert (b[cell] - floor) == pytest.approx(0.5 * (a[cell] - floor), rel=1e-9)
    others = np.arange(plain.n_cells) != cell
    np.testing.assert_allclose(a[others], b[others])
    rows = np.arange(20)
    np.testing.assert_allclose(weighted.cell_likelihoods(scores, rows=rows)[cell] - floor,
                               0.5 * (plain.cell_likelihoods(scores, rows=rows)[cell] - floor))
    with pytest.raises(ConfigError, match="row weights"):
        GridFilter(routes, pos, row_weights=np.zeros(20))
