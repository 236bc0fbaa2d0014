"""A commit that fails half-way (a full disk) never leaves rows pointing at the wrong bytes."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from edge.passes import PassWriter, open_pass
from edge.passes import writer as writer_module

pytestmark = pytest.mark.device


def _frame(rng):
    return rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)


@pytest.mark.parametrize("fail_on", ["frames", "thumbs"])
def test_a_half_written_batch_is_cut_off_before_it_is_written_again(tmp_path, monkeypatch, fail_on):
    rng = np.random.default_rng(0)
    real_write_all = writer_module.write_all
    state = {"calls": 0, "failed": False}

    def write_half_then_fail(fd, data):
        state["calls"] += 1
        target = 1 if fail_on == "frames" else 2  # the batch's first or second data file
        if not state["failed"] and state["calls"] > 2 and (state["calls"] - 2) % 2 == target % 2:
            state["failed"] = True
            os.write(fd, bytes(data[: len(data) // 2]))  # the disk takes half ...
            raise OSError(errno.ENOSPC, "No space left on device")  # ... then is full
        real_write_all(fd, data)

    monkeypatch.setattr(writer_module, "write_all", write_half_then_fail)
    path = tmp_path / "walk.pass"
    w = PassWriter(path, {"route": "C1"}, thumb_codec="raw", commit_frames=2,
                   commit_interval=1e9, durable=False)
    images = []
    with pytest.raises(OSError, match="No space") as info:
        for i in range(10):
            images.append(_frame(rng))
            w.add_frame(images[-1], 1.0 + i, 1e9 + i)
    assert state["failed"] and w.committed == 2
    want = "frames.mjpeg" if fail_on == "frames" else "thumbs.bin"
    assert info.value.filename == str(path / want)  # the error names the file
    w.abandon()  # space is back: the failed batch is committed now, from a clean tail
    with open_pass(path) as r:
        assert len(r) == len(images) == 4
        thumbs = r.thumbnails()  # every thumbnail's CRC holds
        assert thumbs.shape == (4, 117, 208, 3)
        for i in range(4):
            r.jpeg(i)  # every frame's CRC holds
        ends = [int(r._idx[i, 0] + r._idx[i, 1]) for i in range(4)]
    assert os.path.getsize(path / "frames.mjpeg") == max(ends)  # no stray half batch kept
