"""Dense SIFT reference: shape formula, norms, orientation convention, errors, VLFeat parity."""

from __future__ import annotations

import numpy as np
import pytest

from edge.descriptors import dsift, get_method, vlfeat_ref
from edge.errors import ConfigError, EdgeError, InputDataError
from edge.frames import to_grey


def _real_frames(shared_data, n=3):
    import cv2

    from edge.frames import to_thumbnail

    files = sorted((shared_data / "nordland").glob("*/*.png"))
    if len(files) < n:
        pytest.skip(f"no Nordland frames under {shared_data / 'nordland'}")
    picks = [files[i] for i in np.linspace(50, len(files) - 1, n).astype(int)]
    return [to_thumbnail(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB)) for f in picks]


def _synthetic(seed=0, h=117, w=208):
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    yy, xx = np.mgrid[:h, :w]
    blobs = (127 + 100 * np.sin(xx / 7.0) * np.cos(yy / 5.0)).astype(np.uint8)
    img = noise.copy()
    img[: h // 2] = blobs[: h // 2, :, None]
    return img


def _ramp(axis, h=117, w=208):
    yy, xx = np.mgrid[:h, :w]
    v = (xx if axis == "x" else yy).astype(np.float64)
    v = (v / v.max() * 200 + 20).astype(np.uint8)
    return np.repeat(v[:, :, None], 3, axis=2)


def test_registry_and_constants():
    assert get_method("sift") is dsift
    assert dsift.DIM == 128 and dsift.WINDOW == 1


@pytest.mark.parametrize(("h", "w", "step", "bin_size"), [(117, 208, 3, 3), (40, 57, 2, 4), (10, 10, 3, 3)])
def test_output_shape_formula(h, w, step, bin_size):
    d = dsift.describe(_synthetic(1, h, w)[None], step=step, bin_size=bin_size)
    rows = (h - 3 * bin_size - 1) // step + 1
    cols = (w - 3 * bin_size - 1) // step + 1
    assert d.shape == (rows * cols, 128) and d.dtype == np.float32
    assert dsift.grid_points(h, w, step=step, bin_size=bin_size).shape == (rows * cols, 2)


def test_thumbnail_count_and_grid():
    pts = dsift.grid_points()
    assert pts.shape == (2412, 2)
    np.testing.assert_allclose(pts[0], [4.5, 4.5])
    np.testing.assert_allclose(pts[1], [4.5, 7.5])  # row-major: column advances first
    np.testing.assert_allclose(pts[-1], [4.5 + 3 * 35, 4.5 + 3 * 66])


def test_unit_norms_and_flat_frames():
    d = dsift.describe(_synthetic(2)[None])
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    flat = np.full((1, 117, 208, 3), 90, np.uint8)
    assert not np.any(dsift.describe(flat))  # no gradient: zero rows, not NaN


@pytest.mark.parametrize(("axis", "orient"), [("x", 0), ("y", 2)])
def test_orientation_convention(axis, orient):
    # intensity growing with the column is 0 degrees; growing down the rows is 90 (bin 2)
    d = dsift.describe(_ramp(axis)[None]).reshape(-1, 16, 8)
    energy = (d**2).sum(axis=(0, 1))
    assert np.argmax(energy) == orient
    assert energy[orient] > 0.95 * energy.sum()


def test_spatial_bin_order():
    # a vertical edge in the right half of one descriptor lights the column bins bx = 2, 3
    img = np.full((1, 117, 208, 3), 50, np.uint8)
    img[0, :, 9:] = 200  # edge between columns 8 and 9; descriptor 0 spans columns 0..9
    d = dsift.describe(img, smooth=None, clip=None, matlab_cap=False)[0].reshape(4, 4, 8)
    col_energy = (d**2).sum(axis=(0, 2))
    assert col_energy[3] > col_energy[2] > 0 and col_energy[0] == 0


@pytest.mark.parametrize(
    ("frames", "kw"),
    [
        (np.zeros((2, 117, 208, 3), np.uint8), {}),
        (np.zeros((1, 117, 208, 3), np.float32), {}),
        (np.zeros((1, 117, 208), np.uint8), {}),
        (np.zeros((1, 8, 8, 3), np.uint8), {}),
    ],
)
def test_bad_frames(frames, kw):
    with pytest.raises(InputDataError):
        dsift.describe(frames, **kw)


@pytest.mark.parametrize(
    "kw", [{"step": 0}, {"bin_size": 2.5}, {"smooth": -1}, {"window_size": 0}, {"clip": 1.5}]
)
def test_bad_params(kw):
    frames = _synthetic()[None]
    with pytest.raises(ConfigError) as err:
        dsift.describe(frames, **kw)
    assert isinstance(err.value, EdgeError)
    assert next(iter(kw)) in str(err.value)


# -- VLFeat parity ------------------------------------------------------------------------

vlfeat = pytest.mark.skipif(
    not vlfeat_ref.available(),
    reason="VLFeat's libvl not found (install Debian's libvlfeat1, or set EDGE_LIBVL)",
)


def _rowwise_corr(a, b):
    """Per-descriptor Pearson correlation; descriptors zero in both count as 1."""
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    both_zero = (na == 0) & (nb == 0)
    c = np.sum(a * b, axis=1) / np.where(both_zero, 1, na * nb)
    return np.where(both_zero, 1.0, c)


def _check_against_vlfeat(rgb, matlab_cap):
    """Compare with VLFeat; patches without contrast (mass < 1e-5) must be zero in edge."""
    kp, mass, ref = vlfeat_ref.dsift(to_grey(rgb), step=3, bin_size=3, smooth=1.2)
    ours = dsift.describe(rgb[None], matlab_cap=matlab_cap)
    flat = mass < 1e-5
    assert not np.any(ours[flat])
    ref = np.where(flat[:, None], 0, ref)
    if matlab_cap:  # what VLFeat's MATLAB vl_dsift returns, then L2-normalised
        ref = np.minimum(512 * ref, 255)
        ref = ref / np.maximum(np.linalg.norm(ref, axis=1, keepdims=True), 1e-12)
    assert ref.shape == ours.shape == (2412, 128)
    np.testing.assert_allclose(dsift.grid_points(), kp[:, ::-1])
    corr = _rowwise_corr(ours, ref)
    assert corr.min() >= 0.99, f"worst descriptor correlation {corr.min():.4f}"
    return np.abs(ours - ref).max(), corr


@vlfeat
@pytest.mark.parametrize("seed", [0, 1])
def test_vlfeat_parity_synthetic(seed):
    diff, corr = _check_against_vlfeat(_synthetic(seed), matlab_cap=False)
    assert diff < 1e-4  # same algorithm: only float rounding differs


@vlfeat
def test_vlfeat_parity_real(shared_data):
    for rgb in _real_frames(shared_data):
        diff, _ = _check_against_vlfeat(rgb, matlab_cap=False)
        assert diff < 1e-3
        diff, _ = _check_against_vlfeat(rgb, matlab_cap=True)
        assert diff < 1e-3


def test_fast_atan2_matches_atan2():
    rng = np.random.default_rng(5)
    y, x = rng.normal(size=(2, 1000)).astype(np.float32)
    approx = dsift.fast_atan2(y, x)
    assert np.abs(approx - np.arctan2(y, x)).max() < 0.01  # VLFeat's cubic fit
    with np.errstate(all="raise"):
        dsift.fast_atan2(np.float32([1.0, 0.0]), np.float32([1.0, 0.0]))


def test_vlfeat_binding_reports_missing_library(monkeypatch):
    monkeypatch.setattr(vlfeat_ref, "_LIB", [None])
    assert not vlfeat_ref.available()
    with pytest.raises(ConfigError, match="libvlfeat1"):
        vlfeat_ref.dsift(np.zeros((20, 20), np.float32))


@vlfeat
def test_vlfeat_binding_options():
    grey = to_grey(_synthetic(4))
    kp_g, mass_g, gauss = vlfeat_ref.dsift(grey)
    kp_f, _, flat = vlfeat_ref.dsift(grey, flat_window=True)
    assert gauss.shape == flat.shape == (2412, 128)
    np.testing.assert_array_equal(kp_g, kp_f)
    assert np.all(mass_g > 0)
    assert np.abs(gauss - flat).max() > 1e-3  # a different window really was used
    smoothed = vlfeat_ref.imsmooth(grey, 1.2)
    assert smoothed.shape == grey.shape and smoothed.std() < grey.std()
    _, _, d4 = vlfeat_ref.dsift(grey, step=4, bin_size=4, smooth=None)
    assert d4.shape == (len(dsift.grid_points(step=4, bin_size=4)), 128)


def _transpose_descriptors(src):
    """``vl_dsift_transpose_descriptor`` over rows: swap the x/y bins, t -> (2 - t) mod 8."""
    s = src.reshape(-1, 4, 4, 8)  # (n, y, x, t) of the transposed view
    t = (2 - np.arange(8)) % 8
    dst = np.empty_like(s)
    dst[:, :, :, t] = s.transpose(0, 2, 1, 3)
    return dst.reshape(-1, 128)


@vlfeat
def test_matlab_view_equals_ours():
    # MATLAB's vl_dsift hands VLFeat the column-major image, i.e. the transpose, and
    # transposes each descriptor back; the result must be ours, descriptor by descriptor
    rgb = _synthetic(6)
    kp, _, ref = vlfeat_ref.dsift(to_grey(rgb).T.copy(), step=3, bin_size=3, smooth=1.2)
    rows, cols = dsift.grid_shape()
    matlab = _transpose_descriptors(ref).reshape(cols, rows, 128).transpose(1, 0, 2)
    ours = dsift.describe(rgb[None], matlab_cap=False).reshape(rows, cols, 128)
    np.testing.assert_allclose(ours, matlab, atol=1e-4)
