"""The push button that asks: a short press says "where am I", a long press repeats.

A gpiozero ``Button`` (to ground, with the pull-up); the press's length is
measured from its own press and release callbacks on ``clock`` (so a
gpiozero ``MockFactory`` and a ManualClock test it without sleeping): a
release ``long_press_s`` or more after the press repeats the last message,
a shorter one asks where.  Presses within ``debounce_s`` of the last
release are contact chatter and ignored.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from edge.errors import HardwareError


class AskButton:
    """Calls ``on_ask()`` on a short press and ``on_repeat()`` on a long one.

    Parameters
    ----------
    pin : a gpiozero pin name (``"GPIO27"``, ``27``).
    on_ask, on_repeat : called on gpiozero's thread.
    long_press_s : a press held this long (seconds) or longer is a long press.
    pin_factory : gpiozero pin factory (``None``: gpiozero's default).
    clock : monotonic seconds.
    """

    def __init__(self, pin, on_ask: Callable[[], object], on_repeat: Callable[[], object],
                 long_press_s: float = 1.0, pin_factory=None,
                 clock: Callable[[], float] = time.monotonic, debounce_s: float = 0.05) -> None:
        self.on_ask, self.on_repeat = on_ask, on_repeat
        self.long_press_s = long_press_s
        self.clock = clock
        self.debounce_s = debounce_s
        self._pressed_at: float | None = None
        self._released_at: float | None = None
        self.presses: list[tuple[float, str]] = []   # (release time, "ask" | "repeat")
        try:
            from gpiozero import Button

            self.button = Button(pin, pull_up=True, bounce_time=None, pin_factory=pin_factory)
        except Exception as exc:  # gpiozero's PinInvalidPin, GPIOPinInUse, BadPinFactory, ...
            raise HardwareError(f"the ask button, [button] pin = {pin!r}, could not be set up: {exc}; "
                                "check the pin (a BCM number such as 27), the wiring and group gpio") from exc
        self.button.when_pressed = self._down
        self.button.when_released = self._up

    def _down(self) -> None:
        now = self.clock()
        if self._released_at is not None and now - self._released_at < self.debounce_s:
            return
        self._pressed_at = now

    def _up(self) -> None:
        now = self.clock()
        if self._pressed_at is None:
            return
        held = now - self._pressed_at
        self._pressed_at = None
        self._released_at = now
        if held >= self.long_press_s:
            self.presses.append((now, "repeat"))
            self.on_repeat()
        else:
            self.presses.append((now, "ask"))
            self.on_ask()

    def close(self) -> None:
        self.button.close()
