"""Fixtures of the fault suite: the small clean world, built once per session, and a case counter."""

from __future__ import annotations

import os

import pytest

from faults.world import build_world, shared_world


@pytest.fixture(scope="session")
def world(tmp_path_factory, request):
    """The clean world (tests/faults/world.py): passes, vocabulary, model, index, an interrupted pass.

    Built once per run: under pytest-xdist the first worker builds it in the run's shared
    temporary folder (under a file lock) and the others use it; cases only copy from it.
    """
    if not hasattr(request.config, "workerinput"):  # not a pytest-xdist worker
        return build_world(tmp_path_factory.mktemp("fault-world"))
    return shared_world(tmp_path_factory.getbasetemp().parent)


@pytest.fixture(scope="session")
def ref_root(tmp_path_factory):
    """Where the clean reference runs of the commands are staged."""
    return tmp_path_factory.mktemp("fault-refs")


@pytest.fixture(scope="session")
def is_root() -> bool:
    return os.geteuid() == 0


@pytest.fixture
def small_fs(tmp_path):
    """A factory of small tmpfs mounts (root only): ``small_fs(size="2m")`` -> its directory.

    Unmounted at teardown.  Skips with the reason when not root or when mount fails.
    """
    import subprocess

    mounted = []

    def make(size: str = "2m"):
        if os.geteuid() != 0:
            pytest.skip("a small filesystem needs root (mount -t tmpfs); run the suite as root")
        d = tmp_path / f"fs{len(mounted)}"
        d.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)],
                           capture_output=True, text=True, timeout=30)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs at {d}: {r.stderr.strip()}")
        mounted.append(d)
        return d

    yield make
    for d in reversed(mounted):
        subprocess.run(["umount", "-l", str(d)], capture_output=True, timeout=30)
