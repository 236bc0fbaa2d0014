"""ST_GABOR and ST_GAUSS references: filters, windows, shapes, invariances, errors."""

from __future__ import annotations

import numpy as np
import pytest

from edge.descriptors import filters, get_method, st_gabor, st_gauss
from edge.descriptors.temporal import pad_window
from edge.errors import ConfigError, InputDataError

# direction k * 45 deg -> 90 - k * 45 deg under a transpose (x <-> y)
AZ_T = [(2 - k) % 8 for k in range(8)]
LOBE_T = [0] + [1 + 8 * n + (2 - m) % 8 for n in range(2) for m in range(8)]


def _clip(window: int, seed: int = 0, size=(117, 208), drift: int = 1) -> np.ndarray:
    """A grey textured scene drifting right by ``drift`` px per frame: ``(window, H, W, 3) uint8``."""
    import cv2

    rng = np.random.default_rng(seed)
    h, w = size
    base = cv2.GaussianBlur(rng.random((h, w + drift * window)), (0, 0), 1.5)
    base = 30 + 180 * (base - base.min()) / np.ptp(base)
    frames = [np.round(base[:, t * drift:t * drift + w]) for t in range(window)]
    return np.repeat(np.stack(frames).astype(np.uint8)[..., None], 3, axis=3)


@pytest.fixture(scope="module")
def clips():
    return {mod: _clip(mod.WINDOW) for mod in (st_gabor, st_gauss)}


def test_registry_dimensions_and_windows():
    assert get_method("st_gabor") is st_gabor and get_method("st_gauss") is st_gauss
    assert st_gabor.DIM == 221 == 17 * 13 and st_gauss.DIM == 136 == 17 * 8
    assert st_gabor.WINDOW == 9 + 11 - 1 and st_gauss.WINDOW == 11 + 11 - 1


def test_filters():
    np.testing.assert_allclose(st_gabor.spatial_taps(), [0, -2**-0.5, 0, 2**-0.5, 0], atol=1e-15)
    t = st_gabor.temporal_taps()
    assert t.shape == (9,) and np.linalg.norm(t) == pytest.approx(1.0)
    assert np.array_equal(t, -t[::-1]) and t[0] == t[-1] == 0
    tau = np.arange(-4, 5)
    expected = np.sin(np.pi * tau / 4) * np.exp(-(tau**2) / 4.0)
    np.testing.assert_allclose(t, expected / np.linalg.norm(expected), atol=1e-15)
    s = st_gauss.smoothing_taps()
    assert s.sum() == pytest.approx(1.0) and np.array_equal(s, s[::-1]) and s.argmax() == 5
    kx, ky = st_gauss.derivative_kernels()
    assert kx.shape == (5, 5) and np.array_equal(ky, kx.T) and np.abs(kx).sum() == pytest.approx(1)


def test_fir_valid_is_a_valid_convolution():
    rng = np.random.default_rng(2)
    x = rng.random((13, 3))
    for taps in (rng.random(5), st_gabor.temporal_taps(), st_gauss.smoothing_taps()):
        expected = np.stack([np.convolve(x[:, j], taps, mode="valid") for j in range(3)], axis=1)
        np.testing.assert_allclose(filters.fir_valid(x, taps, axis=0), expected, atol=1e-13)
    with pytest.raises(ConfigError, match="odd length"):
        filters.fir_valid(x, np.ones(4))
    with pytest.raises(ConfigError, match="at least 15 samples"):
        filters.fir_valid(x, np.ones(15))


def test_channel_functions_against_direct_formulas():
    rng = np.random.default_rng(4)
    gx, gy, gt = rng.normal(size=(3, 6, 7))
    m = np.sqrt(gx**2 + gy**2 + gt**2)
    az = filters.azimuth_channels(gx, gy, m)
    el = filters.elevation_channels(gx, gy, gt)
    assert az.shape == (8, 6, 7) and el.shape == (5, 6, 7)
    theta = np.arctan2(gy, gx)
    k = 3
    np.testing.assert_allclose(az[k], m * np.maximum(np.cos(theta - k * np.pi / 4), 0) ** 9)
    phi = np.arccos(gt / m)
    np.testing.assert_allclose(el[1], m * np.maximum(np.cos(phi - np.pi / 4), 0) ** 9)
    z = np.zeros((2, 2))
    assert not filters.elevation_channels(z, z, z).any()  # m = 0: no NaN, no vote


@pytest.mark.parametrize("mod", [st_gabor, st_gauss], ids=["st_gabor", "st_gauss"])
def test_shape_formula_and_unit_norms(mod, clips):
    d = mod.describe(clips[mod])
    assert d.dtype == np.float32 and d.shape == (2079, mod.DIM)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    assert (d >= 0).all()
    assert mod.grid_points().shape == (2079, 2) and mod.grid_points().min() == 9
    small = clips[mod][:, :50, :70]
    out = mod.describe(np.ascontiguousarray(small), border=4, stride=5)
    assert out.shape == (len(mod.grid_points(50, 70, border=4, stride=5)), mod.DIM)


@pytest.mark.parametrize("mod", [st_gabor, st_gauss], ids=["st_gabor", "st_gauss"])
def test_constant_window_gives_zero_descriptors(mod):
    assert not mod.describe(np.full((mod.WINDOW, 117, 208, 3), 200, np.uint8)).any()


@pytest.mark.parametrize("mod", [st_gabor, st_gauss], ids=["st_gabor", "st_gauss"])
def test_offset_invariance(mod, clips):
    half = clips[mod] // 2
    np.testing.assert_allclose(mod.describe(half + 20), mod.describe(half), atol=1e-6)


def test_st_gauss_is_time_symmetric(clips):
    clip = clips[st_gauss]
    np.testing.assert_allclose(st_gauss.describe(clip[::-1].copy()), st_gauss.describe(clip),
                               atol=1e-6)


def test_st_gabor_time_reversal_swaps_elevations(clips):
    clip = clips[st_gabor]
    a = st_gabor.describe(clip).reshape(-1, 17, 13)
    b = st_gabor.describe(clip[::-1].copy()).reshape(-1, 17, 13)
    perm = list(range(8)) + [8 + (4 - j) for j in range(5)]
    np.testing.assert_allclose(b[:, :, perm], a, atol=1e-6)


@pytest.mark.parametrize("mod", [st_gabor, st_gauss], ids=["st_gabor", "st_gauss"])
def test_transpose_permutes_azimuths_and_lobes(mod):
    clip = _clip(mod.WINDOW, seed=9, size=(80, 80))
    c = mod.N_CHANNELS
    a = mod.describe(clip).reshape(-1, 17, c)
    b = mod.describe(np.ascontiguousarray(clip.transpose(0, 2, 1, 3))).reshape(-1, 17, c)
    side = int(np.sqrt(len(a)))
    b = b.reshape(side, side, 17, c).transpose(1, 0, 2, 3).reshape(-1, 17, c)
    perm = AZ_T + list(range(8, c))
    np.testing.assert_allclose(b[:, LOBE_T][:, :, perm], a, atol=1e-6)


def test_st_gabor_static_scene_votes_at_90_degrees_elevation():
    still = np.repeat(_clip(1, seed=4), st_gabor.WINDOW, axis=0)
    d = st_gabor.describe(still).reshape(-1, 17, 13)
    el = d[:, :, 8:].sum(axis=(0, 1))
    assert el.argmax() == 2 and el[0] == el[4] == 0
    assert el[1] == pytest.approx(el[3], rel=1e-6)


def test_undefined_azimuth_on_a_flickering_flat_scene():
    levels = 100 + 20 * np.sin(np.arange(st_gabor.WINDOW))
    flicker = np.broadcast_to(np.round(levels).astype(np.uint8)[:, None, None, None],
                              (st_gabor.WINDOW, 117, 208, 3)).copy()
    zero = st_gabor.describe(flicker).reshape(-1, 17, 13)
    assert not zero[:, :, :8].any() and zero[:, :, 8:].any()
    bin0 = st_gabor.describe(flicker, undefined_azimuth="bin0").reshape(-1, 17, 13)
    assert bin0[:, :, 0].min() > 0 and not bin0[:, :, [2, 3, 4, 5, 6]].any()
    with pytest.raises(ConfigError, match="undefined_azimuth='nan'"):
        st_gabor.describe(flicker, undefined_azimuth="nan")


def test_window_at_the_start_of_a_pass():
    clip = _clip(12, seed=1)
    d = st_gauss.describe(pad_window(clip, 0, st_gauss.WINDOW))
    assert d.shape == (2079, 136) and np.isfinite(d).all()


@pytest.mark.parametrize("mod, wrong", [(st_gabor, 21), (st_gauss, 19), (st_gauss, 1)],
                         ids=["st_gabor-21", "st_gauss-19", "st_gauss-1"])
def test_wrong_window_length(mod, wrong):
    name = mod.__name__.rsplit(".", 1)[1]
    with pytest.raises(InputDataError, match=rf"{name} frames have shape \({wrong}, 117, 208, 3\)"
                       rf".*expected \({mod.WINDOW}, height, width, 3\)"):
        mod.describe(np.zeros((wrong, 117, 208, 3), np.uint8))


def test_wrong_dtype_and_rank():
    with pytest.raises(InputDataError, match="dtype int16"):
        st_gauss.describe(np.zeros((21, 117, 208, 3), np.int16))
    with pytest.raises(InputDataError, match=r"shape \(21, 117, 208\)"):
        st_gauss.describe(np.zeros((21, 117, 208), np.uint8))
