"""LW_COLOR reference: shape, norms, kernels, layout, invariances and errors."""

from __future__ import annotations

import numpy as np
import pytest

from edge.descriptors import get_method, lw_color
from edge.errors import ConfigError, InputDataError


def _window(seed=0, h=117, w=208):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (3, h, w, 3), dtype=np.uint8)


def test_registry_and_constants():
    assert get_method("lw_color") is lw_color
    assert lw_color.DIM == 144 and lw_color.WINDOW == 3
    np.testing.assert_allclose(lw_color.grid_points(), [[58.0, 103.5]])


@pytest.mark.parametrize(("h", "w"), [(117, 208), (30, 41)])
def test_shape_and_unit_norm(h, w):
    d = lw_color.describe(_window(1, h, w))
    assert d.shape == (1, 144) and d.dtype == np.float32
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-6)


def test_static_flat_scene_is_zero():
    d = lw_color.describe(np.full((3, 117, 208, 3), 40, np.uint8))
    assert d.shape == (1, 144) and not np.any(d)


def test_kernels():
    k = lw_color.pooling_kernels()
    assert k.shape == (16, 117, 208) and np.all(k >= 0)
    # direction 0 points right of the centre, direction 2 (90 degrees) down the rows
    assert k[0, 58, 150] > 0 and k[0, 58, 50] == 0
    assert k[2, 100, 103] > 0 and k[2, 10, 103] == 0
    # radial profile rho^3.5 exp(-25 rho) peaks at rho = 3.5 / 25 of max(H, W)
    row = k[0, 58, 104:]
    assert abs(int(np.argmax(row)) + 0.5 - 3.5 / 25 * 208) <= 1.5
    kn = lw_color.pooling_kernels(normalise_kernels=True)
    np.testing.assert_allclose(kn.reshape(16, -1).sum(axis=1), 1.0, rtol=1e-5)


def test_layout_temporal_only_change():
    # a uniform brightening of the red channel only: x/y derivatives vanish, only (R, t) lives
    frames = np.full((3, 40, 60, 3), 100, np.uint8)
    frames[0, ..., 0], frames[2, ..., 0] = 90, 110
    d = lw_color.describe(frames).reshape(3, 3, 16)
    live = np.argwhere(np.abs(d).sum(axis=2) > 0)
    assert live.tolist() == [[0, 2]]
    assert np.all(d[0, 2] > 0)


def test_layout_spatial_ramp():
    # green grows with the column: only (G, x) is non-zero; a left-right symmetric kernel
    # pair (directions 2 and 6) pools it equally
    yy, xx = np.mgrid[:41, :61]
    frames = np.zeros((3, 41, 61, 3), np.uint8)
    frames[..., 1] = (xx * 3)[None]
    d = lw_color.describe(frames).reshape(3, 3, 16)
    assert np.argwhere(np.abs(d).sum(axis=2) > 1e-6).tolist() == [[1, 0]]
    np.testing.assert_allclose(d[1, 0, 2], d[1, 0, 6], rtol=1e-4)


def test_absolute_option():
    frames = _window(2, 30, 40)
    signed = lw_color.describe(frames)
    absolute = lw_color.describe(frames, absolute=True)
    assert np.all(absolute >= 0) and np.any(signed < 0)


def test_time_reversal_flips_only_t():
    frames = _window(3, 30, 40)
    a = lw_color.describe(frames).reshape(3, 3, 16)
    b = lw_color.describe(frames[::-1].copy()).reshape(3, 3, 16)
    np.testing.assert_allclose(a[:, :2], b[:, :2], atol=1e-6)
    np.testing.assert_allclose(a[:, 2], -b[:, 2], atol=1e-6)


@pytest.mark.parametrize(
    "frames",
    [np.zeros((1, 117, 208, 3), np.uint8), np.zeros((3, 117, 208, 3), np.float64),
     np.zeros((3, 117, 208), np.uint8), np.zeros((3, 1, 5, 3), np.uint8)],
)
def test_bad_frames(frames):
    with pytest.raises(InputDataError, match="LW_COLOR"):
        lw_color.describe(frames)


def test_bad_params():
    with pytest.raises(ConfigError, match="absolute"):
        lw_color.describe(_window(), absolute="yes")
