"""x4 quadrature decoding with bounce and glitch rejection.

A surveyor's wheel's encoder has two channels, A and B, 90 degrees apart.
Every edge on either channel is one *tick* (x4 decoding: four ticks per
quadrature cycle), signed by the direction of rotation.  Write the state as
the two bits ``AB``.  Forward motion walks the square clockwise, backward
motion anticlockwise; the diagonals change both bits at once and cannot
happen between two samples of a working encoder (an edge was missed)::

                  B rises: +1
          [00] ---------------> [01]
           ^ |  <--------------  | ^
           | |    B falls: -1    | |
  A falls: | | A rises:          | | A falls:
       +1  | |   -1     A rises: | |   -1
           | v             +1    v |
          [10] <--------------- [11]
               --------------->
        B falls: +1 (11 -> 10);  B rises: -1 (10 -> 11)

    00 <-> 11 and 01 <-> 10 (both bits change): impossible, counted in
    ``errors``, the state resynchronised, no tick counted.

:data:`TRANSITIONS` is that diagram as a table indexed by
``(old_state << 2) | new_state``; ``None`` marks impossible transitions.

Bounce: a contact that chatters toggles one channel back and forth within
microseconds.  An edge is held for ``glitch_s`` seconds; if the same channel
returns to its previous level within that time, both edges are dropped (one
``bounce``), otherwise the held edge is committed with its own timestamp.
Real motion never toggles the same channel twice without an edge on the
other channel in between, except when the wheel reverses exactly on an edge,
which nets to zero ticks either way.

gpiozero's ``RotaryEncoder`` is not used: it counts one step per four edges
and clamps at ``max_steps`` (16 by default).
"""

from __future__ import annotations

from dataclasses import dataclass

#: ``TRANSITIONS[(old << 2) | new]``: +1, -1, 0 (no change) or ``None`` (impossible).
TRANSITIONS: tuple[int | None, ...] = (
    # new:  00    01    10    11        old
    0, +1, -1, None,  # 00
    -1, 0, None, +1,  # 01
    +1, None, 0, -1,  # 10
    None, -1, +1, 0,  # 11
)


def step(old: int, new: int) -> int | None:
    """The tick change of the transition ``old -> new`` (states ``AB`` as 0..3)."""
    return TRANSITIONS[((old & 3) << 2) | (new & 3)]


@dataclass
class _Held:
    t: float
    channel: int
    before: int  # state before this edge
    after: int  # state after this edge
    delta: int


class QuadratureDecoder:
    """Turns channel edges into signed cumulative ticks.

    Parameters
    ----------
    initial : the starting state ``AB`` (0..3), read from the pins.
    glitch_s : seconds an edge is held to reject bounce; 0 commits every edge at once.
    ticks : the starting cumulative count.

    Counters: ``ticks`` (cumulative, signed), ``edges`` (edges committed),
    ``bounces`` (edge pairs dropped), ``errors`` (impossible transitions),
    ``repeats`` (events that did not change the level).
    """

    def __init__(self, initial: int = 0, glitch_s: float = 0.0, ticks: int = 0) -> None:
        if glitch_s < 0:
            raise ValueError(f"glitch_s must be >= 0 seconds, got {glitch_s}")
        self.state = initial & 3
        self.glitch_s = float(glitch_s)
        self.ticks = int(ticks)
        self.edges = 0
        self.bounces = 0
        self.errors = 0
        self.repeats = 0
        self._held: _Held | None = None

    def channel_edge(self, t: float, channel: int, level: int) -> list[tuple[float, int]]:
        """Channel ``0`` (A) or ``1`` (B) went to ``level`` at ``t`` seconds.

        Returns the edges committed by this event as ``(t, cumulative ticks)``.
        """
        bit = 2 if channel == 0 else 1
        new = (self.state | bit) if level else (self.state & ~bit)
        return self.sample(t, new, channel)

    def sample(self, t: float, new: int, channel: int | None = None) -> list[tuple[float, int]]:
        """The pins read ``new`` (state ``AB``) at ``t``; returns committed ``(t, ticks)`` edges."""
        out: list[tuple[float, int]] = []
        new &= 3
        held = self._held
        if held is not None and t - held.t >= self.glitch_s:
            out.extend(self._commit())
            held = None
        if new == self.state:
            self.repeats += 1
            return out
        delta = step(self.state, new)
        if delta is None:
            out.extend(self._commit())
            self.errors += 1
            self.state = new
            return out
        if channel is None:
            changed = self.state ^ new
            channel = 0 if changed == 2 else 1
        if held is not None:
            if held.channel == channel and new == held.before:
                # the channel went back within the glitch window: a bounce
                self._held = None
                self.state = new
                self.bounces += 1
                return out
            out.extend(self._commit())
        self._held = _Held(t, channel, self.state, new, delta)
        self.state = new
        if self.glitch_s == 0.0:
            out.extend(self._commit())
        return out

    def flush(self, now: float | None = None) -> list[tuple[float, int]]:
        """Commit a held edge older than the glitch window (all, when ``now`` is ``None``)."""
        held = self._held
        if held is None or (now is not None and now - held.t < self.glitch_s):
            return []
        return self._commit()

    def _commit(self) -> list[tuple[float, int]]:
        held = self._held
        if held is None:
            return []
        self._held = None
        self.ticks += held.delta
        self.edges += 1
        return [(held.t, self.ticks)]
