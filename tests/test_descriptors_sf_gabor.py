"""SF_GABOR reference: kernels, shapes, invariances, sign convention, errors."""

from __future__ import annotations

import numpy as np
import pytest

from edge.descriptors import filters, get_method, sf_gabor
from edge.errors import ConfigError, InputDataError


def _grey_rgb(v: np.ndarray) -> np.ndarray:
    """``(H, W)`` grey levels -> ``(1, H, W, 3) uint8`` whose luma is exactly ``v``."""
    v = np.clip(np.round(v), 0, 255).astype(np.uint8)
    return np.repeat(v[None, :, :, None], 3, axis=3)


@pytest.fixture(scope="module")
def texture():
    import cv2

    rng = np.random.default_rng(7)
    noise = cv2.GaussianBlur(rng.random((117, 208)), (0, 0), 1.5)
    return 40 + 150 * (noise - noise.min()) / np.ptp(noise)


def test_registry_and_dimensions():
    assert get_method("sf_gabor") is sf_gabor
    assert sf_gabor.DIM == 136 == 17 * 8 and sf_gabor.WINDOW == 1


def test_gabor_bank_kernels():
    bank = sf_gabor.gabor_bank()
    assert bank.shape == (4, 9, 9)
    for k in bank:
        assert np.array_equal(k[::-1, ::-1], -k)  # odd
        assert k.sum() == pytest.approx(0.0, abs=1e-15)
        assert np.abs(k).sum() == pytest.approx(1.0)
    # 90 degrees is the 0-degree kernel transposed; 135 is 45 mirrored
    np.testing.assert_allclose(bank[2], bank[0].T, atol=1e-15)
    np.testing.assert_allclose(bank[3], bank[1][:, ::-1], atol=1e-15)


def test_odd_gabor_formula():
    g = filters.odd_gabor(2.0, 4.0, 0.0, normalise="none")
    y, x = np.mgrid[-4:5, -4:5]
    expected = np.sin(np.pi * x / 2) * np.exp(-(x**2 + y**2) / 4.0)
    np.testing.assert_allclose(g, expected, atol=1e-15)
    assert (g[:, [0, 2, 4, 6, 8]] == 0).all()  # sin(k pi) taps are exact zeros


def test_convolve2d_is_convolution_with_symmetric_borders():
    from scipy.signal import convolve2d

    rng = np.random.default_rng(3)
    img = rng.random((15, 17))
    k = rng.random((5, 5))
    expected = convolve2d(np.pad(img, 2, mode="symmetric"), k, mode="valid")
    np.testing.assert_allclose(filters.convolve2d(img, k), expected, atol=1e-12)


def _count(size, border, stride):
    """The docstring's ``n(S)``."""
    return (size - border - 2) // stride - int(np.ceil(border / stride)) + 1


def test_shape_formula_and_unit_norms(texture):
    d = sf_gabor.describe(_grey_rgb(texture))
    assert d.dtype == np.float32 and d.shape == (2275, 136)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    assert (d >= 0).all()
    for h, w, border, stride in [(60, 80, 6, 3), (117, 208, 10, 4), (40, 41, 0, 2)]:
        frame = _grey_rgb(texture[:h, :w])
        n = len(sf_gabor.grid_points(h, w, border=border, stride=stride))
        assert n == _count(h, border, stride) * _count(w, border, stride)
        assert sf_gabor.describe(frame, border=border, stride=stride).shape == (n, 136)


def test_grid_points_default():
    pts = sf_gabor.grid_points()
    assert pts.shape == (2275, 2) and pts.min() == 6 and pts[:, 0].max() == 108


def test_constant_frame_gives_zero_descriptors():
    d = sf_gabor.describe(np.full((1, 117, 208, 3), 131, np.uint8))
    assert d.shape == (2275, 136) and not d.any()


def test_offset_and_contrast_invariance(texture):
    d = sf_gabor.describe(_grey_rgb(texture))
    np.testing.assert_allclose(sf_gabor.describe(_grey_rgb(texture + 37)), d, atol=1e-6)
    base = np.round(texture / 2)
    np.testing.assert_allclose(sf_gabor.describe(_grey_rgb(2 * base)),
                               sf_gabor.describe(_grey_rgb(base)), atol=1e-6)


def test_transpose_permutes_channels_and_lobes(texture):
    """Transposing the image maps direction theta to 90 - theta in channels and lobes."""
    img = texture[:90, :90]
    a = sf_gabor.describe(_grey_rgb(img)).reshape(-1, 17, 8)
    b = sf_gabor.describe(_grey_rgb(img.T)).reshape(-1, 17, 8)
    pts = sf_gabor.grid_points(90, 90)
    side = int(np.sqrt(len(pts)))
    b = b.reshape(side, side, 17, 8).transpose(1, 0, 2, 3).reshape(-1, 17, 8)
    perm8 = [(2 - k) % 8 for k in range(8)]
    lobe_perm = [0] + [1 + 8 * n + (2 - m) % 8 for n in range(2) for m in range(8)]
    np.testing.assert_allclose(b[:, lobe_perm][:, :, perm8], a, atol=1e-6)


def test_sign_convention_on_a_ramp():
    """Intensity increasing to the right lights channel 4 (180 degrees), not channel 0."""
    ramp = np.tile(np.linspace(20, 230, 208), (117, 1))
    d = sf_gabor.describe(_grey_rgb(ramp)).reshape(-1, 17, 8)
    energy = d.sum(axis=(0, 1))
    assert energy.argmax() == 4
    assert energy[[0, 1, 7]].max() == 0  # directions with a rightward component stay dark
    assert energy[3] == pytest.approx(energy[5], rel=1e-5)  # 135 and 225 see the ramp alike
    assert energy[[2, 6]].max() < 1e-6 * energy[4]


def test_paper_lobe_form_is_reachable(texture):
    a = sf_gabor.describe(_grey_rgb(texture))
    b = sf_gabor.describe(_grey_rgb(texture), lobe_form="paper")
    assert b.shape == a.shape and np.abs(a - b).max() > 1e-3
    with pytest.raises(ConfigError, match="'squared'"):
        sf_gabor.describe(_grey_rgb(texture), lobe_form="squared")


@pytest.mark.parametrize("shape", [(117, 208, 3), (2, 117, 208, 3), (1, 117, 208, 1)])
def test_wrong_input_shapes(shape):
    with pytest.raises(InputDataError, match=r"sf_gabor frames have shape \(" + str(shape[0])):
        sf_gabor.describe(np.zeros(shape, np.uint8))


def test_wrong_dtype():
    with pytest.raises(InputDataError, match="dtype float64"):
        sf_gabor.describe(np.zeros((1, 117, 208, 3)))


def test_frame_too_small_for_the_grid():
    with pytest.raises(ConfigError, match="no point on an axis of 12 pixels"):
        sf_gabor.describe(np.zeros((1, 12, 40, 3), np.uint8))
