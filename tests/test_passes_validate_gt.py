"""``edge pass validate`` checks ground truth against the wheel log, the frame count and the
whole b-tree; ``edge pass export`` writes whole files only."""

from __future__ import annotations

import shutil
import sqlite3
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.passes import PassWriter, codec, open_pass
from edge.passes.validate import validate_pass


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")


def _record(path: Path, n: int = 30, size=(24, 32), **meta) -> Path:
    rng = np.random.default_rng(1)
    jpegs = [codec.encode_jpeg(rng.integers(0, 256, (*size, 3), dtype=np.uint8), 80)
             for _ in range(7)]
    with PassWriter(path, {"route": "C2", "pass_id": "C2_P01", "metres_per_tick": 0.0137,
                           **meta}, commit_frames=10) as w:
        for i in range(n):
            w.add_wheel(i * 0.1, 3 * i + (i % 4))
            w.add_frame(jpegs[i % 7], i * 0.1 + 0.037, 1.7e9 + i * 0.1)
    return path


@pytest.fixture(scope="module")
def sound(tmp_path_factory):
    path = _record(tmp_path_factory.mktemp("gt") / "sound.pass")
    assert validate_pass(path) == []
    return path


def _copy(sound: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy.pass"
    shutil.copytree(sound, dst)
    return dst


def _quick_check(path: Path) -> list[str]:
    conn = sqlite3.connect(path / "pass.sqlite")
    try:
        return [r[0] for r in conn.execute("PRAGMA quick_check")]
    finally:
        conn.close()


@pytest.mark.parametrize("frame, byte", [(5, 1), (17, 2), (29, 3), (0, 0)])
def test_a_flipped_ground_truth_byte_is_found(sound, tmp_path, capsys, frame, byte):
    path = _copy(sound, tmp_path)
    with open_pass(path) as p:
        stored = p.positions()
    db = path / "pass.sqlite"
    data = bytearray(db.read_bytes())
    needle = struct.pack(">d", stored[frame])
    assert data.count(needle) == 1, "the position's bytes must be unique in the file"
    at = data.index(needle)
    data[at + byte] ^= 0x24
    db.write_bytes(bytes(data))
    flipped = struct.unpack(">d", bytes(data[at:at + 8]))[0]
    assert _quick_check(path) == ["ok"]  # SQLite itself sees nothing wrong
    assert main(["pass", "validate", str(path)]) == 1
    err = capsys.readouterr().err
    assert f"ground truth of frame {frame} is {flipped!r}" in err
    assert f"the wheel log gives {float(stored[frame])!r}" in err
    # recover rebuilds the pass with the ground truth recomputed from the wheel log
    assert main(["pass", "recover", str(path)]) == 3
    assert "repaired" in capsys.readouterr().out
    assert validate_pass(path) == []
    with open_pass(path) as p:
        assert np.array_equal(p.positions(), stored) and len(p) == 30


@pytest.mark.parametrize("rel, found", [(1e-6, True), (1e-8, True), (1e-13, False)])
def test_ground_truth_tolerance(sound, tmp_path, rel, found):
    path = _copy(sound, tmp_path)
    conn = sqlite3.connect(path / "pass.sqlite")
    conn.execute("UPDATE ground_truth SET position = position * (1 + ?) WHERE idx = 11", (rel,))
    conn.commit()
    conn.close()
    problems = validate_pass(path)
    assert any("ground truth of frame 11 " in m for m in problems) == found, problems


def test_ground_truth_not_from_the_wheel_is_not_recomputed(tmp_path):
    path = tmp_path / "given.pass"
    with PassWriter(path, {"metres_per_tick": 0.5}) as w:
        for i in range(4):
            w.add_wheel(i, i)
            w.add_frame(np.zeros((8, 8, 3), np.uint8) + i, i, i)
        w.set_positions([10.0, 11.0, 12.5, 13.0])
    assert validate_pass(path) == []


def test_meta_frame_count_is_checked(sound, tmp_path):
    path = _copy(sound, tmp_path)
    conn = sqlite3.connect(path / "pass.sqlite")
    conn.execute("UPDATE meta SET value = '31' WHERE key = 'frames'")
    conn.commit()
    conn.close()
    problems = validate_pass(path)
    assert any("meta frames = 31 but table frames has 30 rows" in m for m in problems), problems


def test_integrity_check_finds_index_damage_quick_check_misses(sound, tmp_path, capsys):
    path = _copy(sound, tmp_path)
    db = path / "pass.sqlite"
    conn = sqlite3.connect(db)
    root = conn.execute("SELECT rootpage FROM sqlite_master "
                        "WHERE name = 'sqlite_autoindex_meta_1'").fetchone()[0]
    page_size = conn.execute("PRAGMA page_size").fetchone()[0]
    conn.close()
    data = bytearray(db.read_bytes())
    start = (root - 1) * page_size
    page = data[start:start + page_size]
    at = page.index(b"route")  # the index's copy of the key, not the table's
    data[start + at + 3] = ord("f")  # "route" -> "roufe" in the index only
    db.write_bytes(bytes(data))
    assert _quick_check(path) == ["ok"]
    problems = validate_pass(path)
    assert any("integrity_check" in m for m in problems), problems
    assert main(["pass", "recover", str(path)]) == 3
    capsys.readouterr()
    assert validate_pass(path) == []
    with open_pass(path) as p:
        assert p.meta["route"] == "C2" and len(p) == 30


def test_validate_is_fast_on_a_1000_frame_pass(tmp_path):
    path = tmp_path / "long.pass"
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (45, 80, 3), dtype=np.uint8)
    frame = np.kron(base, np.ones((16, 16, 1), np.uint8))  # 1280 x 720, camera-like blocks
    jpeg = codec.encode_jpeg(frame, 85)
    with PassWriter(path, {"metres_per_tick": 0.01}, durable=False) as w:
        for i in range(1000):
            w.add_wheel(i / 30, i)
            w.add_frame(jpeg, i / 30 + 0.01, 1.7e9 + i / 30)
    t0 = time.perf_counter()
    assert validate_pass(path) == []
    elapsed = time.perf_counter() - t0
    assert elapsed < 60, f"validate took {elapsed:.1f} s for 1000 frames"


# -- export writes whole files only ------------------------------------------------


def test_an_interrupted_export_leaves_no_truncated_file(sound, tmp_path, monkeypatch):
    from edge.passes import export as export_module

    out = tmp_path / "rsm"
    real = export_module.write_bytes if hasattr(export_module, "write_bytes") else None
    assert real is not None, "export must write through edge.atomic"
    calls = {"n": 0}

    def failing_write(path, data):
        calls["n"] += 1
        if calls["n"] == 12:  # the disk fills up halfway through frame 12
            import edge.atomic as atomic

            with atomic.atomic_open(path, "wb") as fh:
                fh.write(data[: len(data) // 2])
                raise OSError(28, "No space left on device (injected)")
        return real(path, data)

    monkeypatch.setattr(export_module, "write_bytes", failing_write)
    with open_pass(sound) as p:
        with pytest.raises(OSError, match="injected"):
            export_module.export_rsm(p, out)
        frames = sorted((out / "C2" / "videos" / "1" / "frames_resized_w208p").iterdir())
        assert [f.name for f in frames] == [f"{i:05d}.jpg" for i in range(1, 12)]
        for i, f in enumerate(frames):  # every file there is whole
            assert f.read_bytes() == codec.encode_jpeg(p.thumbnails([i])[0], 95)
    assert not list(out.rglob("*.csv")) and not list(out.rglob(".*tmp*"))


def test_recover_never_calls_a_pass_that_fails_validate_complete(sound, tmp_path, capsys):
    path = _copy(sound, tmp_path)
    conn = sqlite3.connect(path / "pass.sqlite")
    conn.execute("UPDATE meta SET value = '29' WHERE key = 'frames'")
    conn.commit()
    conn.close()
    assert validate_pass(path) != []
    assert main(["pass", "recover", str(path)]) == 3
    out = capsys.readouterr()
    assert "already complete" not in out.out and "meta frames = 29" in out.err
    assert validate_pass(path) == []
