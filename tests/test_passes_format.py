"""The pass format: what is written is what is read."""

from __future__ import annotations

import sqlite3
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from edge.errors import ConfigError, InputDataError, PassError
from edge.frames import THUMB_SHAPE, to_thumbnail
from edge.passes import PassWriter, codec, find_passes, open_pass


def _jpeg(rgb: np.ndarray, q: int = 90) -> bytes:
    return codec.encode_jpeg(rgb, q)


def _image(rng, h=117, w=208) -> np.ndarray:
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


meta_values = st.one_of(st.none(), st.booleans(), st.integers(-10**9, 10**9),
                        st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=20),
                        st.lists(st.integers(0, 9), max_size=3))


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    size=st.tuples(st.integers(1, 48), st.integers(1, 48)),
    steps=st.lists(st.floats(1e-4, 5.0), min_size=1, max_size=12),
    wall_offset=st.floats(-1e9, 2e9),
    wheel=st.lists(st.tuples(st.floats(0, 2.0), st.integers(-1000, 1000)), max_size=10),
    imu=st.lists(st.lists(st.floats(-100, 100), min_size=7, max_size=7), max_size=5),
    events=st.lists(st.tuples(st.one_of(st.none(), st.floats(0, 100)),
                              st.text(min_size=1, max_size=8), st.text(max_size=20)), max_size=4),
    extra=st.dictionaries(st.from_regex(r"x_[a-z]{1,6}", fullmatch=True), meta_values, max_size=4),
    codec_name=st.sampled_from(["png", "raw"]),
    commit_frames=st.integers(1, 5),
    seed=st.integers(0, 2**16),
)
def test_round_trip(size, steps, wall_offset, wheel, imu, events, extra, codec_name,
                    commit_frames, seed):
    rng = np.random.default_rng(seed)
    h, w = size
    images = [_image(rng, h, w) for _ in steps]
    t = 100.0 + np.cumsum(steps)
    wheel_t = np.cumsum([d for d, _ in wheel]) + 100.0
    meta = {"site": "s", "route": "C1", "metres_per_tick": 0.05, **extra}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "r.pass"
        with PassWriter(path, meta, thumb_codec=codec_name, commit_frames=commit_frames,
                        durable=False) as wr:
            for k, img in enumerate(images):
                payload = _jpeg(img) if k % 2 else img
                assert wr.add_frame(payload, t[k], t[k] + wall_offset) == k
            for wt, (_, ticks) in zip(wheel_t, wheel, strict=True):
                wr.add_wheel(wt, ticks)
            for row in imu:
                wr.add_imu(row[0], row[1:4], row[4:7])
            for ev in events:
                wr.add_event(*ev)
        with open_pass(path) as p:
            assert len(p) == len(images) and p.complete
            assert np.array_equal(p.times(), t)
            assert np.array_equal(p.wall_times(), t + wall_offset)
            for key, value in meta.items():
                assert p.meta[key] == value
            assert (p.meta["width"], p.meta["height"], p.meta["frames"]) == (w, h, len(images))
            thumbs = p.thumbnails()
            assert thumbs.shape == (len(images), *THUMB_SHAPE) and thumbs.dtype == np.uint8
            for k, img in enumerate(images):
                if k % 2:  # JPEG bytes are kept exactly as given
                    assert p.jpeg(k) == _jpeg(img)
                else:  # an RGB array's thumbnail is made from the array itself, losslessly
                    assert np.array_equal(thumbs[k], to_thumbnail(img))
                    assert p.jpeg(k) == _jpeg(img, p.meta["jpeg_quality"])
                assert p.image(k).shape == (h, w, 3)
            got_t, got_ticks = p.wheel()
            assert np.array_equal(got_t, wheel_t) and got_ticks.tolist() == [k for _, k in wheel]
            it, acc, gyr = p.imu()
            assert np.array_equal(np.column_stack([it, acc, gyr]).reshape(-1, 7),
                                  np.array(imu, dtype=float).reshape(-1, 7))
            assert [e for e in p.events()] == [tuple(e) for e in events]
            if wheel:
                expected = np.interp(t, *_last_of_runs(wheel_t, [k for _, k in wheel])) * 0.05
                assert np.allclose(p.positions(), expected)
                assert p.meta["gt_source"] == "wheel"
            else:
                assert p.meta["gt_source"] == "none"
                with pytest.raises(PassError, match="no ground truth"):
                    p.positions()


def _last_of_runs(t, k):
    t, k = np.asarray(t), np.asarray(k, float)
    keep = np.append(np.diff(t) > 0, True)
    return t[keep], k[keep]


def test_thumbnail_of_full_resolution_jpeg_matches_full_decode(tmp_path):
    rng = np.random.default_rng(1)
    base = cv2.resize(_image(rng, 45, 80), (1280, 720), interpolation=cv2.INTER_CUBIC)
    jpeg = _jpeg(base)
    with PassWriter(tmp_path / "hd.pass") as w:
        w.add_frame(jpeg, 1.0, 2.0)
    with open_pass(tmp_path / "hd.pass") as p:
        assert p.jpeg(0) == jpeg and p.image(0).shape == (720, 1280, 3)
        reference = to_thumbnail(codec.decode_jpeg(jpeg))
        diff = np.abs(p.thumbnails([0])[0].astype(int) - reference.astype(int))
        assert diff.mean() < 2.0 and (p.meta["width"], p.meta["height"]) == (1280, 720)


def test_sqlite_tables_are_plain_and_readable(tmp_path):
    with PassWriter(tmp_path / "a.pass", {"route": "C3", "metres_per_tick": 0.1}) as w:
        for k in range(3):
            w.add_wheel(k, 10 * k)
            w.add_frame(_image(np.random.default_rng(k)), k + 0.5, 1e9 + k)
    conn = sqlite3.connect(tmp_path / "a.pass" / "pass.sqlite")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    assert conn.execute("SELECT value FROM meta WHERE key='route'").fetchone()[0] == '"C3"'
    gt = conn.execute("SELECT idx, position FROM ground_truth ORDER BY idx").fetchall()
    assert gt == [(0, 0.5), (1, 1.5), (2, 2.0)]  # 5 and 15 ticks interpolated; the last clamps
    assert conn.execute("SELECT count(*) FROM frames").fetchone()[0] == 3


def test_set_positions_and_unit(tmp_path):
    with PassWriter(tmp_path / "s.pass", {"position_unit": "frame"}) as w:
        for k in range(4):
            w.add_frame(_image(np.random.default_rng(k), 10, 10), k, k)
        w.set_positions([0, 1, 2, 3])
    with open_pass(tmp_path / "s.pass") as p:
        assert p.positions().tolist() == [0, 1, 2, 3]
        assert p.meta["gt_source"] == "given" and p.meta["position_unit"] == "frame"


def test_set_positions_of_wrong_length_is_refused(tmp_path):
    with pytest.raises(InputDataError, match="3 positions but the pass has 2 frames"):
        with PassWriter(tmp_path / "s.pass") as w:
            w.add_frame(_image(np.random.default_rng(0), 8, 8), 0, 0)
            w.add_frame(_image(np.random.default_rng(1), 8, 8), 1, 1)
            w.set_positions([0, 1, 2])
    with open_pass(tmp_path / "s.pass") as p:
        assert len(p) == 2 and not p.complete


def test_writer_rejects_bad_input(tmp_path):
    img = _image(np.random.default_rng(0), 8, 8)
    with pytest.raises(ConfigError, match="<name>.pass"):
        PassWriter(tmp_path / "nosuffix")
    with pytest.raises(ConfigError, match="complete"):
        PassWriter(tmp_path / "a.pass", {"complete": True})
    with pytest.raises(ConfigError, match="metres_per_tick"):
        PassWriter(tmp_path / "a.pass", {"metres_per_tick": -1})
    with pytest.raises(ConfigError, match="position_unit"):
        PassWriter(tmp_path / "a.pass", {"position_unit": "cm"})
    with PassWriter(tmp_path / "a.pass") as w:
        w.add_frame(img, 1.0, 1.0)
        with pytest.raises(InputDataError, match="frame 1: t_mono 1.0 is not after"):
            w.add_frame(img, 1.0, 1.0)
        with pytest.raises(InputDataError, match="frame 1 is 9x8 but earlier frames are 8x8"):
            w.add_frame(_image(np.random.default_rng(0), 8, 9), 2.0, 2.0)
        with pytest.raises(InputDataError, match="not a JPEG"):
            w.add_frame(b"hello", 2.0, 2.0)
        with pytest.raises(InputDataError, match="expected \\(H, W, 3\\) uint8"):
            w.add_frame(np.zeros((8, 8), np.uint8), 2.0, 2.0)
        with pytest.raises(InputDataError, match="finite"):
            w.add_frame(img, float("nan"), 2.0)
        for bad in (None, "3", 1.5, float("inf")):
            with pytest.raises(InputDataError, match="expected an integer"):
                w.add_wheel(5.0, bad)
        w.add_wheel(5.0, np.int64(1))
        with pytest.raises(InputDataError, match="must not decrease"):
            w.add_wheel(4.0, 2)
        with pytest.raises(InputDataError, match="accel"):
            w.add_imu(1.0, [1, 2], [1, 2, 3])
    with pytest.raises(PassError, match="already holds a pass"):
        PassWriter(tmp_path / "a.pass")
    with pytest.raises(PassError, match="closed"):
        w.add_frame(img, 9.0, 9.0)


def test_exception_in_block_leaves_pass_incomplete(tmp_path):
    with pytest.raises(RuntimeError):
        with PassWriter(tmp_path / "x.pass", commit_frames=100) as w:
            w.add_frame(_image(np.random.default_rng(0), 8, 8), 0, 0)
            raise RuntimeError("camera died")
    with open_pass(tmp_path / "x.pass") as p:
        assert len(p) == 1 and not p.complete


def test_reader_index_errors_and_find_passes(tmp_path):
    for name in ("b", "a"):
        with PassWriter(tmp_path / "sub" / f"{name}.pass") as w:
            w.add_frame(_image(np.random.default_rng(0), 8, 8), 0, 0)
    (tmp_path / "sub" / "empty.pass").mkdir()
    found = find_passes(tmp_path)
    assert [p.name for p in found] == ["a.pass", "b.pass"]
    assert find_passes(found[0]) == [found[0]]
    with open_pass(found[0]) as p:
        with pytest.raises(ConfigError, match="out of range"):
            p.image(1)
        with pytest.raises(ConfigError, match="out of range"):
            p.thumbnails([0, 5])
        assert p.thumbnails([-1]).shape == (1, *THUMB_SHAPE)
    with pytest.raises(PassError, match="not a directory"):
        find_passes(tmp_path / "missing")


def test_thumbnails_in_any_order_and_in_long_runs(tmp_path):
    rng = np.random.default_rng(5)
    images = [rng.integers(0, 256, (6, 9, 3), dtype=np.uint8) for _ in range(300)]
    with PassWriter(tmp_path / "t.pass", thumb_codec="raw", durable=False) as w:
        for k, img in enumerate(images):
            w.add_frame(img, k, k)
    with open_pass(tmp_path / "t.pass") as p:
        every = p.thumbnails()
        assert len(every) == 300
        for k in (0, 255, 256, 299):
            assert np.array_equal(every[k], to_thumbnail(images[k]))
        order = [7, 3, 3, 299, 0, 1, 2]
        assert np.array_equal(p.thumbnails(order), every[order])
        assert p.thumbnails([]).shape == (0, *THUMB_SHAPE)
        with pytest.raises(ConfigError, match="expected a 1-d sequence of integers"):
            p.thumbnails([0.5])


def test_sqlite_utils_reads_meta_and_ground_truth(tmp_path):
    import json

    import sqlite_utils

    with PassWriter(tmp_path / "u.pass", {"site": "lab", "metres_per_tick": 0.5}) as w:
        w.add_wheel(0.0, 0)
        w.add_wheel(1.0, 2)
        w.add_frame(np.zeros((8, 8, 3), np.uint8), 0.5, 0.5)
    db = sqlite_utils.Database(tmp_path / "u.pass" / "pass.sqlite")
    assert {"meta", "frames", "wheel", "imu", "events", "ground_truth"} <= set(db.table_names())
    meta = {r["key"]: json.loads(r["value"]) for r in db["meta"].rows}
    assert meta["site"] == "lab" and meta["complete"] is True
    assert list(db["ground_truth"].rows) == [{"idx": 0, "position": 0.5}]
