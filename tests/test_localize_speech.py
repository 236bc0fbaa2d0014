"""Spoken announcements: the words, the command, the rate limit, a real WAV."""

from __future__ import annotations

import subprocess
import wave

import pytest

from edge.hardware.clock import ManualClock
from edge.localize.pipeline import Estimate
from edge.localize.speech import Announcer, espeak_command, find_espeak, phrase

pytestmark = pytest.mark.device


def est(route="C3", pos=21.3, converged=True, confidence=0.9):
    return Estimate(0, 0.0, route, pos, 0.5, converged, confidence, route, pos, 1.0, 0.01)


class FakeProc:
    def __init__(self):
        self.done = False

    def poll(self):
        return 0 if self.done else None


def test_phrase():
    assert phrase("corridor 3", 21.4) == "corridor 3, 21 metres"
    assert phrase("corridor 1", 0.6) == "corridor 1, 1 metre"
    assert phrase("lab", -0.2) == "lab, 0 metres"


def test_command():
    cmd = espeak_command("corridor 3, 21 metres", voice="en-gb", words_per_minute=150,
                         wav="/tmp/x.wav", executable="espeak-ng")
    assert cmd == ["espeak-ng", "-v", "en-gb", "-s", "150", "-w", "/tmp/x.wav", "--",
                   "corridor 3, 21 metres"]


def test_rate_limited_and_only_when_trusted():
    clock = ManualClock(0.0)
    started = []

    def spawn(cmd):
        started.append(cmd)
        p = FakeProc()
        p.done = True
        return p

    a = Announcer({"C3": "corridor 3"}, min_interval_s=8, min_move_m=3,
                  executable="espeak-ng", clock=clock.monotonic, spawn=spawn)
    assert a.offer(est(converged=False)) is None            # not converged yet
    assert a.offer(est()) == "corridor 3, 21 metres"
    clock.advance(2)
    assert a.offer(est(pos=30)) is None                     # too soon
    clock.advance(7)
    assert a.offer(est(pos=22)) is None                     # moved less than 3 m
    assert a.offer(est(pos=26.6)) == "corridor 3, 27 metres"
    clock.advance(9)
    assert a.offer(est(route="C5", pos=26.6)) == "C5, 27 metres"   # another route
    clock.advance(9)
    assert a.offer(est(pos=40, converged=None, confidence=0.2)) is None  # no filter, unsure
    assert a.offer(est(pos=40, converged=None, confidence=0.8)) == "corridor 3, 40 metres"
    assert [c[-1] for c in started] == a.spoken


def test_skips_while_still_speaking():
    clock = ManualClock(0.0)
    procs = []

    def spawn(cmd):
        procs.append(FakeProc())
        return procs[-1]

    a = Announcer(min_interval_s=1, executable="espeak-ng", clock=clock.monotonic, spawn=spawn)
    assert a.offer(est()) is not None
    clock.advance(5)
    assert a.offer(est(pos=40)) is None
    procs[-1].done = True
    assert a.offer(est(pos=40)) is not None


@pytest.mark.skipif(find_espeak() is None, reason="espeak-ng is not installed")
def test_espeak_renders_the_announcement_to_wav(tmp_path):
    out = tmp_path / "say.wav"
    cmd = espeak_command(phrase("corridor 3", 21), wav=str(out), executable=find_espeak())
    subprocess.run(cmd, check=True, timeout=30, capture_output=True)
    with wave.open(str(out)) as w:
        seconds = w.getnframes() / w.getframerate()
    assert 0.8 < seconds < 5.0


def test_paced_by_the_estimates_own_clock_by_default():
    said = []
    a = Announcer(min_interval_s=8, min_move_m=3, executable="espeak-ng",
                  spawn=lambda cmd: said.append(cmd[-1]) or type("P", (), {"poll": lambda s: 0})())

    def at(t, pos):
        return Estimate(0, t, "C1", pos, 0.3, True, 0.9, "C1", pos, 1.0, 0.01)

    assert a.offer(at(100.0, 5)) and not a.offer(at(104.0, 12)) and a.offer(at(108.5, 12))
    assert said == ["C1, 5 metres", "C1, 12 metres"]
