"""x4 quadrature decoding: every edge, direction, bounce and impossible transitions."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from edge.hardware.clock import ManualClock
from edge.hardware.gpio_mock import ClockedMockFactory
from edge.hardware.quadrature import TRANSITIONS, QuadratureDecoder, step
from edge.hardware.wheel_gpio import GpioWheel

FORWARD = [0b00, 0b01, 0b11, 0b10]  # AB states walked clockwise


def test_table_matches_the_gray_cycle():
    for i, s in enumerate(FORWARD):
        nxt = FORWARD[(i + 1) % 4]
        assert step(s, nxt) == +1
        assert step(nxt, s) == -1
        assert step(s, s) == 0
        assert step(s, s ^ 0b11) is None  # both bits: impossible
    assert sum(1 for v in TRANSITIONS if v is None) == 4


def _states(deltas, start=0):
    """The AB states after each signed quarter step."""
    i, out = start, []
    for d in deltas:
        i = (i + d) % 4
        out.append(FORWARD[i])
    return out


@given(st.lists(st.sampled_from([-1, 1]), max_size=200))
def test_any_walk_counts_net_edges(deltas):
    dec = QuadratureDecoder(initial=0)
    for k, s in enumerate(_states(deltas)):
        dec.sample(k * 1e-3, s)
    dec.flush()
    assert dec.ticks == sum(deltas)
    assert dec.edges == len(deltas)
    assert dec.errors == 0


def test_impossible_transition_counted_not_ticked():
    dec = QuadratureDecoder(initial=0b00)
    dec.sample(0.0, 0b01)  # +1
    dec.sample(0.1, 0b10)  # 01 -> 10: both bits
    dec.sample(0.2, 0b00)  # 10 -> 00: +1
    assert (dec.ticks, dec.errors, dec.edges) == (2, 1, 2)


def test_bounce_pairs_are_dropped_and_edge_keeps_its_time():
    dec = QuadratureDecoder(initial=0b00, glitch_s=1e-3)
    out = []
    # B rises, chatters three times within 300 us, then settles high
    for t, level in [(0.0, 1), (1e-4, 0), (2e-4, 1), (3e-4, 0), (4e-4, 1)]:
        out += dec.channel_edge(t, 1, level)
    out += dec.channel_edge(0.010, 0, 1)  # A rises: commits the held B edge
    out += dec.flush()
    assert out == [(4e-4, 1), (0.010, 2)]
    assert dec.bounces == 2


def _drive(pin, level):
    pin.drive_high() if level else pin.drive_low()


@pytest.fixture
def wheel():
    clock = ManualClock()
    factory = ClockedMockFactory(clock)
    w = GpioWheel(17, 18, pin_factory=factory, clock=clock, pull="down", glitch_s=5e-4)
    w.start()
    yield w, clock, factory.pin(17), factory.pin(18)
    w.stop()


def test_gpio_wheel_forward_reverse_bounce_exact(wheel):
    w, clock, a, b = wheel
    pins = {0b10: a, 0b01: b}
    state, expected = 0b00, []

    def move(d, dt=0.01):
        nonlocal state
        clock.advance(dt)
        i = FORWARD.index(state)
        new = FORWARD[(i + d) % 4]
        changed = state ^ new
        pin = pins[changed]
        _drive(pin, new & changed)
        state = new
        expected.append((clock.monotonic(), (expected[-1][1] if expected else 0) + d))

    for _ in range(40):
        move(+1)
    # contact bounce on A at the next forward edge: 3 extra toggles within 300 us
    clock.advance(0.01)
    t_settle = None
    i = FORWARD.index(state)
    new = FORWARD[(i + 1) % 4]
    pin = pins[state ^ new]
    level = new & (state ^ new)
    for k in range(4):
        _drive(pin, level if k % 2 == 0 else not level)
        clock.advance(1e-4)
    _drive(pin, level)
    t_settle = clock.monotonic()
    state = new
    expected.append((t_settle, expected[-1][1] + 1))
    for _ in range(15):  # walking back
        move(-1)
    for _ in range(5):
        move(+1)
    clock.advance(0.01)
    edges = w.poll()
    assert [e.ticks for e in edges] == [k for _, k in expected]
    assert [e.t_mono for e in edges] == pytest.approx([t for t, _ in expected], abs=1e-9)
    assert w.ticks == 40 + 1 - 15 + 5
    assert w.counters()["bounces"] == 2
    assert w.counters()["errors"] == 0
    assert w.poll() == []


def test_edge_held_in_glitch_window_appears_after_it(wheel):
    w, clock, a, b = wheel
    clock.advance(0.1)
    b.drive_high()  # +1, held for 0.5 ms
    assert w.poll() == []
    clock.advance(1e-3)
    (e,) = w.poll()
    assert (e.t_mono, e.ticks) == (pytest.approx(1000.1), 1)


def test_stop_commits_held_edge_and_releases_pins(wheel):
    w, clock, a, b = wheel
    b.drive_high()
    w.stop()
    assert [e.ticks for e in w.poll()] == [1]
    assert a.when_changed is None


def test_bad_pin_names_the_pins():
    from edge.errors import HardwareError

    clock = ManualClock()
    w = GpioWheel("GPIO99", 18, pin_factory=ClockedMockFactory(clock), clock=clock)
    with pytest.raises(HardwareError, match="GPIO99"):
        w.start()
