"""The dense grid, the 17 pooling lobes, pooling, normalisation and temporal windows."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from edge.descriptors import lobes, temporal
from edge.errors import ConfigError, InputDataError


@pytest.mark.parametrize(
    "border, expected", [(6, (35, 65)), (9, (33, 63))]
)
def test_grid_counts_on_thumbnails(border, expected):
    rows, cols = lobes.grid_shape(117, 208, border)
    assert (rows, cols) == expected
    pts = lobes.dense_grid(117, 208, border)
    assert pts.shape == (rows * cols, 2)
    # 1-based p kept when border < p < size - border, stride 3 from p = 1
    for axis, size in ((0, 117), (1, 208)):
        p = np.unique(pts[:, axis]) + 1
        expect = [v for v in range(1, size + 1, 3) if border < v < size - border]
        assert p.tolist() == expect


def test_grid_is_row_major():
    pts = lobes.dense_grid(117, 208, 6)
    assert pts[0].tolist() == [6, 6] and pts[1].tolist() == [6, 9] and pts[65].tolist() == [9, 6]


@pytest.mark.parametrize("kwargs", [{"border": -1}, {"stride": 0}, {"border": 60}])
def test_grid_rejects_bad_parameters(kwargs):
    params = {"border": 6, "stride": 3} | kwargs
    with pytest.raises(ConfigError, match="border|stride"):
        lobes.grid_axis(117, **params)


@given(n=st.integers(1, 30), start=st.integers(-70, 30), length=st.integers(1, 80))
def test_symmetric_indices_fold_like_numpy(n, start, length):
    before, after = max(0, -start), max(0, start + length - n)
    padded = np.pad(np.arange(n), (before, after), mode="symmetric")
    got = lobes.symmetric_indices(n, start, start + length)
    assert np.array_equal(got, padded[start + before:start + before + length])


def test_symmetric_indices_match_numpy_symmetric_pad():
    for n in (1, 2, 5, 11):
        x = np.arange(n)
        padded = np.pad(x, (13, 13), mode="symmetric")
        assert np.array_equal(lobes.symmetric_indices(n, -13, n + 13), padded)


@pytest.mark.parametrize("form", lobes.LOBE_FORMS)
def test_lobes_are_17_l1_normalised_non_negative(form):
    lb = lobes.pooling_lobes(form=form)
    assert lb.shape == (17, 11, 11)
    assert (lb >= 0).all()
    np.testing.assert_allclose(lb.sum(axis=(1, 2)), 1.0, atol=1e-12)


def test_centre_lobe_peaks_at_centre_and_is_isotropic():
    c = lobes.pooling_lobes()[0]
    assert np.unravel_index(c.argmax(), c.shape) == (5, 5)
    np.testing.assert_allclose(c, c.T, atol=1e-15)
    np.testing.assert_allclose(c, c[::-1, ::-1], atol=1e-15)


def test_outer_lobes_point_their_way():
    lb = lobes.pooling_lobes()
    y, x = np.mgrid[-5:6, -5:6]
    radii = np.zeros((2, 8))
    for n in range(len(lobes.RHOS)):
        for m in range(8):
            lobe = lb[1 + 8 * n + m]
            cy, cx = (lobe * y).sum(), (lobe * x).sum()  # centre of mass; y points down
            angle = np.degrees(np.arctan2(cy, cx)) % 360
            assert min(abs(angle - 45 * m), 360 - abs(angle - 45 * m)) < 1.0
            radii[n, m] = np.hypot(cy, cx)
    assert radii[1].min() > radii[0].max()  # rho = 0.6 lies outside rho = 0.45


def test_antialiased_resize_differs_from_plain_sampling():
    a = lobes.pooling_lobes(antialias=True)
    b = lobes.pooling_lobes(antialias=False)
    assert np.abs(a - b).max() > 1e-3  # the option is real
    assert np.abs(a - b).max() < 0.05  # and both are lobes of the same shape


def test_resize_matrix_rows_are_weights():
    w = lobes._resize_matrix(220, 11, True)
    assert w.shape == (11, 220)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w, w[::-1, ::-1], atol=1e-15)  # symmetric geometry


def test_pool_is_a_convolution_sampled_on_the_grid():
    from scipy.signal import convolve2d

    rng = np.random.default_rng(1)
    ch = rng.random((2, 20, 23))
    lb = lobes.pooling_lobes()
    rows, cols = np.array([0, 7, 19]), np.array([2, 11, 22])
    out = lobes.pool(ch, lb, rows, cols)
    assert out.shape == (9, 17 * 2)
    for c in range(2):
        padded = np.pad(ch[c], 5, mode="symmetric")
        for k in range(17):
            full = convolve2d(padded, lb[k], mode="valid")
            np.testing.assert_allclose(out[:, k * 2 + c], full[np.ix_(rows, cols)].ravel())


def test_normalise_rows_units_and_zero_rows():
    d = np.array([[3.0, 4.0], [1e-5, 0.0], [0.0, 0.0]])
    out = lobes.normalise_rows(d, 1e-3)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [[0.6, 0.8], [0, 0], [0, 0]])
    with pytest.raises(ConfigError, match="eps"):
        lobes.normalise_rows(d, 0.0)


@pytest.mark.parametrize(
    "frames, match",
    [
        (np.zeros((2, 117, 208, 3), np.uint8), r"shape \(2, 117, 208, 3\)"),
        (np.zeros((1, 117, 208), np.uint8), r"shape \(1, 117, 208\)"),
        (np.zeros((1, 117, 208, 4), np.uint8), r"shape \(1, 117, 208, 4\)"),
        (np.zeros((1, 117, 208, 3), np.float32), "dtype float32"),
        ([[0]], "NumPy array"),
    ],
)
def test_check_frames_names_the_problem(frames, match):
    with pytest.raises(InputDataError, match=match):
        lobes.check_frames(frames, 1, "sf_gabor")


# ---------------------------------------------------------------- temporal windows
def test_window_indices_inside_the_pass():
    assert temporal.window_indices(100, 50, 5).tolist() == [48, 49, 50, 51, 52]
    assert temporal.window_indices(100, 50, 1).tolist() == [50]


def test_window_indices_at_the_ends():
    assert temporal.window_indices(10, 0, 5).tolist() == [1, 0, 0, 1, 2]
    assert temporal.window_indices(10, 9, 5).tolist() == [7, 8, 9, 9, 8]
    assert temporal.window_indices(10, 0, 5, "replicate").tolist() == [0, 0, 0, 1, 2]
    assert temporal.window_indices(10, 9, 5, "replicate").tolist() == [7, 8, 9, 9, 9]
    # passes shorter than half a window fold repeatedly
    assert temporal.window_indices(2, 0, 7).tolist() == [1, 1, 0, 0, 1, 1, 0]
    assert temporal.window_indices(1, 0, 5).tolist() == [0] * 5


def test_window_equals_symmetric_padding_of_the_pass():
    n, window = 7, 5
    padded = np.pad(np.arange(n), window // 2, mode="symmetric")
    for i in range(n):
        assert np.array_equal(temporal.window_indices(n, i, window), padded[i:i + window])


def test_pad_window_on_arrays_and_lists():
    frames = np.arange(6, dtype=np.uint8)[:, None, None, None] * np.ones((1, 4, 5, 3), np.uint8)
    w = temporal.pad_window(frames, 0, 3)
    assert w.shape == (3, 4, 5, 3) and w[:, 0, 0, 0].tolist() == [0, 0, 1]
    w2 = temporal.pad_window(list(frames), 5, 3, mode="replicate")
    assert w2[:, 0, 0, 0].tolist() == [4, 5, 5]


def test_window_errors():
    with pytest.raises(InputDataError, match="frame index 10 is outside the pass of 10"):
        temporal.window_indices(10, 10, 5)
    with pytest.raises(ConfigError, match="'wrap'"):
        temporal.window_indices(10, 0, 5, "wrap")
    with pytest.raises(InputDataError, match="no frames"):
        temporal.pad_window([], 0, 5)


def test_lobes_are_fresh_copies():
    a = lobes.pooling_lobes()
    a[:] = 0
    assert lobes.pooling_lobes().sum() == pytest.approx(17.0)
