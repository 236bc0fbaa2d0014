"""Scores against their definitions computed the long way."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from edge.errors import ConfigError
from edge.scoring import chi2_distance, chi2_kernel, euclidean, hellinger, l2_normalise, score

hist = arrays(np.float64, (6, 12), elements=st.integers(0, 5).map(float))


def _chi2_long(a, b):
    a = a / np.linalg.norm(a) if a.any() else a
    b = b / np.linalg.norm(b) if b.any() else b
    total = 0.0
    for x, y in zip(a, b, strict=True):
        if x + y > 0:
            total += (x - y) ** 2 / (x + y)
    return total


@settings(max_examples=50, deadline=None)
@given(hist)
def test_chi2_distance_equals_definition(db):
    q = db[0]
    expected = [_chi2_long(q, row) for row in db]
    np.testing.assert_allclose(chi2_distance(q, db), expected, atol=1e-9)


def test_chi2_kernel_uses_only_shared_words():
    q = np.array([1.0, 0, 2, 0])
    db = np.array([[0.0, 3, 0, 4], [1.0, 0, 2, 0]])
    k = chi2_kernel(q, db)
    assert k[0] == 0.0
    assert k[1] == pytest.approx(l2_normalise(q).sum())


def test_hellinger_self_similarity_is_one():
    rng = np.random.default_rng(1)
    db = rng.normal(size=(5, 16))
    s = hellinger(db[3], db)
    assert s[3] == pytest.approx(1.0)
    assert np.all(s <= 1.0 + 1e-12)


def test_euclidean_is_negative_distance():
    db = np.array([[0.0, 0], [3, 4]])
    np.testing.assert_allclose(euclidean(np.zeros(2), db), [0.0, -5.0])


def test_unknown_scoring_names_the_choices():
    with pytest.raises(ConfigError, match="unknown scoring 'cosine'.*chi2"):
        score("cosine", np.zeros(2), np.zeros((1, 2)))
