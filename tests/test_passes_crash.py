"""A recorder killed with SIGKILL at random points loses no committed frame; recover is idempotent."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edge.errors import PassError
from edge.passes import PassWriter, open_pass
from edge.passes.recover import recover_pass
from edge.passes.validate import validate_pass

REPO = Path(__file__).resolve().parent.parent

# The child records small frames as fast as it can and reports every commit
# on stdout ("<committed frames>"), after the commit has returned.
CHILD = r"""
import sys
import numpy as np
from edge.passes import PassWriter, codec

path, commit_frames, codec_name = sys.argv[1], int(sys.argv[2]), sys.argv[3]
rng = np.random.default_rng(0)
jpegs = [codec.encode_jpeg(rng.integers(0, 256, (24, 32, 3), dtype=np.uint8), 80) for _ in range(7)]
w = PassWriter(path, {"route": "C1", "metres_per_tick": 0.01}, commit_frames=commit_frames,
               thumb_codec=codec_name)
print("ready", flush=True)
seen = 0
i = 0
while True:
    w.add_wheel(i * 0.01, i)
    if i % 3 == 0:
        w.add_imu(i * 0.01, [0, 0, 9.8], [0, 0, i * 1e-3])
    w.add_frame(jpegs[i % 7], i * 0.01 + 0.005, 1.7e9 + i * 0.01)
    if w.committed != seen:
        seen = w.committed
        print(seen, flush=True)
    i += 1
"""


def _expected_jpegs() -> list[bytes]:
    from edge.passes import codec

    rng = np.random.default_rng(0)
    return [codec.encode_jpeg(rng.integers(0, 256, (24, 32, 3), dtype=np.uint8), 80)
            for _ in range(7)]


def _state(path: Path) -> tuple:
    """Everything a reader can see of a pass, plus its files' sizes and hashes."""
    with open_pass(path) as p:
        files = {f: hashlib.sha256((path / f).read_bytes()).hexdigest()
                 for f in ("frames.mjpeg", "thumbs.bin")}
        meta = {k: v for k, v in p.meta.items()}
        return (len(p), meta, p.times().tolist(), p.positions().tolist(),
                [e for e in p.events()], files, p.thumbnails().sum())


def _kill_child(path: Path, seed: int) -> int:
    rng = np.random.default_rng(seed)
    commit_frames = int(rng.integers(1, 6))
    codec_name = ("png", "raw")[seed % 2]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(commit_frames), codec_name],
                             stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert child.stdout.readline().strip() == "ready"
        target = int(rng.integers(1, 12))  # commits to wait for
        committed = 0
        for _ in range(target):
            committed = int(child.stdout.readline())
        time.sleep(float(rng.uniform(0, 0.01)))  # land anywhere, also inside a commit
        os.kill(child.pid, signal.SIGKILL)
        # a commit reported after our last read may also have completed: drain it
        for line in child.stdout:
            committed = max(committed, int(line))
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL
    return committed


@pytest.mark.parametrize("seed", range(20))
def test_sigkill_keeps_every_committed_frame(tmp_path, seed):
    path = tmp_path / "killed.pass"
    committed = _kill_child(path, seed)
    jpegs = _expected_jpegs()
    with open_pass(path) as p:
        assert not p.complete
        n = len(p)
        assert n >= committed
        for i in range(n):  # every committed frame is readable, byte for byte
            assert p.jpeg(i) == jpegs[i % 7]
        assert p.thumbnails().shape[0] == n
        assert np.allclose(p.times(), np.arange(n) * 0.01 + 0.005)
    report = recover_pass(path)
    assert report["status"] == "recovered" and report["frames"] == n
    assert report["dropped_frames"] == 0
    first = _state(path)
    again = recover_pass(path)
    assert again["status"] == "already complete" and again["frames"] == n
    assert _state(path) == first
    assert validate_pass(path) == []
    with open_pass(path) as p:
        assert p.complete and p.meta["recovered"] is True
        assert np.allclose(p.positions(), np.interp(p.times(), *p.wheel()) * 0.01)
        assert p.events()[-1][1] == "recovered"


def test_torn_tail_after_power_cut_is_cut_off(tmp_path):
    path = tmp_path / "torn.pass"
    w = PassWriter(path, commit_frames=2)
    rng = np.random.default_rng(3)
    for k in range(4):
        w.add_frame(rng.integers(0, 256, (16, 16, 3), dtype=np.uint8), k, k)
    w.commit()
    # a batch whose bytes reached the disk but whose index commit did not
    with open(path / "frames.mjpeg", "ab") as fh:
        fh.write(b"\xff\xd8 half a frame")
    with open(path / "thumbs.bin", "ab") as fh:
        fh.write(b"\x89PNG half")
    size = (path / "frames.mjpeg").stat().st_size
    w._abandon()  # the process is gone without finalising
    report = recover_pass(path)
    assert report["frames"] == 4 and report["truncated_bytes"] == len(b"\xff\xd8 half a frame") + 9
    assert (path / "frames.mjpeg").stat().st_size == size - 15
    problems = validate_pass(path)  # sound, but this pass had no wheel log
    assert len(problems) == 1 and "no ground truth" in problems[0]


def test_recover_refuses_a_pass_still_being_written(tmp_path):
    path = tmp_path / "live.pass"
    with PassWriter(path) as w:
        w.add_frame(np.zeros((8, 8, 3), np.uint8), 0, 0)
        w.commit()
        with pytest.raises(PassError, match="being written by another running process"):
            recover_pass(path)
        with open_pass(path) as p:  # but it can be read meanwhile
            assert len(p) == 1 and not p.complete


def test_finalising_while_a_reader_is_open(tmp_path):
    import sqlite3

    path = tmp_path / "busy.pass"
    w = PassWriter(path)
    w.add_frame(np.zeros((8, 8, 3), np.uint8), 0, 0)
    w.commit()
    reader = open_pass(path)
    reader._conn.execute("BEGIN")
    reader._conn.execute("SELECT count(*) FROM frames").fetchone()  # holds a read snapshot
    w.close()  # still finalises; the database stays in WAL mode meanwhile
    reader.close()
    with open_pass(path) as p:
        assert p.complete and len(p) == 1
    assert recover_pass(path)["status"] == "already complete"
    conn = sqlite3.connect(path / "pass.sqlite")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    conn.close()


def test_frame_bytes_are_synced_before_their_index_rows_commit(tmp_path, monkeypatch):
    import sqlite3

    import edge.passes.writer as writer_module

    path = tmp_path / "order.pass"
    seen = []
    real_sync = os.fdatasync

    def spy(fd):
        real_sync(fd)
        conn = sqlite3.connect(path / "pass.sqlite")  # what a crash right now would leave
        rows = conn.execute("SELECT count(*) FROM frames").fetchone()[0]
        conn.close()
        seen.append((os.fstat(fd).st_size, rows))

    monkeypatch.setattr(writer_module.os, "fdatasync", spy)
    rng = np.random.default_rng(0)
    with PassWriter(path, commit_frames=2) as w:
        for k in range(6):
            w.add_frame(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8), k, k)
            if w.committed == len(w):
                assert len(seen) == k + 1  # two files synced per commit of two frames
    assert [rows for _, rows in seen] == [0, 0, 2, 2, 4, 4]  # synced while not yet indexed
    assert all(size > 0 for size, _ in seen)
