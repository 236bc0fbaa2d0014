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


class QuadratureDriver:
    """Drives two mock pins through a quadrature signal at exact times on a ManualClock.

    ``times`` ``(K,)`` monotonic seconds, increasing; ``states`` ``(K,)`` the
    ``AB`` state after each transition (from :meth:`edge.synth.wheel.SimulatedWheel.quadrature`,
    or any other source).  Each transition is scheduled with
    :meth:`~edge.hardware.clock.ManualClock.call_at`, so however far the clock
    is advanced, every edge is driven at its own time and timestamped with it.
    A transition that changes both bits drives A then B at the same instant.
    ``bounce`` adds that many extra toggles of the changing pin, ``bounce_s``
    apart, after every ``bounce_every``-th edge (contact chatter).
    """

    def __init__(self, clock, pin_a, pin_b, times, states, *, bounce: int = 0,
                 bounce_s: float = 20e-6, bounce_every: int = 0) -> None:
        self.clock, self.pin_a, self.pin_b = clock, pin_a, pin_b
        self.times = [float(t) for t in times]
        self.states = [int(s) & 3 for s in states]
        self.bounce, self.bounce_s, self.bounce_every = bounce, bounce_s, bounce_every
        self.driven = 0
        self._state = (2 if pin_a.state else 0) | (1 if pin_b.state else 0)

    def start(self) -> None:
        """Schedule the first transition (the rest follow one by one)."""
        if self.times:
            self.clock.call_at(self.times[0], self._fire)

    @staticmethod
    def _drive(pin, level) -> None:
        pin.drive_high() if level else pin.drive_low()

    def _fire(self) -> None:
        k = self.driven
        new = self.states[k]
        changed = self._state ^ new
        if changed & 2:
            self._drive(self.pin_a, new & 2)
        if changed & 1:
            self._drive(self.pin_b, new & 1)
        self._state = new
        self.driven += 1
        if self.bounce and self.bounce_every and self.driven % self.bounce_every == 0 and changed in (1, 2):
            self._chatter(self.pin_a if changed == 2 else self.pin_b, bool(new & changed), self.bounce)
        if self.driven < len(self.times):
            self.clock.call_at(self.times[self.driven], self._fire)

    def _chatter(self, pin, level: bool, n: int) -> None:
        for i in range(n):
            self.clock.call_at(self.clock.monotonic() + (i + 1) * self.bounce_s,
                               lambda p=pin, v=(not level) if i % 2 == 0 else level: self._drive(p, v))
        if n % 2:  # end on the settled level
            self.clock.call_at(self.clock.monotonic() + (n + 1) * self.bounce_s,
                               lambda p=pin: self._drive(p, level))
