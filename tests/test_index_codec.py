"""Encoding blobs round-trip exactly (Hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from edge.errors import IndexStoreError
from edge.index import codec

finite32 = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_subnormal=False, width=32)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float32, st.integers(1, 600),
              elements=st.one_of(st.just(0.0), st.floats(0, 5000, width=32, allow_subnormal=False))))
def test_sparse_round_trip(v):
    words, counts, nnz = codec.pack_sparse(v)
    assert nnz == np.count_nonzero(v) and len(words) == len(counts) == 4 * nnz
    np.testing.assert_array_equal(codec.unpack_sparse(words, counts, v.size), v)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float32, st.integers(1, 600), elements=finite32))
def test_dense_round_trip(v):
    np.testing.assert_array_equal(codec.unpack_dense(codec.pack_dense(v), v.size), v)


def test_damaged_blobs_are_reported():
    w, c, _ = codec.pack_sparse(np.array([0, 3, 0, 1], np.float32))
    with pytest.raises(IndexStoreError, match="inconsistent"):
        codec.unpack_sparse(w, c[:-4], 4)
    with pytest.raises(IndexStoreError, match="dimension 2"):
        codec.unpack_sparse(w, c, 2)
    with pytest.raises(IndexStoreError, match="expected 5"):
        codec.unpack_dense(codec.pack_dense(np.ones(4)), 5)
    assert codec.kind_for("ha") == "sparse" and codec.kind_for("vlad") == "dense"
