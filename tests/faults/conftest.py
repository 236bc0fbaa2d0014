"""Fixtures of the fault suite: the small clean world, built once per session, and a case counter."""

from __future__ import annotations

import os

import pytest

from faults.world import build_world


@pytest.fixture(scope="session")
def world(tmp_path_factory):
    """The clean world (tests/faults/world.py): passes, vocabulary, model, index, an interrupted pass."""
    return build_world(tmp_path_factory.mktemp("fault-world"))


@pytest.fixture(scope="session")
def ref_root(tmp_path_factory):
    """Where the clean reference runs of the commands are staged."""
    return tmp_path_factory.mktemp("fault-refs")


@pytest.fixture(scope="session")
def is_root() -> bool:
    return os.geteuid() == 0
