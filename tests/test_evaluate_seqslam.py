"""SeqSLAM-style sequence matching and the frame filter on synthetic similarity matrices."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import EvaluationError
from edge.evaluate.groundtruth import GroundTruth
from edge.evaluate.placerec import pr_auc, recall_at_k
from edge.evaluate.seqfilter import filtered_scores
from edge.evaluate.seqslam import enhance_contrast, sequence_scores


def _noisy_route(n_q=300, n_r=300, signal=1.5, speed=1.0, seed=0):
    """Similarities of pure noise plus a weak ridge where query q sees reference speed*q."""
    rng = np.random.default_rng(seed)
    s = rng.normal(0.0, 1.0, (n_q, n_r))
    truth = np.rint(np.arange(n_q) * speed).astype(int)
    keep = truth < n_r
    s[np.arange(n_q)[keep], truth[keep]] += signal
    return s, truth


def test_seqslam_finds_the_diagonal_where_single_frames_fail():
    s, truth = _noisy_route()
    single = recall_at_k(s, 1, truth)
    seq = recall_at_k(sequence_scores(s, length=10), 1, truth)
    assert single < 0.3, single  # the ridge is too weak for one frame
    assert seq > 0.8, seq
    # the first queries have shorter lines behind them than the later ones
    assert recall_at_k(sequence_scores(s)[:5], 1, truth[:5]) < seq
    assert pr_auc(sequence_scores(s), truth) > 3 * pr_auc(s, truth)


def test_seqslam_follows_a_slower_or_faster_traversal():
    s, truth = _noisy_route(n_q=250, n_r=300, signal=2.0, speed=1.2, seed=1)
    assert recall_at_k(sequence_scores(s, velocities=(1.2,)), 1, truth) > 0.85
    # a search at speed 1 only drifts off a 1.2 ridge within ten frames: fewer found
    assert recall_at_k(sequence_scores(s, velocities=(0.6,)), 1, truth) < \
        recall_at_k(sequence_scores(s, velocities=(0.8, 1.0, 1.2)), 1, truth)


def test_seqslam_is_causal():
    s, _ = _noisy_route(n_q=60, n_r=60, seed=2)
    future = s.copy()
    future[40:] = 0.0  # change only queries after 39
    np.testing.assert_array_equal(sequence_scores(s)[:40], sequence_scores(future)[:40])


def test_contrast_enhancement_standardises_each_neighbourhood():
    rng = np.random.default_rng(3)
    s = rng.random((4, 50))
    e = enhance_contrast(s, window=5)
    q, r = 2, 20
    nb = s[q, r - 5:r + 6]
    assert e[q, r] == pytest.approx((s[q, r] - nb.mean()) / nb.std())
    # ends: the neighbourhood is cut, not wrapped
    assert e[q, 0] == pytest.approx((s[q, 0] - s[q, :6].mean()) / s[q, :6].std())
    # a query's overall brightness and contrast do not matter
    np.testing.assert_allclose(enhance_contrast(3 * s + 7, window=5), e, atol=1e-9)
    assert not enhance_contrast(np.ones((2, 9))).any()  # flat: zeros, no division by zero


def test_bad_parameters_are_refused():
    with pytest.raises(EvaluationError, match="sequence length 0"):
        sequence_scores(np.zeros((3, 3)), length=0)
    with pytest.raises(EvaluationError, match="velocities"):
        sequence_scores(np.zeros((3, 3)), velocities=(0.0,))
    with pytest.raises(EvaluationError, match="non-empty"):
        enhance_contrast(np.zeros((0, 3)))


def test_the_frame_filter_tracks_a_weak_ridge_causally():
    s, truth = _noisy_route(n_q=200, n_r=200, signal=1.5, seed=4)
    ranked, estimates, confidence = filtered_scores(s)
    assert ranked.shape == s.shape and estimates.shape == confidence.shape == (200,)
    np.testing.assert_array_equal(np.argmax(ranked, axis=1), estimates)  # the estimate ranks first
    assert ((confidence >= 0) & (confidence <= 1 + 1e-9)).all()
    assert recall_at_k(s, 1, truth) < 0.3
    assert recall_at_k(ranked, 1, truth) > 0.8
    # confident claims are the right ones: PR AUC with the filter's confidence beats single frames
    assert pr_auc(ranked, truth, confidence=confidence) > 0.7
    # causal: the first 100 estimates do not see queries 100 and later
    _, early, _ = filtered_scores(s[:100])
    np.testing.assert_array_equal(early, estimates[:100])


def test_metrics_over_queries_without_a_true_match():
    scores = np.array([[0.9, 0.1, 0.0], [0.1, 0.2, 0.8], [0.5, 0.4, 0.3]])
    gt = GroundTruth.from_sets([[0], [1], []], 3, "test")  # query 2 has no match
    assert recall_at_k(scores, 1, gt) == pytest.approx(1 / 2)   # over the two matchable queries
    assert recall_at_k(scores, 2, gt) == pytest.approx(2 / 2)
    # claims by confidence: q0 right (0.9), q1 wrong (0.8), q2 wrong (0.5) -> AP = 1/2 * 1
    assert pr_auc(scores, gt) == pytest.approx(0.5)


def _histogram_pair(n=240, k=400, draws=60, seed=7):
    """References and queries along one route: each place's words drift smoothly; a query
    is a few draws at its place, too few for one frame to tell neighbouring places apart."""
    rng = np.random.default_rng(seed)
    topics = rng.gamma(0.1, 1.0, size=(16, k)) + 1e-9
    topics /= topics.sum(axis=1, keepdims=True)
    raw = rng.gamma(0.3, 1.0, size=(n + 10, 16))
    smooth = np.exp(-0.5 * (np.arange(-5, 6) / 2.0) ** 2)
    w = np.stack([np.convolve(raw[:, t], smooth, "valid") for t in range(16)], axis=1)
    dist = (w / w.sum(axis=1, keepdims=True)) @ topics
    def draw(m):
        return np.stack([np.bincount(rng.choice(k, m, p=p), minlength=k) for p in dist])
    return draw(draws).astype(np.float32), draw(1500).astype(np.float32)


def test_the_device_filter_keeps_what_the_exact_filter_finds():
    from edge.evaluate.kernels import kernel
    from edge.evaluate.seqfilter import device_filtered_scores

    queries, refs = _histogram_pair()
    truth = np.arange(len(queries))
    exact = kernel("chi2", queries, refs)
    _, exact_est, _ = filtered_scores(exact)
    ranked, est, conf = device_filtered_scores(queries, refs)
    assert ranked.shape == exact.shape and est.shape == conf.shape == (len(queries),)
    np.testing.assert_array_equal(np.argmax(ranked, axis=1), est)
    single = np.mean(np.abs(np.argmax(exact, axis=1) - truth) <= 2)
    exact_recall = np.mean(np.abs(exact_est - truth) <= 2)
    device_recall = np.mean(np.abs(est - truth) <= 2)
    assert exact_recall > single + 0.2, (single, exact_recall)
    assert device_recall >= exact_recall - 0.05, (device_recall, exact_recall)
