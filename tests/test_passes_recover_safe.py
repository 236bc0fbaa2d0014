"""``edge pass recover`` never loses committed data and never keeps a wrong row.

Passes are recorded with PassWriter; an interrupted pass is the state its
files are in while the writer is still open (what a SIGKILL or a power cut
after the last commit leaves: the database, its WAL and WAL index), copied
aside.  Damage is applied with real byte flips, truncations and deletions.
After recovery either the command failed with ``edge: error:`` and every
file is byte for byte as before, or the recovered pass validates and every
frame it holds is a committed frame with the same bytes and times.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from edge.cli import main
from edge.errors import PassError
from edge.passes import PassWriter, codec, open_pass
from edge.passes.recover import JOURNAL_NAME, recover_pass
from edge.passes.validate import validate_pass
from edge.passes.wal import FRAME_HEADER, HEADER, parse_wal

N = 120          # frames committed in the interrupted pass
BATCH = 15
MPT = 0.01


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")


def _jpegs(n: int) -> list[bytes]:
    rng = np.random.default_rng(7)
    return [codec.encode_jpeg(rng.integers(0, 256, (24, 32, 3), dtype=np.uint8), 80)
            for _ in range(n)]


def _t(i: int) -> float:
    return i * 0.01 + 0.005


def _record(path: Path, n: int, *, finish: bool, extra_uncommitted: int = 0,
            thumb_codec: str = "png") -> Path:
    """Record ``n`` committed frames; if not ``finish``, leave the files as a crash would."""
    jpegs = _jpegs(n + extra_uncommitted)
    w = PassWriter(path, {"route": "C1", "metres_per_tick": MPT}, commit_frames=BATCH,
                   thumb_codec=thumb_codec)
    for i in range(n):
        w.add_wheel(i * 0.01, i)
        w.add_frame(jpegs[i], _t(i), 1.7e9 + i * 0.01)
    w.commit()
    assert w.committed == n
    if finish:
        w.close()
        return path
    crash = path.with_name(path.stem + "-crash.pass")
    if extra_uncommitted:  # bytes of a batch whose index rows never committed
        for i in range(n, n + extra_uncommitted):
            w._fbuf += jpegs[i]
        with open(path / "frames.mjpeg", "ab") as fh:
            fh.write(bytes(w._fbuf))
    shutil.copytree(path, crash)  # the files exactly as a killed writer leaves them
    w._abandon()
    shutil.rmtree(path)
    crash.rename(path)
    assert (path / "pass.sqlite-wal").stat().st_size > 0 and (path / "pass.sqlite-shm").exists()
    return path


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    root = tmp_path_factory.mktemp("templates")
    return {
        "interrupted": _record(root / "int.pass", N, finish=False, extra_uncommitted=3),
        "complete": _record(root / "done.pass", 40, finish=True),
    }


def _copy(template, kind: str, tmp_path: Path) -> Path:
    dst = tmp_path / f"{kind}.pass"
    shutil.copytree(template[kind], dst)
    return dst


def _snapshot(path: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())
            if p.is_file() and p.name != "writer.lock"}


def _flip(path: Path, offset: int, mask: int = 0x5A) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    path.write_bytes(bytes(data))


def _recover_cli(path: Path, capsys) -> tuple[int, str, str]:
    rc = main(["pass", "recover", str(path)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _check_outcome(path: Path, before: dict, rc: int, err: str, committed: int,
                   *, require_all: bool = False) -> int:
    """The recovery either changed nothing and said why, or left a sound, true pass."""
    assert rc in (0, 1, 3), err
    if rc == 1:
        assert "edge: error:" in err
        assert _snapshot(path) == before, "a failed recovery changed files"
        return 0
    assert validate_pass(path) == []
    jpegs = _jpegs(N + 3)
    with open_pass(path) as p:
        n = len(p)
        t = p.times()
        orig = np.rint((t - 0.005) / 0.01).astype(int)  # each frame's original index
        assert np.allclose(t, [_t(k) for k in orig], rtol=0, atol=1e-12)
        assert np.all(np.diff(orig) > 0) and (n == 0 or orig[-1] < committed)
        for i, k in enumerate(orig):
            assert p.jpeg(i) == jpegs[k]
        assert np.allclose(p.wall_times(), 1.7e9 + orig * 0.01)
        wheel_t = np.arange(committed) * 0.01  # the wheel's tick count equals the frame index
        assert np.allclose(p.positions(), np.interp(t, wheel_t, np.arange(committed)) * MPT,
                           rtol=0, atol=1e-12)
        assert p.meta["format_version"] == 1 and p.complete
    if rc == 0 or require_all:
        assert n == committed, f"exit {rc} but {n} of {committed} committed frames kept"
    orig_files = {p.name for p in path.iterdir() if ".orig" in p.name}
    if rc == 3 or _snapshot(path).keys() != before.keys():
        assert orig_files, "files changed but no .orig copy was kept"
    for name in ("pass.sqlite", "pass.sqlite-wal", "pass.sqlite-shm"):
        if name in before and before[name] != _snapshot(path).get(name):
            assert (path / f"{name}.orig").read_bytes() == before[name]
    return n


# -- an undamaged interrupted pass ----------------------------------------------


def test_interrupted_pass_keeps_every_frame_and_its_originals(template, tmp_path, capsys):
    path = _copy(template, "interrupted", tmp_path)
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 0, err
    assert f"recovered: {N} frames, ground truth from wheel" in out
    assert _check_outcome(path, before, rc, err, N) == N
    assert "pass.sqlite.orig" in out and "frames.mjpeg.tail.orig" in out
    tail = before["frames.mjpeg"][(path / "frames.mjpeg").stat().st_size:]
    assert len(tail) > 0 and (path / "frames.mjpeg.tail.orig").read_bytes() == tail
    assert not (path / "pass.sqlite-wal").exists() and not (path / JOURNAL_NAME).exists()
    assert not list(path.glob(".recover-*")) and not list(path.glob(".*.tmp*"))
    again = _snapshot(path)
    rc, out, _ = _recover_cli(path, capsys)
    assert rc == 0 and "already complete" in out and _snapshot(path) == again


def test_an_existing_orig_is_never_overwritten(template, tmp_path):
    path = _copy(template, "interrupted", tmp_path)
    (path / "pass.sqlite.orig").write_bytes(b"an older copy")
    db = (path / "pass.sqlite").read_bytes()
    report = recover_pass(path)
    assert report["exit_status"] == 0
    assert (path / "pass.sqlite.orig").read_bytes() == b"an older copy"
    assert (path / "pass.sqlite.orig.1").read_bytes() == db
    assert "pass.sqlite.orig.1" in report["kept_files"]


def test_missing_shm_and_zero_length_wal(template, tmp_path, capsys):
    path = _copy(template, "interrupted", tmp_path)
    (path / "pass.sqlite-shm").unlink()
    before = _snapshot(path)
    rc, _, err = _recover_cli(path, capsys)
    assert rc == 0 and _check_outcome(path, before, rc, err, N) == N

    empty = tmp_path / "empty.pass"
    w = PassWriter(empty, {"metres_per_tick": MPT})
    shutil.copytree(empty, tmp_path / "e2.pass")
    w._abandon()
    empty2 = tmp_path / "e2.pass"
    (empty2 / "pass.sqlite-wal").write_bytes(b"")
    rc, _, err = _recover_cli(empty2, capsys)  # the pass's meta is in the lost WAL
    assert rc == 1 and "nothing usable" in err


# -- a damaged write-ahead log --------------------------------------------------


def _wal_offsets(path: Path) -> dict:
    data = (path / "pass.sqlite-wal").read_bytes()
    info = parse_wal(data)
    fs = FRAME_HEADER + info.page_size
    first_commit = next(f.index for f in info.frames if f.commit)
    last = info.last_commit
    return {
        "magic": 0, "page size": 9, "salt": 17, "header checksum": 26,
        "first frame header": HEADER + 1,
        "first frame page": HEADER + FRAME_HEADER + 200,
        "first commit page": HEADER + first_commit * fs + FRAME_HEADER + 3000,
        "second frame": HEADER + fs + FRAME_HEADER + 40,
        "middle frame": HEADER + (last // 2) * fs + FRAME_HEADER + info.page_size // 2,
        "middle frame salt": HEADER + (last // 2) * fs + 9,
        "last commit frame": HEADER + last * fs + FRAME_HEADER + 100,
        "last commit header": HEADER + last * fs + 5,
    }


@pytest.mark.parametrize("where", ["magic", "page size", "salt", "header checksum",
                                   "first frame header", "first frame page", "first commit page",
                                   "second frame", "middle frame", "middle frame salt",
                                   "last commit frame", "last commit header"])
def test_wal_byte_flip_loses_no_intact_frame(template, tmp_path, capsys, where):
    path = _copy(template, "interrupted", tmp_path)
    _flip(path / "pass.sqlite-wal", _wal_offsets(path)[where])
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 3, err  # the damage is reported, never passed off as a clean recovery
    assert "pass.sqlite-wal" in err and "edge: damage:" in err
    n = _check_outcome(path, before, rc, err, N)
    if where.startswith("last commit"):  # its page is the only one holding the last rows
        assert n >= N - BATCH and f"{N - n} more whose index rows are lost" in out, out
    else:
        # the frame rows are in later versions of their pages: none is lost to a single
        # flip, which SQLite itself answers by dropping every commit after it
        assert n == N, out + err


def test_flip_inside_the_first_commit_is_not_a_schema_only_pass(template, tmp_path):
    """The case where SQLite's own replay left no frame: the meta page of the first commit."""
    path = _copy(template, "interrupted", tmp_path)
    data = (path / "pass.sqlite-wal").read_bytes()
    info = parse_wal(data)
    fs = FRAME_HEADER + info.page_size
    for f in info.frames[:next(f.index for f in info.frames if f.commit) + 1]:
        _flip(path / "pass.sqlite-wal", HEADER + f.index * fs + FRAME_HEADER + 7)
    copy = tmp_path / "sqlite-only.pass"
    shutil.copytree(path, copy)
    conn = sqlite3.connect(copy / "pass.sqlite")  # what SQLite alone makes of it
    assert conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] == 0
    conn.close()
    report = recover_pass(path)
    assert report["exit_status"] == 3 and report["frames"] == N
    assert validate_pass(path) == []


def test_wal_salvage_keeps_the_verified_prefix_when_rows_are_lost(template, tmp_path, capsys):
    """Every version of one frames leaf page damaged: its rows are gone, later ones dropped."""
    path = _copy(template, "interrupted", tmp_path)
    wal = path / "pass.sqlite-wal"
    data = wal.read_bytes()
    info = parse_wal(data)
    fs = FRAME_HEADER + info.page_size
    # the page that holds frame 110's row (the second frames leaf), found by the row's CRC
    crc = (_crc_of_frame(path, 110)).to_bytes(4, "big")
    pages = {f.pgno for f in info.frames if crc in info.page(data, f)}
    assert pages
    for f in info.frames:
        if f.pgno in pages:
            _flip(wal, HEADER + f.index * fs + FRAME_HEADER + info.page_size - 20)
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    n = _check_outcome(path, before, rc, err, N)
    assert rc == 3 and 0 < n < 110
    assert "frames lost" in out and "tail.orig" in out


def _crc_of_frame(path: Path, i: int) -> int:
    import zlib

    return zlib.crc32(_jpegs(N + 3)[i])


@pytest.mark.parametrize("cut", ["zero", "inside header", "header only", "inside first frame",
                                 "inside first commit", "frame boundary", "mid page"])
def test_wal_truncation(template, tmp_path, capsys, cut):
    path = _copy(template, "interrupted", tmp_path)
    wal = path / "pass.sqlite-wal"
    data = wal.read_bytes()
    info = parse_wal(data)
    fs = FRAME_HEADER + info.page_size
    first_commit = next(f.index for f in info.frames if f.commit)
    size = {"zero": 0, "inside header": 20, "header only": HEADER,
            "inside first frame": HEADER + 100,
            "inside first commit": HEADER + first_commit * fs + 50,
            "frame boundary": HEADER + (len(info.frames) // 2) * fs,
            "mid page": HEADER + (len(info.frames) // 2) * fs + 2000}[cut]
    wal.write_bytes(data[:size])
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    if size < HEADER + (first_commit + 1) * fs:  # the pass's meta was only in the lost part
        assert rc == 1 and "nothing usable" in err and "no file was changed" in err
    else:  # the WAL index says commits are missing: never a clean recovery
        assert rc in (1, 3) and "truncated" in err, err
    _check_outcome(path, before, rc, err, N)


def test_database_file_damaged(template, tmp_path, capsys):
    path = _copy(template, "interrupted", tmp_path)
    _flip(path / "pass.sqlite", 3)  # the "SQLite format 3" magic
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc in (1, 3) and "pass.sqlite" in err
    _check_outcome(path, before, rc, err, N)


def test_garbage_database_and_wal_change_nothing(template, tmp_path, capsys):
    path = _copy(template, "interrupted", tmp_path)
    (path / "pass.sqlite").write_bytes(b"not sqlite" * 500)
    (path / "pass.sqlite-wal").write_bytes(b"\x00" * 9000)
    before = _snapshot(path)
    rc, _, err = _recover_cli(path, capsys)
    assert rc == 1 and "edge: error:" in err and "no file was changed" in err
    assert _snapshot(path) == before


def test_unreadable_meta_with_surviving_frames_is_said_precisely(template, tmp_path, capsys):
    path = _copy(template, "interrupted", tmp_path)
    wal = path / "pass.sqlite-wal"
    data = wal.read_bytes()
    info = parse_wal(data)
    fs = FRAME_HEADER + info.page_size
    for f in info.frames:  # every version of the page holding the meta rows
        if b"format_version" in info.page(data, f) and b"metres_per_tick" in info.page(data, f):
            _flip(wal, HEADER + f.index * fs + FRAME_HEADER + info.page_size - 8)
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 3 and "meta rows" in err and f"{N} frame row(s) survive" in err
    assert validate_pass(path) == [f"{path} has no ground truth: it has no wheel log with "
                                   "metres_per_tick and no given positions"]
    with open_pass(path) as p:
        assert len(p) == N and p.meta["meta_lost"] is True and p.meta["width"] == 32
        assert all(p.jpeg(i) == j for i, j in enumerate(_jpegs(N)))
    assert (path / "pass.sqlite-wal.orig").read_bytes() == before["pass.sqlite-wal"]


def test_unwritten_frames_of_a_non_durable_pass(template, tmp_path, capsys):
    """Index rows whose bytes never reached the disk (durable=False, power cut)."""
    path = _copy(template, "interrupted", tmp_path)
    data = (path / "frames.mjpeg").read_bytes()
    keep = sum(len(j) for j in _jpegs(N)[:100]) + 10
    (path / "frames.mjpeg").write_bytes(data[:keep])
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 3 and "recovered in part: 100 frames" in out and "100-119" in out
    assert _check_outcome(path, before, rc, err, N) == 100
    with open_pass(path) as p:
        assert p.meta["lost_frames"] == list(range(100, 120))


# -- a damaged complete pass ----------------------------------------------------


def _frame_span(path: Path, i: int, thumbs: bool = False) -> tuple[int, int]:
    with open_pass(path) as p:
        row = p._idx[i]
        return (int(row[3]), int(row[4])) if thumbs else (int(row[0]), int(row[1]))


@pytest.mark.parametrize("damage", ["frames truncated", "thumbs truncated", "frame flipped",
                                    "thumb flipped", "two frames flipped"])
def test_damaged_complete_pass_is_repaired(template, tmp_path, capsys, damage):
    path = _copy(template, "complete", tmp_path)
    with open_pass(path) as p:
        positions = p.positions()
    if damage == "frames truncated":
        off, _ = _frame_span(path, 30)
        (path / "frames.mjpeg").write_bytes((path / "frames.mjpeg").read_bytes()[:off + 5])
        lost = list(range(30, 40))
    elif damage == "thumbs truncated":  # thumbnails are made again from the intact JPEGs
        off, _ = _frame_span(path, 35, thumbs=True)
        (path / "thumbs.bin").write_bytes((path / "thumbs.bin").read_bytes()[:off])
        lost = []
    elif damage == "frame flipped":
        off, length = _frame_span(path, 7)
        _flip(path / "frames.mjpeg", off + length // 2)
        lost = [7]
    elif damage == "thumb flipped":
        off, length = _frame_span(path, 0, thumbs=True)
        _flip(path / "thumbs.bin", off + length - 3)
        lost = []
    else:
        for i in (3, 21):
            off, length = _frame_span(path, i)
            _flip(path / "frames.mjpeg", off + length - 4)
        lost = [3, 21]
    assert validate_pass(path) != [] if "truncated" not in damage else True
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 3, out + err
    assert "repaired" in out and "already complete" not in out
    assert f"{len(lost)} frames lost" in out
    assert validate_pass(path) == []
    jpegs = _jpegs(N + 3)
    kept = [k for k in range(40) if k not in lost]
    with open_pass(path) as p:
        assert len(p) == len(kept) and p.meta["repaired"] is True
        assert p.meta.get("lost_frames", []) == lost
        assert np.array_equal(p.thumbnails(), np.stack(
            [codec.thumbnail_from_jpeg(jpegs[k], (32, 24)) for k in kept]))
        assert [p.jpeg(i) for i in range(len(p))] == [jpegs[k] for k in kept]
        assert np.array_equal(p.times(), [_t(k) for k in kept])
        assert np.array_equal(p.positions(), positions[kept])  # consistent with the kept times
        assert p.events()[-1][1] == "repaired"
    assert (path / "pass.sqlite.orig").read_bytes() == before["pass.sqlite"]
    assert {"frames.mjpeg", "thumbs.bin"} <= set(_snapshot(path))
    assert (path / "frames.mjpeg").read_bytes() == before["frames.mjpeg"]  # never changed
    thumbs = (path / "thumbs.bin").read_bytes()  # only appended to, with made-again thumbnails
    assert thumbs.startswith(before["thumbs.bin"]) and (("thumb" in damage) == (
        len(thumbs) > len(before["thumbs.bin"])))
    rc, out, _ = _recover_cli(path, capsys)
    assert rc == 0 and "already complete" in out


def test_truncated_frames_message_points_to_a_command_that_helps(template, tmp_path, capsys):
    path = _copy(template, "complete", tmp_path)
    data = (path / "frames.mjpeg").read_bytes()
    (path / "frames.mjpeg").write_bytes(data[: len(data) // 2])
    with pytest.raises(PassError, match="truncated") as exc:
        open_pass(path)
    assert "`edge pass recover`" in str(exc.value)
    assert main(["pass", "recover", str(path)]) == 3  # what the message recommends, works
    assert validate_pass(path) == []


def test_missing_frames_file_of_a_complete_pass_changes_nothing(template, tmp_path, capsys):
    path = _copy(template, "complete", tmp_path)
    (path / "frames.mjpeg").unlink()
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 1 and "frames.mjpeg is missing" in err and "no file was changed" in err
    assert "already complete" not in out and _snapshot(path) == before


def test_missing_thumbnails_file_is_made_again(template, tmp_path, capsys):
    path = _copy(template, "complete", tmp_path)
    want = (path / "thumbs.bin").read_bytes()
    (path / "thumbs.bin").unlink()
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 3 and "thumbs.bin is missing" in err and "made again" in err
    assert validate_pass(path) == [] and (path / "thumbs.bin").read_bytes() == want


@pytest.mark.parametrize("keep", [0.1, 0.5, 0.97])
def test_truncated_thumbnails_of_an_interrupted_pass_lose_no_frame(template, tmp_path, capsys,
                                                                   keep):
    path = _copy(template, "interrupted", tmp_path)
    data = (path / "thumbs.bin").read_bytes()
    (path / "thumbs.bin").write_bytes(data[: int(len(data) * keep)])
    before = _snapshot(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 3 and "made again" in err
    assert _check_outcome(path, before, rc, err, N, require_all=True) == N


def test_damaged_database_of_a_complete_pass(template, tmp_path, capsys):
    path = _copy(template, "complete", tmp_path)
    db = path / "pass.sqlite"
    data = db.read_bytes()
    conn = sqlite3.connect(db)
    root = conn.execute("SELECT rootpage FROM sqlite_master WHERE name = 'frames'").fetchone()[0]
    conn.close()
    page = 4096 * (root - 1)
    damaged = bytearray(data)
    damaged[page + 8: page + 40] = b"\xee" * 32  # the root page's cell pointers
    db.write_bytes(bytes(damaged))
    before = _snapshot(path)
    assert validate_pass_or_error(path)
    rc, out, err = _recover_cli(path, capsys)
    assert rc in (1, 3)
    if rc == 3:
        _check_outcome(path, before, rc, err, 40)
    else:
        assert _snapshot(path) == before


def validate_pass_or_error(path) -> bool:
    """True when validate finds a problem or cannot open the pass (it must not say ok)."""
    try:
        return validate_pass(path) != []
    except PassError:
        return True


# -- an interrupted recovery is rolled back ---------------------------------------


def test_failure_while_replacing_files_restores_the_originals(template, tmp_path, monkeypatch):
    import edge.passes.recover as rec

    path = _copy(template, "interrupted", tmp_path)
    before = _snapshot(path)
    real_fsync = rec.os.fsync
    calls = {"n": 0}

    def failing_fsync(fd):  # syncing frames.mjpeg after cutting its tail fails
        name = os.readlink(f"/proc/self/fd/{fd}")
        if (path / JOURNAL_NAME).exists() and name.endswith("/frames.mjpeg") and not calls["n"]:
            calls["n"] += 1
            raise OSError(5, "Input/output error (injected)")
        return real_fsync(fd)

    monkeypatch.setattr(rec.os, "fsync", failing_fsync)
    with pytest.raises(OSError, match="injected"):
        recover_pass(path)
    monkeypatch.undo()
    assert calls["n"] >= 1
    now = _snapshot(path)
    for name, data in before.items():
        assert now[name] == data, name
    assert not (path / JOURNAL_NAME).exists()
    assert recover_pass(path)["exit_status"] == 0 and validate_pass(path) == []


def test_a_recovery_killed_midway_is_rolled_back_by_the_next(template, tmp_path):
    path = _copy(template, "interrupted", tmp_path)
    before = _snapshot(path)
    # the state a recovery killed after removing the WAL and cutting a tail leaves
    for name in ("pass.sqlite", "pass.sqlite-wal", "pass.sqlite-shm"):
        shutil.copyfile(path / name, path / f"{name}.orig")
    size = (path / "frames.mjpeg").stat().st_size
    end = size - 100
    (path / "frames.mjpeg.tail.orig").write_bytes(before["frames.mjpeg"][end:])
    (path / JOURNAL_NAME).write_text(json.dumps({
        "copies": [[n, f"{n}.orig"] for n in ("pass.sqlite", "pass.sqlite-wal", "pass.sqlite-shm")],
        "tails": [["frames.mjpeg", end, size, "frames.mjpeg.tail.orig"]]}))
    (path / "pass.sqlite-wal").unlink()
    (path / "pass.sqlite-shm").unlink()
    with open(path / "frames.mjpeg", "r+b") as fh:
        fh.truncate(end)
    report = recover_pass(path)
    assert report["exit_status"] == 0 and report["frames"] == N
    assert any("rolled back" in n for n in report["notes"])
    assert validate_pass(path) == []


# -- randomized damage to the WAL -------------------------------------------------


def _random_flips(template, tmp_path_factory, data_strategy_result):
    flips = data_strategy_result
    path = tmp_path_factory.mktemp("flip") / "int.pass"
    shutil.copytree(template["interrupted"], path)
    wal = path / "pass.sqlite-wal"
    size = wal.stat().st_size
    data = bytearray(wal.read_bytes())
    for pos, mask in flips:
        data[pos % size] ^= mask
    wal.write_bytes(bytes(data))
    before = _snapshot(path)
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["pass", "recover", str(path)])
    _check_outcome(path, before, rc, err.getvalue(), N)
    changed = any(before[k] != v for k, v in _snapshot(path).items() if k in before)
    assert rc != 0 or not changed or validate_pass(path) == []
    shutil.rmtree(path.parent)


_FLIPS = st.lists(st.tuples(st.integers(0, 2**31), st.integers(1, 255)), min_size=1, max_size=4)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(flips=_FLIPS)
def test_random_wal_byte_flips(template, tmp_path_factory, flips):
    _random_flips(template, tmp_path_factory, flips)


@pytest.mark.slow
@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(flips=_FLIPS)
def test_random_wal_byte_flips_many(template, tmp_path_factory, flips):
    _random_flips(template, tmp_path_factory, flips)


def test_wal_checksums_are_checked_frame_by_frame(template):
    data = (template["interrupted"] / "pass.sqlite-wal").read_bytes()
    info = parse_wal(data)
    assert info.header_ok and info.damaged == [] and all(f.intact for f in info.frames)
    magic, = struct.unpack(">I", data[:4])
    assert magic in (0x377F0682, 0x377F0683)
    bad = bytearray(data)
    fs = FRAME_HEADER + info.page_size
    bad[HEADER + 3 * fs + FRAME_HEADER + 11] ^= 1
    info2 = parse_wal(bytes(bad))
    assert info2.damaged == [3] and info2.clean_commit < 3 <= info2.last_commit


# -- readers never let SQLite drop a damaged WAL ------------------------------------


@pytest.mark.parametrize("damage", ["flip", "empty database", "truncated wal"])
def test_readers_refuse_a_damaged_wal_and_change_nothing(template, tmp_path, capsys, damage):
    path = _copy(template, "interrupted", tmp_path)
    wal = path / "pass.sqlite-wal"
    if damage == "flip":
        _flip(wal, _wal_offsets(path)["middle frame"])
    elif damage == "empty database":  # SQLite deletes the WAL of a 0-byte database on open
        (path / "pass.sqlite").write_bytes(b"")
    else:
        data = wal.read_bytes()
        info = parse_wal(data)
        wal.write_bytes(data[:HEADER + (len(info.frames) - 3) * (FRAME_HEADER + info.page_size)])
    before = _snapshot(path)
    for argv in (["pass", "info", str(path)], ["pass", "validate", str(path)]):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert "edge: error:" in err and "edge pass recover" in err, err
    with pytest.raises(PassError, match="recover"):
        open_pass(path)
    assert _snapshot(path) == before  # the WAL is still there, byte for byte
    rc, out, err = _recover_cli(path, capsys)
    assert rc == 3, err
    n = _check_outcome(path, before, rc, err, N)
    if damage != "truncated wal":
        assert n == N


# -- space -----------------------------------------------------------------------


def test_the_originals_are_kept_without_copying_them(template, tmp_path):
    """pass.sqlite, its WAL and its index are kept as hard links to the originals (they are
    replaced or removed, never written in place): keeping them needs no space."""
    path = _copy(template, "interrupted", tmp_path)
    inodes = {n: (path / n).stat().st_ino for n in ("pass.sqlite", "pass.sqlite-wal",
                                                    "pass.sqlite-shm")}
    before = _snapshot(path)
    assert recover_pass(path)["exit_status"] == 0
    for name, ino in inodes.items():
        kept = path / f"{name}.orig"
        assert kept.stat().st_ino == ino and kept.read_bytes() == before[name]
    assert (path / "pass.sqlite").stat().st_ino != inodes["pass.sqlite"]


def test_a_full_disk_says_how_much_space_recovery_needs(template, tmp_path, monkeypatch, capsys):
    import edge.passes.recover as rec

    path = _copy(template, "interrupted", tmp_path)
    before = _snapshot(path)

    def full(self, *args, **kwargs):
        raise sqlite3.OperationalError("database or disk is full")

    monkeypatch.setattr(rec._Recovery, "_write_db", full)
    rc, out, err = _recover_cli(path, capsys)
    lines = err.strip().splitlines()
    assert rc == 1 and len(lines) == 1 and lines[0].startswith(f"edge: error: {path}: the disk is full")
    need = (path / "pass.sqlite").stat().st_size + (path / "pass.sqlite-wal").stat().st_size
    assert f"needs about {(need + 65536) / 1024:.0f} kB free" in lines[0]
    assert "no file was changed" in lines[0]
    assert _snapshot(path) == before
    assert not list(path.glob(".*.tmp*"))


def test_a_table_sqlite_cannot_read_is_named(template, tmp_path):
    """A damaged schema (a flipped byte in a column's name) is a PassError naming the file and
    the table, not a bare SQLite error."""
    path = _copy(template, "complete", tmp_path)
    conn = sqlite3.connect(path / "pass.sqlite")
    conn.execute("ALTER TABLE ground_truth RENAME COLUMN position TO positiom")
    conn.execute("ALTER TABLE wheel RENAME COLUMN ticks TO tickz")
    conn.commit()
    conn.close()
    with open_pass(path) as p:
        for read, table in ((p.positions, "ground_truth"), (p.wheel, "wheel")):
            with pytest.raises(PassError, match=rf"pass\.sqlite: cannot read table {table} "
                                                r"\(no such column"):
                read()
