# edge wheel bridge firmware for a Raspberry Pi Pico (RP2040), MicroPython.
#
# Counts every edge of a quadrature encoder on GP2 (A) and GP3 (B) with pin
# interrupts (soft IRQs), timestamps each with the microsecond clock, and sends one
# framed message per edge over USB serial (edgeproto.py), a heartbeat every
# 100 ms, and a hello after boot.  Copy edgeproto.py, quad.py and main.py to
# the board (e.g. `mpremote cp edgeproto.py quad.py main.py :`).
import sys
import time

import edgeproto
import machine
import micropython
import quad

PIN_A = 2
PIN_B = 3
HEARTBEAT_US = 100_000
RING = 256

micropython.alloc_emergency_exception_buf(100)


class Clock64:
    """time.ticks_us() wraps (2**30 us on rp2); extend it to 64 bits.

    Only the main loop extends (``extend``, ``now``); the interrupt handler
    takes ``raw()`` readings, which the main loop extends in order.  Both run
    in one context, so there is no race on the state, and the loop services
    the ring far more often than the 9 minutes half a wrap takes.
    """

    def __init__(self):
        self.last = time.ticks_us()
        self.total = 0

    @staticmethod
    def raw():
        return time.ticks_us()

    def extend(self, raw):
        self.total += time.ticks_diff(raw, self.last)
        self.last = raw
        return self.total

    def now(self):
        return self.extend(time.ticks_us())


class Bridge:
    """Counts in the pin interrupt, sends from the main loop.

    The ring buffer has one producer (the soft IRQ handler, which writes a
    slot and then moves ``head``) and one consumer (the main loop, which
    reads a slot and then moves ``tail``); each index is written by one side
    only, so no interrupt masking is needed.
    """

    def __init__(self, pin_a, pin_b, out, clock):
        self.a = pin_a
        self.b = pin_b
        self.out = out
        self.clock = clock
        self.q = quad.Quadrature((self.a.value() << 1) | self.b.value())
        self.ring = [(0, 0)] * RING
        self.head = 0
        self.tail = 0
        self.overflows = 0
        self.seq = 0
        self.boot_id = clock.now() & 0xFFFFFFFF

    def on_edge(self, _pin):
        raw = self.clock.raw()
        if self.q.update((self.a.value() << 1) | self.b.value()) == 0:
            return
        nxt = (self.head + 1) % RING
        if nxt == self.tail:
            self.overflows += 1  # the count stays right; the next message carries it
            return
        self.ring[self.head] = (raw, self.q.ticks)
        self.head = nxt

    def send(self, kind, t_us, ticks):
        self.out.write(edgeproto.pack(kind, self.seq, t_us, ticks, self.boot_id))
        self.seq += 1

    def hello(self):
        self.send(edgeproto.HELLO, self.clock.now(), self.q.ticks)

    def service(self):
        """Send queued edges; return how many."""
        sent = 0
        while self.tail != self.head:
            raw, ticks = self.ring[self.tail]
            self.tail = (self.tail + 1) % RING
            self.send(edgeproto.EDGE, self.clock.extend(raw), ticks)
            sent += 1
        return sent

    def heartbeat(self):
        self.send(edgeproto.HEARTBEAT, self.clock.now(), self.q.ticks)


def main():
    pull = machine.Pin.PULL_UP
    a = machine.Pin(PIN_A, machine.Pin.IN, pull)
    b = machine.Pin(PIN_B, machine.Pin.IN, pull)
    bridge = Bridge(a, b, sys.stdout.buffer, Clock64())
    trigger = machine.Pin.IRQ_RISING | machine.Pin.IRQ_FALLING
    a.irq(bridge.on_edge, trigger)
    b.irq(bridge.on_edge, trigger)
    bridge.hello()
    next_beat = bridge.clock.now() + HEARTBEAT_US
    while True:
        bridge.service()
        if bridge.clock.now() >= next_beat:
            bridge.heartbeat()
            next_beat += HEARTBEAT_US
        time.sleep_us(200)


if __name__ == "__main__":
    main()
