"""I2C accelerometer + gyroscope: MPU-6050 and LSM6DS3 through smbus2.

- :class:`Mpu6050` (InvenSense MPU-6000/6050 register map, rev 4.2):
  DLPF 44 Hz, 1 kHz internal rate divided by ``SMPLRT_DIV`` to ``rate_hz``,
  +-2 g (16384 LSB/g), +-250 deg/s (131 LSB/(deg/s)); samples go into the
  sensor's 1024-byte FIFO (12 bytes each: accel XYZ, gyro XYZ, big-endian
  int16) and :meth:`Mpu6050.poll` drains it, so polling at the camera's
  rate loses nothing.  Sample times are counted back from the read time by
  the sample period.  A FIFO overflow is counted and the FIFO reset.
- :class:`Lsm6ds3` (ST LSM6DS3 datasheet): 104 Hz, +-2 g (0.061 mg/LSB),
  245 dps (8.75 mdps/LSB), little-endian; one sample per poll from the
  output registers when a new one is ready (``STATUS_REG``).

The bus is anything with smbus2's ``read_byte_data``, ``write_byte_data``
and ``read_i2c_block_data``: ``smbus2.SMBus(1)`` on a Pi, or
:class:`edge.hardware.imu_mock.MockI2CBus` in tests.
"""

from __future__ import annotations

import math
import struct

from edge.errors import HardwareError
from edge.hardware.base import Imu, ImuSample
from edge.hardware.clock import Clock, SystemClock

G = 9.80665
DEG = math.pi / 180.0



def check_who_am_i(bus, address: int, register: int, expected: tuple[int, ...], model: str) -> None:
    """HardwareError unless the I2C device at ``address`` answers ``register`` (its WHO_AM_I)
    with one of ``expected``; ``model`` names the part the configuration asked for."""
    try:
        who = bus.read_byte_data(address, register)
    except OSError as exc:
        raise HardwareError(f"no IMU answers at I2C address {address:#04x} ({exc}); check "
                            "wiring, [imu] address and dtparam=i2c_arm=on") from exc
    if who not in expected:
        raise HardwareError(f"the device at {address:#04x} says WHO_AM_I={who:#04x}, not an "
                            f"{model}; set [imu] model")

class Mpu6050(Imu):
    """MPU-6050 at ``address`` (0x68, or 0x69 with AD0 high) on ``bus``."""

    WHO_AM_I, PWR_MGMT_1, SMPLRT_DIV, CONFIG = 0x75, 0x6B, 0x19, 0x1A
    GYRO_CONFIG, ACCEL_CONFIG, FIFO_EN, USER_CTRL = 0x1B, 0x1C, 0x23, 0x6A
    INT_STATUS, FIFO_COUNTH, FIFO_R_W = 0x3A, 0x72, 0x74
    SAMPLE = 12
    FIFO_SIZE = 1024
    ACCEL_LSB = 16384.0 / G  # LSB per m/s^2 at +-2 g
    GYRO_LSB = 131.0 / DEG  # LSB per rad/s at +-250 deg/s

    def __init__(self, bus, address: int = 0x68, rate_hz: float = 100.0, clock: Clock | None = None) -> None:
        self.bus, self.address = bus, address
        self.div = max(0, min(255, round(1000.0 / rate_hz) - 1))
        self.rate_hz = 1000.0 / (1 + self.div)
        self.clock = clock if clock is not None else SystemClock()
        self.overflows = 0
        self._started = False
        self._last_t: float | None = None

    def _w(self, reg: int, value: int) -> None:
        self.bus.write_byte_data(self.address, reg, value)

    def start(self) -> None:
        check_who_am_i(self.bus, self.address, self.WHO_AM_I, (0x68, 0x72, 0x70), "MPU-6050 (0x68)")
        self._w(self.PWR_MGMT_1, 0x01)  # awake, PLL on the X gyro
        self._w(self.CONFIG, 0x03)  # DLPF 44 Hz: internal rate 1 kHz
        self._w(self.SMPLRT_DIV, self.div)
        self._w(self.GYRO_CONFIG, 0x00)
        self._w(self.ACCEL_CONFIG, 0x00)
        self._reset_fifo()
        self._started = True

    def _reset_fifo(self) -> None:
        self._w(self.USER_CTRL, 0x04)  # FIFO_RESET
        self._w(self.FIFO_EN, 0x78)  # accel + gyro XYZ
        self._w(self.USER_CTRL, 0x40)  # FIFO_EN
        self._last_t = self.clock.monotonic()

    def _count(self) -> int:
        hi, lo = self.bus.read_i2c_block_data(self.address, self.FIFO_COUNTH, 2)
        return (hi << 8) | lo

    def poll(self) -> list[ImuSample]:
        if not self._started:
            return []
        if self.bus.read_byte_data(self.address, self.INT_STATUS) & 0x10:
            self.overflows += 1
            self._reset_fifo()
            return []
        n = self._count() // self.SAMPLE
        if n == 0:
            return []
        t_read = self.clock.monotonic()
        raw = bytearray()
        need = n * self.SAMPLE
        while len(raw) < need:
            raw += bytes(self.bus.read_i2c_block_data(self.address, self.FIFO_R_W, min(24, need - len(raw))))
        period = 1.0 / self.rate_hz
        out = []
        for i in range(n):
            ax, ay, az, gx, gy, gz = struct.unpack_from(">6h", raw, i * self.SAMPLE)
            t = t_read - (n - 1 - i) * period
            if self._last_t is not None:
                t = max(t, self._last_t + 1e-6)
            self._last_t = t
            out.append(ImuSample(t, (ax / self.ACCEL_LSB, ay / self.ACCEL_LSB, az / self.ACCEL_LSB),
                                 (gx / self.GYRO_LSB, gy / self.GYRO_LSB, gz / self.GYRO_LSB)))
        return out

    def stop(self) -> None:
        if self._started:
            self._started = False
            try:
                self._w(self.PWR_MGMT_1, 0x40)  # sleep
            except OSError:
                pass


class Lsm6ds3(Imu):
    """LSM6DS3 at ``address`` (0x6a, or 0x6b with SA0 high) on ``bus``, 104 Hz."""

    WHO_AM_I, CTRL1_XL, CTRL2_G, STATUS_REG, OUTX_L_G = 0x0F, 0x10, 0x11, 0x1E, 0x22
    ACCEL_SCALE = 0.061e-3 * G  # m/s^2 per LSB at +-2 g
    GYRO_SCALE = 8.75e-3 * DEG  # rad/s per LSB at 245 dps

    def __init__(self, bus, address: int = 0x6A, rate_hz: float = 104.0, clock: Clock | None = None) -> None:
        self.bus, self.address, self.rate_hz = bus, address, 104.0
        self.clock = clock if clock is not None else SystemClock()
        self._started = False

    def start(self) -> None:
        check_who_am_i(self.bus, self.address, self.WHO_AM_I, (0x69, 0x6A), "LSM6DS3 (0x69/0x6a)")
        self.bus.write_byte_data(self.address, self.CTRL1_XL, 0x40)  # 104 Hz, +-2 g
        self.bus.write_byte_data(self.address, self.CTRL2_G, 0x40)  # 104 Hz, 245 dps
        self._started = True

    def poll(self) -> list[ImuSample]:
        if not self._started or (self.bus.read_byte_data(self.address, self.STATUS_REG) & 0x03) != 0x03:
            return []
        data = bytes(self.bus.read_i2c_block_data(self.address, self.OUTX_L_G, 12))
        gx, gy, gz, ax, ay, az = struct.unpack("<6h", data)
        s, g = self.ACCEL_SCALE, self.GYRO_SCALE
        return [ImuSample(self.clock.monotonic(), (ax * s, ay * s, az * s), (gx * g, gy * g, gz * g))]

    def stop(self) -> None:
        if self._started:
            self._started = False
            try:
                self.bus.write_byte_data(self.address, self.CTRL1_XL, 0x00)
                self.bus.write_byte_data(self.address, self.CTRL2_G, 0x00)
            except OSError:
                pass


MODELS = {"mpu6050": (Mpu6050, 0x68), "lsm6ds3": (Lsm6ds3, 0x6A)}


def open_imu(model: str, bus: int = 1, address: int | None = None, *, rate_hz: float = 100.0,
             clock: Clock | None = None, mock: bool = False) -> Imu:
    """The sensor ``model`` on I2C bus ``bus`` (``/dev/i2c-<bus>``), or on a mock bus."""
    if model not in MODELS:
        raise HardwareError(f"IMU model {model!r} is not supported; use one of {', '.join(MODELS)}")
    cls, default = MODELS[model]
    address = address or default
    clock = clock if clock is not None else SystemClock()
    if mock:
        from edge.hardware.imu_mock import MockI2CBus, MockLsm6ds3, MockMpu6050

        chip = (MockMpu6050 if model == "mpu6050" else MockLsm6ds3)(clock)
        i2c = MockI2CBus({address: chip})
    else:
        try:
            from smbus2 import SMBus

            i2c = SMBus(bus)
        except (OSError, FileNotFoundError) as exc:
            raise HardwareError(f"I2C bus /dev/i2c-{bus} could not be opened ({exc}); enable it with "
                                "dtparam=i2c_arm=on (firmware/pi/config.txt) and join group i2c") from exc
    return cls(i2c, address, rate_hz, clock)
