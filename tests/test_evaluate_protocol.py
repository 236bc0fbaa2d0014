"""The evaluation protocol on inputs whose answer is known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import EvaluationError
from edge.evaluate import protocol as P


def test_bins_follow_nearest_centre_with_overflow_in_last_bin():
    h = 5000.0 / 99  # centre spacing, cm
    e = np.array([0.0, h / 2 - 1e-6, h / 2, 4999.0, 5000.0, 1e6])
    assert P.bin_index(e).tolist() == [0, 0, 1, 99, 99, 99]


def test_all_errors_zero_gives_the_maximum_auc_99():
    s = P.summarise(np.zeros(500), runs=20, draws=1000, seed=1)
    assert s.auc_min == s.auc_max == pytest.approx(99.0)
    assert s.mean_cm == 0.0 and s.std_cm == 0.0


def test_all_errors_beyond_50m_give_auc_one_half():
    # CDF = [0, ..., 0, 1]; the trapezoid over the last step is 0.5.
    s = P.summarise(np.full(300, 5000.0) + np.arange(300), runs=10, draws=500)
    assert s.auc_min == s.auc_max == pytest.approx(0.5)


def test_half_zero_half_far_gives_49_75():
    # CDF = 0.5 for 99 bins then 1: 98 * 0.5 + (0.5 + 1) / 2 = 49.75.
    e = np.r_[np.zeros(1000), np.full(1000, 9000.0)]
    assert P.auc(P.cdf_of(e)) == pytest.approx(49.75)
    s = P.summarise(e, runs=200, draws=10_000, seed=3)
    assert s.auc_min < 49.75 < s.auc_max
    assert s.auc_mean == pytest.approx(49.75, abs=0.1)
    assert s.mean_cm == pytest.approx(4500.0) and s.std_cm == pytest.approx(4500.0)


def test_bootstrap_is_seeded_and_has_the_requested_shape():
    e = np.random.default_rng(0).exponential(150.0, 800)
    a = P.bootstrap_cdfs(e, runs=7, draws=300, seed=5)
    b = P.bootstrap_cdfs(e, runs=7, draws=300, seed=5)
    assert a.shape == (7, 100)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.diff(a, axis=1) >= 0) and np.allclose(a[:, -1], 1.0)
    assert not np.array_equal(a, P.bootstrap_cdfs(e, runs=7, draws=300, seed=6))


def test_leave_one_journey_out_never_trains_on_the_query():
    splits = P.leave_one_journey_out({"C2": ["C2_P02", "C2_P01", "C2_P03"], "C1": ["a", "b"]})
    assert [(r, q) for r, q, _ in splits] == [
        ("C1", "a"), ("C1", "b"), ("C2", "C2_P01"), ("C2", "C2_P02"), ("C2", "C2_P03")
    ]
    for route, query, train in splits:
        assert query not in train
        assert len(train) == (1 if route == "C1" else 2)


def test_leave_one_journey_out_rejects_single_pass_routes():
    with pytest.raises(EvaluationError, match="C9"):
        P.leave_one_journey_out({"C9": ["only"]})


def test_best_match_errors_in_centimetres():
    scores = np.array([[0.1, 0.9, 0.2], [0.8, 0.1, 0.3]])
    best, err = P.best_match_errors(scores, np.array([1.0, 2.0]), np.array([0.0, 1.5, 3.0]))
    assert best.tolist() == [1, 0]
    np.testing.assert_allclose(err, [50.0, 200.0])
    with pytest.raises(EvaluationError, match="kernel shape"):
        P.best_match_errors(scores, np.zeros(3), np.zeros(3))


def test_random_auc_matches_its_analytic_value():
    # RANDOM on a 40 m corridor walked at constant speed: query and match
    # positions are independent uniforms, F(d) = 2d/L - (d/L)^2.
    length = 40.0
    expected = P.expected_auc(P.random_error_cdf(length))
    # Hand check of the law: the CDF integral over [0, 50 m] per metre bin
    # is about 99 * (1 - mean(min(E, 50)) / 50) = 99 * (1 - (L/3)/50).
    assert expected == pytest.approx(99 * (1 - (length / 3) / 50), abs=0.6)
    rng = np.random.default_rng(11)
    q = rng.uniform(0, length, 400)
    db = rng.uniform(0, length, 3000)
    _, err = P.best_match_errors(P.random_scores(q.size, db.size, seed=2), q, db)
    s = P.summarise(err, runs=200, draws=10_000, seed=0)
    assert s.auc_mean == pytest.approx(expected, abs=1.0)
    assert s.mean_cm == pytest.approx(length * 100 / 3, rel=0.08)


def test_bad_errors_are_rejected():
    with pytest.raises(EvaluationError, match="non-negative"):
        P.bin_index(np.array([-1.0]))
    with pytest.raises(EvaluationError, match="no errors"):
        P.summarise(np.array([]))
