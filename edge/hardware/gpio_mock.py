"""gpiozero's ``MockFactory`` on an :class:`edge.hardware.clock.Clock`.

gpiozero's ``MockPin`` timestamps its edges with ``time.monotonic()``.
:class:`ClockedMockFactory` makes the same pins read a clock of ours
instead, so a :class:`~edge.hardware.clock.ManualClock` gives edges exact,
reproducible times and no test has to sleep.  Everything else is gpiozero's
own mock: ``factory.pin(17).drive_high()`` fires the pin's ``when_changed``.
"""

from __future__ import annotations

from gpiozero.pins.mock import MockFactory, MockPin, PinState

from edge.hardware.clock import Clock, SystemClock


class ClockedMockPin(MockPin):
    """A ``MockPin`` whose state changes are stamped by its factory's clock."""

    def _change_state(self, value):
        if self._state != value:
            t = self._factory.ticks()
            self._state = value
            self.states.append(PinState(t - self._last_change, value))
            self._last_change = t
            return True
        return False

    def clear_states(self):
        self._last_change = self._factory.ticks()
        self.states = [PinState(0.0, self._state)]


class ClockedMockFactory(MockFactory):
    """``MockFactory`` whose ticks are ``clock.monotonic()`` seconds."""

    def __init__(self, clock: Clock | None = None, revision=None, pin_class=None) -> None:
        self.clock = clock if clock is not None else SystemClock()
        super().__init__(revision=revision, pin_class=pin_class or ClockedMockPin)

    def ticks(self):  # gpiozero declares it static on MockFactory; ours reads the clock
        return self.clock.monotonic()

    @staticmethod
    def ticks_diff(later, earlier):
        return later - earlier
