"""HOG3D reference: geometry, quantisation, symmetries and errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edge.descriptors import get_method, hog3d
from edge.errors import ConfigError, InputDataError

#: Bin permutations: time reversal flips dt, a left-right mirror flips dx.
TIME_FLIP = [1, 0, 2, 3, 5, 4]
MIRROR = [0, 1, 3, 2, 5, 4]


def _video(seed=0, h=117, w=208):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    out = []
    for t in range(hog3d.WINDOW):
        base = 128 + 90 * np.sin((xx - 2 * t) / 5.0 + yy / 11.0)
        out.append(np.clip(base[:, :, None] + rng.normal(0, 15, (h, w, 3)), 0, 255))
    return np.stack(out).astype(np.uint8)


def test_registry_and_constants():
    assert get_method("hog3d") is hog3d
    assert hog3d.DIM == 192 == 4 * 4 * 2 * 6
    assert hog3d.WINDOW == 8


def test_face_axes():
    p = hog3d.face_axes()
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, rtol=1e-6)
    dots = np.abs(p @ p.T)[~np.eye(6, dtype=bool)]
    np.testing.assert_allclose(dots, hog3d.THRESHOLD, rtol=1e-5)  # all axes are neighbours


@pytest.mark.parametrize(("h", "w", "step", "s"), [(117, 208, 3, 2), (50, 61, 4, 1), (24, 24, 3, 2)])
def test_output_shape_formula(h, w, step, s):
    d = hog3d.describe(_video(1, h, w), step=step, subblock_size=s)
    rows, cols = (h - 12 * s) // step + 1, (w - 12 * s) // step + 1
    assert d.shape == (rows * cols, 192) and d.dtype == np.float32
    assert hog3d.grid_points(h, w, step=step, subblock_size=s).shape == (rows * cols, 2)


def test_thumbnail_count_norms_and_grid():
    d = hog3d.describe(_video(2))
    assert d.shape == (1984, 192)  # "about 2000 per frame"
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    assert np.all(d >= 0)
    pts = hog3d.grid_points()
    np.testing.assert_allclose(pts[[0, 1, -1]], [[11.5, 11.5], [11.5, 14.5], [104.5, 194.5]])


def test_static_flat_video_is_zero():
    assert not np.any(hog3d.describe(np.full((8, 117, 208, 3), 60, np.uint8)))


def test_integral_video_means_match_direct_means():
    rng = np.random.default_rng(3)
    g = rng.normal(size=(3, 6, 9, 11)).astype(np.float32)
    got = hog3d.subblock_means(g, 2)
    want = (g[:, :, :-1, :-1] + g[:, :, 1:, :-1] + g[:, :, :-1, 1:] + g[:, :, 1:, 1:]) / 4
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_quantisation():
    p = hog3d.face_axes()
    # a gradient along a face axis votes for that face only, with its magnitude
    q = hog3d.quantise((5.0 * p[4]).reshape(3, 1))[:, 0]
    np.testing.assert_allclose(q, 5.0 * np.eye(6)[4], atol=1e-5)
    # any gradient keeps its magnitude; opposite gradients vote alike (half orientation)
    g = np.random.default_rng(4).normal(size=(3, 50)).astype(np.float32)
    q = hog3d.quantise(g)
    np.testing.assert_allclose(np.linalg.norm(q, axis=0), np.linalg.norm(g, axis=0), rtol=1e-5)
    np.testing.assert_allclose(hog3d.quantise(-g), q, rtol=1e-6)
    assert np.all(hog3d.quantise(np.zeros((3, 4), np.float32)) == 0)


def test_time_reversal_symmetry():
    v = _video(5, 40, 50)
    a = hog3d.describe(v).reshape(-1, 4, 4, 2, 6)
    b = hog3d.describe(v[::-1].copy()).reshape(-1, 4, 4, 2, 6)
    np.testing.assert_allclose(b, a[:, :, :, ::-1][..., TIME_FLIP], atol=1e-5)


def test_mirror_symmetry():
    v = _video(6, 39, 51)  # (51 - 24) % 3 == 0: the grid is symmetric
    rows, cols = hog3d.grid_shape(39, 51)
    a = hog3d.describe(v).reshape(rows, cols, 4, 4, 2, 6)
    b = hog3d.describe(v[:, :, ::-1].copy()).reshape(rows, cols, 4, 4, 2, 6)
    np.testing.assert_allclose(b, a[:, ::-1, :, ::-1][..., MIRROR], atol=1e-5)


def test_motion_shows_in_temporal_bins():
    # a pattern drifting right: the dt component is non-zero, so axes 0/1 and 4/5
    # (which carry t) get votes; a static copy of the centre frame gives none to dt
    drifting = _video(7, 40, 50)
    static = np.repeat(drifting[4:5], 8, axis=0)
    g = hog3d.gradients(np.stack([f.mean(axis=2) for f in static]).astype(np.float32))
    assert not np.any(g[2])
    assert np.any(hog3d.gradients(drifting.mean(axis=3).astype(np.float32))[2])
    d_moving = hog3d.describe(drifting)
    d_static = hog3d.describe(static)
    assert np.abs(d_moving - d_static).max() > 0.1


@pytest.mark.parametrize(
    "frames",
    [np.zeros((3, 117, 208, 3), np.uint8), np.zeros((8, 117, 208, 3), np.int16),
     np.zeros((8, 117, 208), np.uint8), np.zeros((8, 20, 20, 3), np.uint8)],
)
def test_bad_frames(frames):
    with pytest.raises(InputDataError, match="HOG3D"):
        hog3d.describe(frames)


@pytest.mark.parametrize("kw", [{"step": 0}, {"subblock_size": 1.5}, {"step": True}])
def test_bad_params(kw):
    with pytest.raises(ConfigError, match=next(iter(kw))):
        hog3d.describe(_video(0, 30, 30), **kw)


def test_threshold_value():
    assert hog3d.THRESHOLD == pytest.approx(1 / math.sqrt(5))
