"""Ground truth from the wheel log: interpolation by timestamp, clamping, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.errors import InputDataError
from edge.passes.groundtruth import positions_from_wheel


def test_linear_interpolation_between_edges():
    pos = positions_from_wheel([0.5, 1.25, 2.0], [0.0, 1.0, 2.0], [0, 4, 12], 0.1)
    assert np.allclose(pos, [0.2, 0.6, 1.2])
    assert pos.dtype == np.float64


def test_frames_outside_the_log_clamp():
    pos = positions_from_wheel([-5.0, 0.0, 10.0, 99.0], [1.0, 10.0], [3, 7], 0.5)
    assert pos.tolist() == [1.5, 1.5, 3.5, 3.5]


def test_single_sample_and_negative_ticks():
    assert positions_from_wheel([0, 1, 2], [1.0], [-4], 0.25).tolist() == [-1.0] * 3
    assert np.allclose(positions_from_wheel([1.5], [1, 2], [0, -2], 1.0), [-1.0])


def test_equal_times_use_the_count_after_all_edges():
    pos = positions_from_wheel([1.0, 1.5], [0.0, 1.0, 1.0, 2.0], [0, 1, 3, 3], 1.0)
    assert pos.tolist() == [3.0, 3.0]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(1e-3, 10), st.integers(-3, 3)), min_size=2, max_size=30),
       st.lists(st.floats(-5, 200), max_size=30), st.floats(1e-3, 2.0))
def test_positions_stay_between_neighbouring_samples(steps, frames, mpt):
    wt = np.cumsum([d for d, _ in steps])
    wk = np.cumsum([k for _, k in steps])
    pos = positions_from_wheel(frames, wt, wk, mpt)
    for f, p in zip(frames, pos, strict=True):
        j = np.searchsorted(wt, f)
        lo, hi = wk[max(j - 1, 0)], wk[min(j, wk.size - 1)]
        assert min(lo, hi) * mpt - 1e-9 <= p <= max(lo, hi) * mpt + 1e-9


@pytest.mark.parametrize(
    "args, message",
    [
        (([0], [], [], 0.1), "empty"),
        (([0], [0, 1], [0], 0.1), "2 times but 1 tick counts"),
        (([0], [0, 2, 1], [0, 1, 2], 0.1), "wheel sample 2: time 1.0 is before"),
        (([0], [0, 1], [0, 1], 0.0), "metres_per_tick=0.0"),
        (([0], [0, np.nan], [0, 1], 0.1), "NaN"),
    ],
)
def test_bad_wheel_logs(args, message):
    with pytest.raises(InputDataError, match=message):
        positions_from_wheel(*args)
