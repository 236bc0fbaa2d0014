"""Recall@k and precision-recall AUC on tiny hand-made examples."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import EvaluationError
from edge.evaluate.placerec import pr_auc, precision_recall, recall_at_k


def _scores():
    # 4 queries x 10 database frames; truth is the identity.
    s = np.zeros((4, 10))
    s[0, 0] = 0.9  # exact, confident
    s[1, 3] = 0.8  # off by 2: still correct
    s[2, 9] = 0.7  # wrong (7 away); 2nd best is right
    s[2, 2] = 0.6
    s[3, 8] = 0.5  # wrong; truth not in the top 5 (all others are ties at 0)
    return s


def test_recall_at_1_and_5():
    s = _scores()
    assert recall_at_k(s, 1) == pytest.approx(2 / 4)
    assert recall_at_k(s, 2) == pytest.approx(3 / 4)
    assert recall_at_k(s, 1, tolerance=0) == pytest.approx(1 / 4)
    # query 3: ties at 0 broken by index (stable), top 5 = [8, 0, 1, 2, 3] -> 3 is its truth
    assert recall_at_k(s, 5) == pytest.approx(1.0)


def test_precision_recall_curve_and_area():
    precision, recall, thr = precision_recall(_scores())
    # claims by confidence: correct, correct, wrong, wrong
    np.testing.assert_allclose(precision, [1, 1, 2 / 3, 1 / 2])
    np.testing.assert_allclose(recall, [0.25, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(thr, [0.9, 0.8, 0.7, 0.5])
    assert pr_auc(_scores()) == pytest.approx(0.5)


def test_a_perfect_matcher_has_unit_area():
    s = np.eye(6) + 0.01 * np.arange(6)[:, None]
    assert pr_auc(s) == pytest.approx(1.0)
    assert recall_at_k(s, 1, tolerance=0) == 1.0


def test_shape_errors_name_the_problem():
    with pytest.raises(EvaluationError, match="truth"):
        recall_at_k(np.zeros((3, 4)), 1, truth=np.zeros(2))
    with pytest.raises(EvaluationError, match="k >= 1"):
        recall_at_k(np.zeros((3, 4)), 0)
