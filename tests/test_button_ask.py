"""The push button on gpiozero's mock pins: a short press asks, a long one repeats."""

from __future__ import annotations

import pytest
from gpiozero.pins.mock import MockFactory

from edge.errors import HardwareError
from edge.hardware.clock import ManualClock
from edge.speech.button import AskButton


def test_short_press_asks_long_press_repeats():
    clock = ManualClock(0.0)
    factory = MockFactory()
    calls = []
    button = AskButton("GPIO27", lambda: calls.append(("ask", clock.monotonic())),
                       lambda: calls.append(("repeat", clock.monotonic())),
                       long_press_s=1.0, pin_factory=factory, clock=clock.monotonic)
    pin = factory.pin(27)
    pin.drive_low()
    clock.advance(0.2)
    pin.drive_high()                 # short: answered on release, at once
    clock.advance(1.0)
    pin.drive_low()
    clock.advance(1.5)
    pin.drive_high()                 # long
    clock.advance(0.01)
    pin.drive_low()                  # chatter right after a release: ignored
    pin.drive_high()
    assert calls == [("ask", pytest.approx(0.2)), ("repeat", pytest.approx(2.7))]
    button.close()


def test_a_bad_pin_is_named():
    with pytest.raises(HardwareError, match=r"\[button\] pin = 'GPIO99'"):
        AskButton("GPIO99", lambda: None, lambda: None, pin_factory=MockFactory())


class InstantSpeaker:
    playing = None

    def start(self, message):
        self.playing = message

    def busy(self):
        return False

    def stop(self):
        self.playing = None

    def close(self, wait_s=0):
        pass


def test_a_press_mid_walk_is_answered_before_the_next_frame():
    from edge.localize.pipeline import Estimate
    from edge.speech.service import SpeechService

    clock = ManualClock(0.0)
    factory = MockFactory()
    svc = SpeechService(None, InstantSpeaker(), {"C1": "corridor 1"}, clock=clock.monotonic)
    AskButton(27, svc.ask, svc.repeat, pin_factory=factory, clock=clock.monotonic)
    for i in range(30):
        svc.offer(Estimate(i, clock.monotonic(), "C1", 0.2 * i, 0.9, True, 0.9, "C1", 0.2 * i, 1.0, 0.01))
        if i == 20:
            factory.pin(27).drive_low()
            clock.advance(0.03)
            factory.pin(27).drive_high()
            pressed = clock.monotonic()
        clock.advance(0.1 - (0.03 if i == 20 else 0.0))
    answer = next(s for s in svc.said if s.kind == "answer")
    assert answer.t == pytest.approx(pressed) and answer.frame == 20
    assert answer.text == "corridor 1, 4 metres, within 1 metre"
