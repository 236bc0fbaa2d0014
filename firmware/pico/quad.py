# edge wheel bridge: x4 quadrature decoding, device side (MicroPython, also CPython).
#
# The same transition table as edge/hardware/quadrature.py (see its docstring
# for the state diagram): the state is the two bits AB; TABLE[(old << 2) | new]
# is +1, -1, 0, or 2 for an impossible transition (both bits changed).
# Bounce on one channel nets to zero ticks in x4 decoding; the interrupt
# handler timestamps each edge, so the host sees every counted edge.

BAD = 2
TABLE = (
    0, 1, -1, BAD,
    -1, 0, BAD, 1,
    1, BAD, 0, -1,
    BAD, -1, 1, 0,
)


class Quadrature:
    def __init__(self, state=0):
        self.state = state & 3
        self.ticks = 0
        self.errors = 0

    def update(self, new):
        """Pins now read ``new`` (AB); return the tick change (0 when none or impossible)."""
        new &= 3
        d = TABLE[(self.state << 2) | new]
        self.state = new
        if d == BAD:
            self.errors += 1
            return 0
        self.ticks += d
        return d
