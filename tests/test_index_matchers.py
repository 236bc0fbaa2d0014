"""The shared pieces of the three queries: top-k, confidence, likelihood, the protocol."""

from __future__ import annotations

import numpy as np
import pytest

from edge.index.query import (
    QueryMatcher,
    confidence,
    likelihood_spread_ok,
    likelihoods,
    top_k,
)

pytestmark = pytest.mark.device


def test_top_k_is_best_first_and_breaks_ties_like_argmax():
    s = np.array([0.5, 0.9, 0.1, 0.9, 0.7, 0.9])
    assert top_k(s, 1).tolist() == [int(np.argmax(s))] == [1]
    assert top_k(s, 4).tolist() == [1, 3, 5, 4]
    assert top_k(s, 99).tolist() == [1, 3, 5, 4, 0, 2]
    assert top_k(s, 0).tolist() == [1]  # at least one answer


def test_top_k_within_candidates_and_with_ids():
    s = np.array([0.2, 0.8, 0.8, 0.3])
    assert top_k(s, 2, candidates=np.array([2, 3])).tolist() == [2, 3]
    assert top_k(s, 3, candidates=np.array([2, 3])).tolist() == [1, 2, 3]  # too few: all rows
    # ties broken by the given ids (a window's global rows), not by position
    assert top_k(s, 2, ids=np.array([9, 7, 5, 3])).tolist() == [2, 1]


def test_confidence_shares_the_likelihood():
    lik = np.array([1.0, 0.5, 0.5, 0.0])
    near = np.array([True, True, False, False])
    assert confidence(lik, near) == pytest.approx(0.75)
    assert confidence(lik, near, rest=2.0) == pytest.approx(1.5 / 4.0)
    assert confidence(np.zeros(3), np.ones(3, bool)) == 0.0


def test_likelihood_with_a_known_median_and_spread():
    s = np.array([0.0, 1.0, 2.0, 4.0])
    lik = likelihoods(s, sharpness=2.0)
    assert lik.max() == 1.0 and lik[np.argmax(s)] == 1.0
    assert likelihoods(s, 2.0, median=1.5)[1] == pytest.approx(np.exp(2.0 * (-0.5 / 2.5 - 1)))
    known = likelihoods(s, 2.0, median=0.0, spread=8.0)
    assert known[-1] == pytest.approx(np.exp(2.0 * (0.5 - 1.0)))
    assert likelihoods(s, 2.0, median=4.0).tolist() == [1.0] * 4  # nothing stands out
    assert not likelihood_spread_ok(0.0) and not likelihood_spread_ok(float("nan"))
    assert not likelihood_spread_ok(None) and likelihood_spread_ok(0.1)


def test_every_query_implements_the_protocol():
    import inspect

    from edge.index.choose import QUERIES, query_name
    from edge.index.fast import ProjectedMatcher
    from edge.index.query import Matcher
    from edge.index.windowed import WindowedMatcher

    classes = (Matcher, ProjectedMatcher, WindowedMatcher)
    assert tuple(c.name for c in classes) == QUERIES
    wanted = list(inspect.signature(QueryMatcher.query).parameters)
    for cls in classes:
        params = inspect.signature(cls.query).parameters
        assert list(params)[:len(wanted)] == wanted, cls
        extra = list(params.values())[len(wanted):]  # a query's own options, all optional
        assert all(p.default is not inspect.Parameter.empty for p in extra), cls
        assert query_name(cls.__new__(cls)) == cls.name
