"""The speech policy on a scripted walk: what is said, when, and what is never said."""

from __future__ import annotations

import pytest

from edge.errors import ConfigError
from edge.hardware.clock import ManualClock
from edge.localize.pipeline import Estimate
from edge.speech import config as speech_config
from edge.speech.messages import FAULT_WORDS, UNSURE_WORDS, Message
from edge.speech.queue import SpeechQueue
from edge.speech.service import SpeechService

FPS = 10.0
NAMES = {"C1": "corridor 1", "C2": "corridor 2"}


class FakeSpeaker:
    """Says a message in 0.06 s per character of the clock's time; records what was cut."""

    def __init__(self, clock: ManualClock) -> None:
        self.clock = clock
        self.playing: Message | None = None
        self.until = 0.0
        self.stops = 0

    def start(self, message):
        self.playing = message
        self.until = self.clock.monotonic() + 0.06 * len(message.text)

    def busy(self):
        if self.playing is not None and self.clock.monotonic() >= self.until:
            self.playing = None
        return self.playing is not None

    def stop(self):
        self.stops += 1
        self.playing = None

    def close(self, wait_s=0):
        pass


class Switch:
    def __init__(self):
        self.on = False

    def muted(self):
        return self.on

    def close(self):
        pass


def est(frame, t, route="C1", pos=0.0, converged=True, unc=0.8):
    return Estimate(frame, t, route, pos, unc, converged, 0.9, route, pos, 1.0, 0.01)


def service(clock, mute=None, **speech):
    cfg = speech_config.from_dict({"speech": speech})
    return SpeechService(cfg, FakeSpeaker(clock), NAMES, mute=mute, clock=clock.monotonic)


def walk(svc, clock, script, events=None):
    """Run ``script``: a list of (route, position, converged) per frame at FPS; ``events``:
    frame -> callable(svc) run before that frame's estimate."""
    events = events or {}
    t0 = clock.monotonic()

    def to(t):  # frame times exactly i / FPS after the start, no drift of repeated additions
        clock.advance(t - clock.monotonic())

    for i, (route, pos, conv) in enumerate(script):
        to(t0 + i / FPS)
        if i in events:
            events[i](svc)
        svc.offer(est(i, clock.monotonic(), route, pos, conv))
        to(t0 + (i + 0.5) / FPS)
        svc.pump()
    for k in range(100):
        to(t0 + len(script) / FPS + k * 0.1)
        svc.pump()


def said(svc):
    return [(s.kind, s.text) for s in svc.said]


def test_a_walk_says_marks_once_despite_a_wobble():
    clock = ManualClock(100.0)
    svc = service(clock)
    # 1.25 m/s along C1 for 24 s: 0 .. 30 m, with +-1.5 m wobble around 10 m for 3 s
    script = []
    for i in range(240):
        pos = i * 0.125
        if 70 <= i < 100:
            pos = 10.0 + (1.5 if i % 2 else -1.5)
        script.append(("C1", pos, True))
    walk(svc, clock, script)
    texts = [t for _, t in said(svc)]
    assert texts == ["corridor 1, 0 metres", "corridor 1, 12 metres", "corridor 1, 22 metres"]
    assert svc.said[0].earcon == "found"
    assert len(set(texts)) == len(texts)              # no duplicate
    gaps = [b.t - a.t for a, b in zip(svc.said, svc.said[1:], strict=False)]
    assert min(gaps) >= 6.0                           # no barrage


def test_standing_still_says_nothing_more():
    clock = ManualClock(0.0)
    svc = service(clock)
    walk(svc, clock, [("C1", 5.0 + 0.3 * (i % 3), True) for i in range(600)])
    assert said(svc) == [("position", "corridor 1, 5 metres")]


def test_a_new_route_is_said_once_it_holds():
    clock = ManualClock(0.0)
    svc = service(clock)
    script = [("C1", 3.0, True)] * 80
    script += [("C2", 1.0, True)] * 5 + [("C1", 3.0, True)] * 5     # a flicker: not said
    script += [("C2", 1.0 + 0.05 * i, True) for i in range(40)]       # holds: said after 2 s
    walk(svc, clock, script)
    assert said(svc) == [("position", "corridor 1, 3 metres"), ("position", "corridor 2, 2 metres")]
    assert svc.said[1].frame == 90 + 20


def test_lost_then_found_is_unsure_once_then_a_fresh_fix():
    clock = ManualClock(0.0)
    svc = service(clock)
    script = [("C1", 2.0, True)] * 20 + [("C1", 2.0, False)] * 200 + [("C1", 7.0, True)] * 10
    walk(svc, clock, script)
    assert said(svc) == [("position", "corridor 1, 2 metres"), ("unsure", UNSURE_WORDS),
                         ("position", "corridor 1, 7 metres")]
    assert [s.earcon for s in svc.said] == ["found", "lost", "found"]
    assert svc.said[1].frame == 19 + 100     # unsure_after_s = 10 s after the last trusted frame


def test_faults_preempt_and_never_speak_of_the_position():
    clock = ManualClock(0.0)
    svc = service(clock)
    walk(svc, clock, [("C1", 1.0, True)] * 3, events={1: lambda s: s.fault("index_damaged")})
    kinds = [k for k, _ in said(svc)]
    assert kinds == ["position", "fault"]
    assert svc.cut and svc.cut[0][1].kind == "position" and svc.cut[0][2] == "pre-empted"
    assert svc.said[1].t == pytest.approx(0.1)           # at once, not after the position
    for words in FAULT_WORDS.values():
        assert not any(w in words for w in ("where", "location", "sure", "lost", "position"))
    assert svc.fault("index_damaged") is None            # once per onset


def test_the_button_is_answered_within_one_frame_and_drops_the_stale_position():
    clock = ManualClock(0.0)
    svc = service(clock)
    asked = []

    def press(s):
        asked.append(clock.monotonic())
        s.ask("where")

    script = [("C1", i * 0.15, True) for i in range(300)]
    walk(svc, clock, script, events={1: press, 150: press})
    answers = [s for s in svc.said if s.kind == "answer"]
    assert len(answers) == 2
    for t_ask, answer in zip(asked, answers, strict=True):
        assert answer.t - t_ask <= 1.0 / FPS
    assert answers[1].text == "corridor 1, 22 metres, within 1 metre"
    # no stale message after a newer one: the frames said never go backwards
    frames = [s.frame for s in svc.said]
    assert frames == sorted(frames)


def test_newer_position_replaces_waiting_and_stale_ones_are_dropped():
    q = SpeechQueue(stale_s=2.0)
    q.push(Message("position", "corridor 1, 10 metres", 0.0))
    q.push(Message("fault", "camera stopped", 0.1))
    q.push(Message("position", "corridor 1, 12 metres", 0.5))
    assert [m.text for m in q.waiting] == ["camera stopped", "corridor 1, 12 metres"]
    assert q.pop(0.6).kind == "fault"
    assert q.pop(5.0) is None and q.dropped[-1][1] == "stale"


def test_speech_pauses_while_muted():
    clock = ManualClock(0.0)
    mute = Switch()
    svc = service(clock, mute=mute)

    def call(on):
        def f(s):
            mute.on = on
        return f

    script = [("C1", i * 0.15, True) for i in range(200)]
    walk(svc, clock, script, events={5: call(True), 40: lambda s: s.fault("camera_stopped"),
                                     150: call(False)})
    times = {s.text: s.t for s in svc.said}
    assert all(not 0.5 <= s.t < 15.0 for s in svc.said)  # nothing begun during the call
    assert times["camera stopped"] == pytest.approx(15.0)  # the fault waited, then first
    assert svc.cut[0][2] == "muted"


def test_long_press_repeats_the_last_message():
    clock = ManualClock(0.0)
    svc = service(clock)
    walk(svc, clock, [("C1", 4.0, True)] * 2)
    svc.repeat()
    assert [s.text for s in svc.said] == ["corridor 1, 4 metres"] * 2


def test_config_names_bad_keys_and_values(tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'every' in \\[speech\\]"):
        speech_config.from_dict({"speech": {"every": 5}})
    with pytest.raises(ConfigError, match="hysteresis_m = -1.0"):
        speech_config.from_dict({"speech": {"hysteresis_m": -1.0}})
    with pytest.raises(ConfigError, match="source = 'gpio' needs pin"):
        speech_config.from_dict({"mute": {"source": "gpio"}})
    path = tmp_path / "voice.toml"
    path.write_text('[speech]\nevery_m = 5\n[button]\npin = 27\n[camera]\nbackend = "v4l2"\n')
    cfg = speech_config.load(path)
    assert cfg.speech.every_m == 5.0 and cfg.button.pin == "27"
