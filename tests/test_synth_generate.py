"""Synthetic sites: layout, determinism, ground truth, plausibility, place similarity."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from edge.errors import ConfigError
from edge.frames import to_grey
from edge.passes import open_pass
from edge.synth import generate, preview, true_positions
from edge.synth.wheel import MAX_SCALE_ERROR, METRES_PER_TICK

LENGTH = 16.0


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    paths = generate(out, corridors=1, passes=4, seed=11, lengths=[LENGTH], jobs=2,
                     show_progress=False)
    return out, paths


def test_layout_and_meta(site):
    out, paths = site
    assert [p.name for p in paths] == [f"C1_P0{i}.pass" for i in range(1, 5)]
    assert all(p.parent == out / "passes" / "C1" for p in paths)
    info = json.loads((out / "site.json").read_text())
    assert info["routes"][0]["route"] == "C1" and info["routes"][0]["length_m"] == LENGTH
    assert info["params"]["seed"] == 11
    profiles = []
    for p in paths:
        with open_pass(p) as r:
            m = r.meta
            assert r.complete and m["gt_source"] == "wheel"
            assert m["route"] == "C1" and m["site"] == info["site"] and m["pass_id"] == p.stem
            assert (m["width"], m["height"]) == (208, 117)
            assert m["metres_per_tick"] == METRES_PER_TICK
            assert m["true_positions_file"] == "true_positions.npy"
            profiles.append(m["device_profile"])
    assert profiles == ["handheld", "handheld", "headworn", "headworn"]


def test_ground_truth_matches_the_true_path_within_the_wheel_spec(site):
    for p in site[1]:
        with open_pass(p) as r:
            gt = r.positions()
        true = true_positions(p)
        assert gt.shape == true.shape and len(gt) > 10
        assert np.all(np.abs(gt - true) <= MAX_SCALE_ERROR * true + METRES_PER_TICK + 1e-9)
        assert true[0] < 0.2 and true[-1] == pytest.approx(LENGTH)


def test_one_wheel_surveys_the_site(site):
    """The wheel's scale error is mostly the site wheel's own, shared by its passes."""
    errors = []
    for p in site[1]:
        with open_pass(p) as r:
            errors.append(r.meta["synthetic"]["wheel_scale_error"])
    assert all(abs(e) <= MAX_SCALE_ERROR for e in errors)
    assert len(set(errors)) == len(errors) and np.ptp(errors) < 0.04


def test_frame_rate_and_walking_speed_are_plausible(site):
    for p in site[1]:
        with open_pass(p) as r:
            t, gt, m = r.times(), r.positions(), r.meta
        assert 24.0 <= m["sensor_fps"] <= 30.0 and m["frame_stride"] == 10
        dt = np.diff(t)
        assert np.all(dt > 0)
        assert 2.2 < 1 / np.median(dt) < 3.2  # every 10th frame of 24-30 fps
        assert 0.8 <= LENGTH / (t[-1] - t[0]) <= 1.6  # mean speed, including starting and stopping
        assert np.median(np.diff(gt)) < 0.8  # about one frame per half metre


def test_the_two_profiles_look_different(site):
    stats = {}
    for p in site[1]:
        with open_pass(p) as r:
            th = r.thumbnails().astype(np.float32)
            prof = r.meta["device_profile"]
        rb = (th[..., 2].mean() - th[..., 0].mean())  # colour cast
        hf = np.abs(np.diff(th, axis=2)).mean()  # fine detail: blur and noise
        stats.setdefault(prof, []).append((rb, hf))
    hand, head = np.mean(stats["handheld"], 0), np.mean(stats["headworn"], 0)
    assert head[0] - hand[0] > 3  # the head-worn camera is cooler
    with open_pass(site[1][0]) as a, open_pass(site[1][2]) as b:
        assert a.meta["intrinsics"]["fx"] != b.meta["intrinsics"]["fx"]
        assert a.meta["synthetic"]["camera_height_m"] < b.meta["synthetic"]["camera_height_m"]


def _ncc(a, b):
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum() + 1e-9))


def _orientation_grid(grey):
    """Square-rooted gradient energy in 8 orientations x 6 x 8 cells, unit length (a tiny GIST)."""
    import cv2

    gx, gy = cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1)
    mag, ang = np.hypot(gx, gy), np.arctan2(gy, gx) % np.pi
    h, w = grey.shape
    rows = np.minimum(np.arange(h) * 6 // h, 5)[:, None].repeat(w, 1)
    cols = np.minimum(np.arange(w) * 8 // w, 7)[None, :].repeat(h, 0)
    f = np.zeros((6, 8, 8), np.float32)
    np.add.at(f, (rows, cols, (ang / np.pi * 8).astype(int) % 8), mag)
    f = np.sqrt(f.ravel())
    return f / np.linalg.norm(f)


def _pairs(a, b, feature, score):
    """Scores of frames of pass ``a`` against pass ``b`` at the same place and 5 m away."""
    def load(p):
        with open_pass(p) as r:
            return [feature(g) for g in to_grey(r.thumbnails())], r.positions()

    (fa, pa), (fb, pb) = load(a), load(b)
    same, other = [], []
    for i in range(len(pa)):
        if not 1.0 < pa[i] < LENGTH - 3.0:
            continue
        j = int(np.argmin(np.abs(pb - pa[i])))
        k = int(np.argmin(np.abs(pb - (pa[i] + 5.0 if pa[i] < LENGTH / 2 else pa[i] - 5.0))))
        same.append(score(fa[i], fb[j]))
        other.append(score(fa[i], fb[k]))
    assert len(same) >= 15
    return np.array(same), np.array(other)


def test_same_place_looks_alike_and_other_places_differ(site):
    """One place seen in two passes of one device vs places 5 m apart."""
    import cv2

    paths = site[1]
    small = lambda g: cv2.resize(g, (52, 29), interpolation=cv2.INTER_AREA)  # noqa: E731
    same, other = _pairs(paths[0], paths[1], small, _ncc)  # plain thumbnail correlation
    assert same.mean() > other.mean() + 0.05
    for a, b in ((paths[0], paths[1]), (paths[2], paths[3])):  # hand-held pair, head-worn pair
        same, other = _pairs(a, b, _orientation_grid, lambda x, y: float(x @ y))
        assert same.mean() > other.mean()
        assert np.mean(same > other) >= 0.65  # a coin would give 0.5


def test_generation_is_deterministic(site, tmp_path):
    out = tmp_path / "again"
    paths = generate(out, corridors=1, passes=4, seed=11, lengths=[LENGTH], jobs=1,
                     show_progress=False)
    for a, b in [(site[1][0], paths[0]), (site[1][3], paths[3])]:
        with open_pass(a) as ra, open_pass(b) as rb:
            assert np.array_equal(ra.thumbnails(), rb.thumbnails())
            assert np.array_equal(ra.times(), rb.times())
            assert np.array_equal(ra.positions(), rb.positions())
            assert ra.jpeg(3) == rb.jpeg(3)


def test_other_seed_gives_other_frames(tmp_path):
    a = generate(tmp_path / "a", corridors=1, passes=1, seed=1, lengths=[4.0], jobs=1, show_progress=False)
    b = generate(tmp_path / "b", corridors=1, passes=1, seed=2, lengths=[4.0], jobs=1, show_progress=False)
    with open_pass(a[0]) as ra, open_pass(b[0]) as rb:
        n = min(len(ra), len(rb))
        assert not np.array_equal(ra.thumbnails(range(n)), rb.thumbnails(range(n)))


def test_complete_passes_are_kept_and_other_parameters_refused(site):
    out, paths = site
    before = [p.stat().st_mtime_ns for p in paths]
    start = time.perf_counter()
    again = generate(out, corridors=1, passes=4, seed=11, lengths=[LENGTH], jobs=2, show_progress=False)
    assert again == paths and time.perf_counter() - start < 5
    assert [p.stat().st_mtime_ns for p in paths] == before
    with pytest.raises(ConfigError, match="other parameters"):
        generate(out, corridors=1, passes=4, seed=12, lengths=[LENGTH], show_progress=False)


def test_preview_contact_sheet(site):
    import cv2

    png = preview(site[0])
    img = cv2.imread(str(png))
    assert img.shape == (2 * 129, 6 * 208, 3)
    png = preview(site[0], passes=("C1_P01", "C1_P02", "C1_P04"), columns=3, path=site[0] / "three.png")
    assert cv2.imread(str(png)).shape == (3 * 129, 3 * 208, 3)


def test_preview_errors_name_the_route_and_pass(site, tmp_path):
    from edge.errors import PassError

    with pytest.raises(PassError, match="route 'C9'"):
        preview(site[0], route="C9")
    with pytest.raises(ConfigError, match="C1_P07"):
        preview(site[0], passes=("C1_P01", "C1_P07"))


@pytest.mark.parametrize("kw, match", [
    ({"corridors": 0}, "corridors=0"),
    ({"passes": -1}, "passes=-1"),
    ({"scale": "huge"}, "scale='huge'"),
    ({"size": (8, 4)}, "size="),
    ({"lengths": [1.0]}, "length of corridor C1"),
    ({"lengths": [10.0, 12.0]}, "2 given for 1 corridors"),
    ({"stride": 0}, "stride=0"),
    ({"jobs": 0}, "jobs=0"),
])
def test_bad_arguments_raise_config_errors(tmp_path, kw, match):
    args = {"corridors": 1, "passes": 1, "lengths": [10.0], **kw}
    with pytest.raises(ConfigError, match=match):
        generate(tmp_path / "x", show_progress=False, **args)
