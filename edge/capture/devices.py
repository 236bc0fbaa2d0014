"""Devices from configuration: the camera, wheel and IMU backends ``edge record`` uses.

The backend is chosen by configuration (``[camera] backend``, ``[wheel]
backend``, ``[imu]``), never by whether a test is running.

The ``synthetic`` camera is not made here: the synthetic world sits above
the capture layer and builds its devices itself
(:func:`edge.synth.devices.synthetic_devices`: a pass of the world on a
:class:`~edge.hardware.clock.ManualClock`, its wheel driving gpiozero mock
pins of a real :class:`~edge.hardware.wheel_gpio.GpioWheel`); ``edge
record`` hands them to the :class:`~edge.capture.recorder.Recorder`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from edge.capture.config import RecordConfig
from edge.errors import ConfigError
from edge.hardware.base import Camera, WheelEncoder
from edge.hardware.clock import Clock, SystemClock

_SYNTHETIC = ("the synthetic world's devices are built by edge.synth.devices.synthetic_devices(cfg) "
              "and handed to the recorder (Recorder(cfg, devices=...)); edge record does this")


@dataclass
class Devices:
    """What one recording uses.

    ``meta`` goes into the pass; ``simulation`` (an object with ``start()``,
    e.g. a :class:`~edge.hardware.gpio_mock.QuadratureDriver`) is started
    with the devices; a camera with ``true_positions`` (a simulation) has
    them saved in the pass (:mod:`edge.capture.truth`).
    """

    clock: Clock
    camera: Camera
    wheel: WheelEncoder
    imu: object | None = None
    metres_per_tick: float | None = None
    meta: dict = field(default_factory=dict)
    simulation: object | None = None


def pin_factory_for(name: str, clock: Clock):
    """A gpiozero pin factory by name: ``""`` gpiozero's default, ``"mock"`` mock pins on ``clock``."""
    if not name:
        return None
    if name == "mock":
        from edge.hardware.gpio_mock import ClockedMockFactory

        return ClockedMockFactory(clock)
    from importlib.metadata import entry_points

    for ep in entry_points(group="gpiozero_pin_factories"):
        if ep.name == name.lower():
            try:
                return ep.load()()
            except Exception as exc:
                raise ConfigError(f"pin_factory = {name!r} could not be loaded ({exc}); on a Pi "
                                  "install python3-lgpio, or use pin_factory = 'mock'") from exc
    names = sorted(ep.name for ep in entry_points(group="gpiozero_pin_factories"))
    raise ConfigError(f"pin_factory = {name!r} is not a gpiozero pin factory; known: {', '.join(names)}, mock")


def make_camera(cfg: RecordConfig, clock: Clock) -> Camera:
    """The camera of ``[camera]``, read in its own thread where ``reader`` says so."""
    camera = _make_camera(cfg, clock)
    c = cfg.camera
    if c.reader == "thread" or (c.reader == "auto" and c.backend in ("v4l2", "picamera2")):
        from edge.hardware.camera_thread import ThreadedCamera

        name = f"camera {c.device!r}" if c.backend == "v4l2" else f"camera {c.backend}"
        return ThreadedCamera(camera, c.queue_frames, timeout_s=c.read_timeout_s + 1.0, clock=clock, name=name)
    return camera


def _make_camera(cfg: RecordConfig, clock: Clock) -> Camera:
    c = cfg.camera
    if c.backend == "v4l2":
        from edge.hardware.camera_v4l2 import V4L2Camera

        device = int(c.device) if c.device.isdigit() else c.device
        return V4L2Camera(device, c.width, c.height, c.fps, fourcc=c.fourcc, buffers=c.buffers,
                          clock=clock, read_timeout_s=c.read_timeout_s)
    if c.backend == "file":
        from edge.hardware.camera_file import FileCamera

        return FileCamera(c.path, c.fps, clock=clock, pace=c.pace, loop=c.loop)
    if c.backend == "picamera2":
        from edge.hardware.camera_picamera2 import Picamera2Camera

        return Picamera2Camera(c.index, c.width, c.height, c.fps, clock=clock)
    if c.backend == "mock":
        from edge.hardware.camera_mock import MockCamera

        return MockCamera(c.frames or None, c.fps, c.width, c.height, clock=clock)
    raise ConfigError(f"[camera] backend = {c.backend!r}: {_SYNTHETIC}")


def make_wheel(cfg: RecordConfig, clock: Clock, pin_factory=None) -> WheelEncoder:
    w = cfg.wheel
    if w.backend == "gpio":
        from edge.hardware.wheel_gpio import GpioWheel

        factory = pin_factory if pin_factory is not None else pin_factory_for(w.pin_factory, clock)
        return GpioWheel(w.pin_a, w.pin_b, pin_factory=factory, clock=clock,
                         glitch_s=w.glitch_us * 1e-6, pull=w.pull)
    if w.backend == "serial":
        from edge.hardware.wheel_serial import SerialWheel

        return SerialWheel(w.port, w.baudrate, clock=clock)
    if w.backend == "evdev":
        from edge.hardware.wheel_evdev import EvdevWheel

        return EvdevWheel(w.device, clock=clock)
    from edge.hardware.wheel_none import NoWheel

    return NoWheel()


def make_imu(cfg: RecordConfig, clock: Clock):
    i = cfg.imu
    if not i.enabled:
        return None
    from edge.hardware.imu import open_imu

    return open_imu(i.model, i.bus, i.address or None, rate_hz=i.rate_hz, clock=clock, mock=i.mock)


def open_devices(cfg: RecordConfig, clock: Clock | None = None, pin_factory=None) -> Devices:
    """Build (not yet open) the devices ``cfg`` names (not the synthetic world's: see the module docstring)."""
    if cfg.camera.backend == "synthetic":
        raise ConfigError(f"[camera] backend = 'synthetic': {_SYNTHETIC}")
    clock = clock if clock is not None else SystemClock()
    camera = make_camera(cfg, clock)
    wheel = make_wheel(cfg, clock, pin_factory)
    imu = make_imu(cfg, clock)
    mpt = cfg.wheel.metres_per_tick or None
    return Devices(clock, camera, wheel, imu, mpt if mpt and math.isfinite(mpt) else None,
                   {"camera_backend": cfg.camera.backend, "wheel_backend": cfg.wheel.backend})
