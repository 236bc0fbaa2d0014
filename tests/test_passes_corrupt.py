"""Truncated or corrupt passes give PassError naming the file; validate finds every problem."""

from __future__ import annotations

import shutil
import sqlite3

import numpy as np
import pytest

from edge.errors import PassError
from edge.passes import PassWriter, open_pass
from edge.passes.recover import recover_pass
from edge.passes.validate import validate_pass

pytestmark = pytest.mark.device


@pytest.fixture
def good(tmp_path):
    path = tmp_path / "good.pass"
    rng = np.random.default_rng(0)
    with PassWriter(path, {"metres_per_tick": 0.1}, commit_frames=3) as w:
        for k in range(6):
            w.add_wheel(k, k)
            w.add_frame(rng.integers(0, 256, (40, 60, 3), dtype=np.uint8), k + 0.5, k)
    assert validate_pass(path) == []
    return path


def test_missing_and_non_pass_paths(tmp_path):
    with pytest.raises(PassError, match="does not exist"):
        open_pass(tmp_path / "nope.pass")
    (tmp_path / "empty.pass").mkdir()
    with pytest.raises(PassError, match="pass.sqlite is missing"):
        open_pass(tmp_path / "empty.pass")
    (tmp_path / "file.pass").write_text("x")
    with pytest.raises(PassError, match="not a pass"):
        open_pass(tmp_path / "file.pass")


def test_garbage_database(good):
    (good / "pass.sqlite").write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(PassError, match=r"good.pass/pass.sqlite: not a readable pass database"):
        open_pass(good)
    with pytest.raises(PassError, match="pass.sqlite"):
        recover_pass(good)


def test_truncated_database(good):
    db = good / "pass.sqlite"
    db.write_bytes(db.read_bytes()[:3000])
    with pytest.raises(PassError, match="pass.sqlite"):
        open_pass(good)


def test_truncated_frames_file(good):
    data = (good / "frames.mjpeg").read_bytes()
    (good / "frames.mjpeg").write_bytes(data[: len(data) // 2])
    with pytest.raises(PassError, match=r"frames.mjpeg is truncated: \d+ bytes"):
        open_pass(good)


def test_missing_thumbnails_file(good):
    (good / "thumbs.bin").unlink()
    with pytest.raises(PassError, match="thumbs.bin is missing"):
        open_pass(good)


def test_flipped_bytes_are_caught_by_crc(good):
    for name in ("frames.mjpeg", "thumbs.bin"):
        data = bytearray((good / name).read_bytes())
        data[len(data) // 2] ^= 0xFF
        (good / name).write_bytes(bytes(data))
    with open_pass(good) as p:
        with pytest.raises(PassError, match="frames.mjpeg: frame \\d is corrupt"):
            [p.jpeg(i) for i in range(len(p))]
        with pytest.raises(PassError, match="thumbs.bin: thumbnail of frame \\d is corrupt"):
            p.thumbnails()
    problems = validate_pass(good)
    assert any("frames.mjpeg" in m and "1 frame(s)" in m for m in problems)
    assert any("thumbs.bin" in m and "1 thumbnail(s)" in m for m in problems)


def test_validate_reports_timestamps_and_ground_truth(good, tmp_path):
    other = tmp_path / "edited.pass"
    shutil.copytree(good, other)
    conn = sqlite3.connect(other / "pass.sqlite")
    conn.execute("UPDATE frames SET t_mono = 0.0 WHERE idx = 4")
    conn.execute("DELETE FROM ground_truth WHERE idx = 5")
    conn.commit()
    conn.close()
    problems = validate_pass(other)
    assert any(m.startswith("frame 4: t_mono 0.0 is not after frame 3's 3.5") for m in problems)
    assert any("ground truth has 5 rows for 6 frames" in m for m in problems)


def test_unknown_format_version(good):
    conn = sqlite3.connect(good / "pass.sqlite")
    conn.execute("UPDATE meta SET value = '99' WHERE key = 'format_version'")
    conn.commit()
    conn.close()
    with pytest.raises(PassError, match="format version 99"):
        open_pass(good)
