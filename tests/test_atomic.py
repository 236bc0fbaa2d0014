"""edge.atomic: an output is the old file or the whole new one, never half, never a stray temporary."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from edge.atomic import atomic_open, atomic_path, remove_stale_temporaries, write_bytes, write_text

pytestmark = pytest.mark.device


def _temporaries(directory):
    return sorted(p.name for p in directory.iterdir() if ".tmp" in p.name)


def test_write_replaces_whole_content(tmp_path):
    target = tmp_path / "sub" / "out.txt"
    write_text(target, "first\n")
    write_text(target, "second\n")
    assert target.read_text() == "second\n"
    assert _temporaries(target.parent) == []


def test_failure_in_the_block_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "words.npz"
    write_bytes(target, b"old content")
    with pytest.raises(RuntimeError, match="producer failed"):
        with atomic_open(target, "wb") as fh:
            fh.write(b"half of the new")
            raise RuntimeError("producer failed")
    assert target.read_bytes() == b"old content"
    assert _temporaries(tmp_path) == []


def test_temporary_keeps_the_suffix_for_writers_that_choose_by_it(tmp_path):
    target = tmp_path / "codes.npy"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".npy" and tmp.parent == tmp_path and tmp.name.startswith(".")
        np.save(tmp, np.arange(3))
    assert np.load(target).tolist() == [0, 1, 2]


def test_a_writer_that_writes_nothing_is_an_error_and_changes_nothing(tmp_path):
    target = tmp_path / "figure.png"
    write_bytes(target, b"png")
    with pytest.raises(FileNotFoundError):
        with atomic_path(target):
            pass
    assert target.read_bytes() == b"png"


def test_temporaries_of_dead_processes_are_removed_on_the_next_write(tmp_path):
    target = tmp_path / "report.md"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    stale = tmp_path / f".report.md.{dead}-abcd1234.tmp.md"
    stale.write_text("left by a killed writer")
    mine = tmp_path / f".report.md.{os.getpid()}-ffff0000.tmp.md"  # a live writer's: kept
    mine.write_text("being written")
    write_text(target, "done\n")
    assert not stale.exists()
    assert mine.exists()
    assert remove_stale_temporaries(target) == []


def test_unwritable_directory_raises_oserror_and_leaves_nothing(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a regular file, not a directory")
    with pytest.raises(OSError):
        write_text(blocker / "out.txt", "x")
    assert blocker.read_text() == "a regular file, not a directory"


def test_a_file_in_the_path_is_named_as_not_a_folder(tmp_path):
    blocker = tmp_path / "models"
    blocker.write_text("a file where a folder should be")
    with pytest.raises(NotADirectoryError) as info:
        write_text(blocker / "deep" / "m.onnx.json", "{}")
    assert info.value.filename == str(blocker / "deep" / "m.onnx.json")
    assert f"{blocker} is a file" in info.value.strerror
