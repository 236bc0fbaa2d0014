"""A mock I2C bus with simulated MPU-6050 and LSM6DS3 register maps.

:class:`MockI2CBus` offers the three smbus2 calls the drivers use and routes
them to chips by address (an absent address raises ``OSError`` errno 121,
``EREMOTEIO``, as the kernel does).  The chips sample a motion function
``motion(t) -> (accel (3,) m/s^2, gyro (3,) rad/s)`` on the clock: the
MPU-6050 pushes samples into its 1024-byte FIFO at its configured rate
(setting the overflow flag when full), the LSM6DS3 latches the latest.
"""

from __future__ import annotations

import errno
import math
import struct

from edge.hardware.clock import Clock

G = 9.80665


def still(t: float):
    """A sensor lying flat and still: gravity on +Z, no rotation."""
    return (0.0, 0.0, G), (0.0, 0.0, 0.0)


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


class MockI2CBus:
    """``{address: chip}``; chips implement ``read(reg, n) -> bytes`` and ``write(reg, value)``."""

    def __init__(self, chips: dict) -> None:
        self.chips = dict(chips)
        self.closed = False

    def _chip(self, address: int):
        chip = self.chips.get(address)
        if chip is None:
            raise OSError(errno.EREMOTEIO, f"no device at I2C address {address:#04x}")
        return chip

    def read_byte_data(self, address: int, register: int) -> int:
        return self._chip(address).read(register, 1)[0]

    def write_byte_data(self, address: int, register: int, value: int) -> None:
        self._chip(address).write(register, value & 0xFF)

    def read_i2c_block_data(self, address: int, register: int, length: int) -> list[int]:
        if not 1 <= length <= 32:
            raise OSError(errno.EINVAL, f"I2C block reads are 1..32 bytes, not {length}")
        return list(self._chip(address).read(register, length))

    def close(self) -> None:
        self.closed = True


class MockMpu6050:
    """The MPU-6050 registers edge uses, with a FIFO filled at ``1 kHz / (1 + SMPLRT_DIV)``."""

    def __init__(self, clock: Clock, motion=still) -> None:
        self.clock, self.motion = clock, motion
        self.regs = bytearray(128)
        self.regs[0x75] = 0x68
        self.regs[0x6B] = 0x40  # asleep at power-up
        self.fifo = bytearray()
        self._next_t: float | None = None

    def _rate(self) -> float:
        return 1000.0 / (1 + self.regs[0x19])

    def _fill(self) -> None:
        enabled = self.regs[0x6A] & 0x40 and self.regs[0x23] == 0x78 and not self.regs[0x6B] & 0x40
        now = self.clock.monotonic()
        if not enabled:
            self._next_t = None
            return
        if self._next_t is None:
            self._next_t = now + 1.0 / self._rate()
        while self._next_t <= now:
            accel, gyro = self.motion(self._next_t)
            a = [_i16(v * 16384.0 / G) for v in accel]
            g = [_i16(v * 131.0 * 180.0 / math.pi) for v in gyro]
            if len(self.fifo) + 12 > 1024:
                self.regs[0x3A] |= 0x10  # FIFO_OFLOW
            else:
                self.fifo += struct.pack(">6h", *a, *g)
            self._next_t += 1.0 / self._rate()

    def write(self, reg: int, value: int) -> None:
        if reg == 0x6A and value & 0x04:  # FIFO_RESET
            self.fifo.clear()
            self.regs[0x3A] &= ~0x10 & 0xFF
            self._next_t = None
            value &= ~0x04
        self._fill()
        self.regs[reg] = value
        self._fill()  # sampling starts the moment the FIFO is enabled

    def read(self, reg: int, n: int) -> bytes:
        self._fill()
        if reg == 0x74:
            out, self.fifo = bytes(self.fifo[:n]), self.fifo[n:]
            return out + bytes(n - len(out))
        if reg == 0x72:
            count = len(self.fifo)
            return bytes([count >> 8, count & 0xFF])[:n]
        out = bytes(self.regs[reg : reg + n])
        if reg == 0x3A:
            self.regs[0x3A] &= ~0x10 & 0xFF  # reading INT_STATUS clears it
        return out


class MockLsm6ds3:
    """The LSM6DS3 registers edge uses: new data every 1/104 s once both ODRs are set."""

    def __init__(self, clock: Clock, motion=still) -> None:
        self.clock, self.motion = clock, motion
        self.regs = bytearray(128)
        self.regs[0x0F] = 0x69
        self._last_read: float | None = None

    def write(self, reg: int, value: int) -> None:
        self.regs[reg] = value

    def read(self, reg: int, n: int) -> bytes:
        now = self.clock.monotonic()
        on = self.regs[0x10] >> 4 and self.regs[0x11] >> 4
        if reg == 0x1E:
            fresh = on and (self._last_read is None or now - self._last_read >= 1 / 104.0)
            return bytes([0x03 if fresh else 0x00])
        if reg == 0x22 and n == 12:
            self._last_read = now
            accel, gyro = self.motion(now)
            g = [_i16(v / (8.75e-3 * math.pi / 180.0)) for v in gyro]
            a = [_i16(v / (0.061e-3 * G)) for v in accel]
            return struct.pack("<6h", *g, *a)
        return bytes(self.regs[reg : reg + n])
