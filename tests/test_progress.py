"""Progress display for long jobs (edge.progress)."""

from __future__ import annotations

import re

import pytest

from edge.progress import done, progress, step

pytestmark = pytest.mark.device


def test_progress_yields_every_item_and_can_be_silenced(monkeypatch, capsys):
    monkeypatch.setenv("EDGE_PROGRESS", "0")
    assert list(progress(range(5), desc="frames", unit="frame")) == [0, 1, 2, 3, 4]
    assert capsys.readouterr().err == ""


def test_step_and_done_frame_a_stage(capsys):
    t0 = step("index: 3 passes")
    done(t0, "120 frames ")
    out = capsys.readouterr().out.splitlines()
    assert out[-2] == "== index: 3 passes"
    assert re.fullmatch(r"   120 frames \(\d+\.\d s\)", out[-1])
