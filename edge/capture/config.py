"""Configuration of ``edge record``: a TOML file, validated, with defaults.

Sections and keys are the fields of the dataclasses below; an unknown
section or key is an error that names it and lists the known ones (a typo
is never a silent default).  ``docs/CAPTURE.md`` documents every key; an
example::

    [output]
    dir = "/var/lib/edge/passes"
    route = "C1"

    [camera]
    backend = "v4l2"
    device = "/dev/edge-camera"

    [wheel]
    backend = "gpio"
    pin_a = 17
    pin_b = 18

    [checks]
    ntp = "refuse"
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from edge.errors import ConfigError

MODES = ("warn", "refuse", "off")
PIN_KEYS = ("pin_a", "pin_b", "button_pin", "led_pin")


@dataclass
class OutputConfig:
    dir: str = ""  # default: $STATE_DIRECTORY/passes, else /var/lib/edge/passes
    site: str = "site"
    route: str = "R1"
    device_profile: str = "handheld"
    name: str = "{route}_{time}"  # {route}, {time} (UTC, 20260101T120000), {n} (pass number)
    jpeg_quality: int = 90
    durable: bool = True


@dataclass
class CameraConfig:
    backend: str = "v4l2"  # v4l2 | file | picamera2 | synthetic | mock
    device: str = "/dev/edge-camera"
    index: int = 0
    width: int = 1280
    height: int = 720
    fps: float = 30.0
    fourcc: str = "MJPG"
    buffers: int = 2
    path: str = ""  # file backend: video file or image folder
    pace: bool = True
    loop: bool = False
    frames: int = 0  # mock backend: frames to deliver (0: endless)
    read_timeout_s: float = 2.0
    restarts: int = 2  # reopen a failed camera this many times per pass
    reader: str = "auto"  # thread | inline | auto (a thread for v4l2 and picamera2)
    queue_frames: int = 60  # frames the reader thread may hold while the writer is busy


@dataclass
class WheelConfig:
    backend: str = "gpio"  # gpio | evdev | serial | none
    pin_a: str = "GPIO17"
    pin_b: str = "GPIO18"
    pull: str = "up"
    glitch_us: float = 200.0
    pin_factory: str = ""  # gpiozero factory: "" (gpiozero's default), "mock", "lgpio", ...
    device: str = "/dev/input/edge-wheel"  # evdev backend
    port: str = "/dev/edge-wheel"  # serial backend
    baudrate: int = 115200
    metres_per_tick: float = 0.0  # 0: read the calibration file
    calibration: str = ""  # default: beside the passes, wheel-calibration.toml


@dataclass
class ImuConfig:
    enabled: bool = False
    model: str = "mpu6050"  # mpu6050 | lsm6ds3
    bus: int = 1
    address: int = 0  # 0: the model's default (0x68, 0x6a)
    rate_hz: float = 100.0
    mock: bool = False  # a simulated sensor on a mock bus


@dataclass
class ClockConfig:
    step_threshold_s: float = 0.1


@dataclass
class ChecksConfig:
    ntp: str = "warn"
    disk: str = "refuse"
    disk_min_mb: float = 500.0
    fps: str = "warn"
    fps_floor: float = 20.0
    fps_window_s: float = 5.0
    wheel_idle: str = "warn"
    wheel_idle_s: float = 120.0
    stall_s: float = 1.0  # a gap between frames longer than this is a camera_stall event


@dataclass
class ControlConfig:
    button_pin: str = ""  # a push button to start/stop passes (empty: start at once, one pass)
    led_pin: str = ""
    pin_factory: str = ""
    status_interval_s: float = 1.0
    max_seconds: float = 0.0  # stop after this long (0: until stopped)


@dataclass
class SyntheticConfig:
    corridor: int = 1
    length_m: float = 20.0
    seed: int = 0
    width: int = 208
    height: int = 117
    stride: int = 10
    profile: str = "handheld"
    wheel_scale_error: float = 0.0  # the simulated wheel's circumference error, within +-0.05


@dataclass
class RecordConfig:
    output: OutputConfig = field(default_factory=OutputConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    wheel: WheelConfig = field(default_factory=WheelConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    checks: ChecksConfig = field(default_factory=ChecksConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)

    def passes_dir(self) -> Path:
        if self.output.dir:
            return Path(self.output.dir)
        state = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
        return Path(state) / "passes" if state else Path("/var/lib/edge/passes")

    def calibration_path(self) -> Path:
        if self.wheel.calibration:
            return Path(self.wheel.calibration)
        return self.passes_dir().parent / "wheel-calibration.toml"


CHOICES = {
    ("camera", "backend"): ("v4l2", "file", "picamera2", "synthetic", "mock"),
    ("camera", "fourcc"): ("MJPG", "YUYV"),
    ("camera", "reader"): ("auto", "thread", "inline"),
    ("wheel", "backend"): ("gpio", "evdev", "serial", "none"),
    ("wheel", "pull"): ("up", "down", "floating"),
    ("imu", "model"): ("mpu6050", "lsm6ds3"),
    ("checks", "ntp"): MODES,
    ("checks", "disk"): MODES,
    ("checks", "fps"): MODES,
    ("checks", "wheel_idle"): MODES,
    ("synthetic", "profile"): ("handheld", "headworn"),
}


def _coerce(section: str, key: str, value, default):
    where = f"[{section}] {key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        return float(value)
    if isinstance(default, str):
        if key in PIN_KEYS and isinstance(value, int) and not isinstance(value, bool):
            return f"GPIO{value}"  # BCM numbers may be given bare
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
        choices = CHOICES.get((section, key))
        if choices and value not in choices:
            raise ConfigError(f"{where} = {value!r}: expected one of {', '.join(choices)}")
        return value
    raise ConfigError(f"{where}: unsupported type")  # pragma: no cover


def from_dict(data: dict, source: str = "configuration") -> RecordConfig:
    """A validated :class:`RecordConfig` from nested dicts (as TOML gives)."""
    cfg = RecordConfig()
    sections = {f.name: f for f in dataclasses.fields(RecordConfig)}
    for name, values in data.items():
        if name not in sections:
            raise ConfigError(
                f"{source}: unknown section [{name}]; known sections: {', '.join(sections)}"
            )
        if not isinstance(values, dict):
            raise ConfigError(f"{source}: [{name}] must be a table of keys")
        section = getattr(cfg, name)
        known = {f.name: f for f in dataclasses.fields(section)}
        for key, value in values.items():
            if key not in known:
                raise ConfigError(
                    f"{source}: unknown key {key!r} in [{name}]; known keys: {', '.join(known)}"
                )
            try:
                setattr(section, key, _coerce(name, key, value, getattr(section, key)))
            except ConfigError as exc:
                raise ConfigError(f"{source}: {exc}") from None
    _check(cfg, source)
    return cfg


def _check(cfg: RecordConfig, source: str) -> None:
    def positive(section, key):
        if not getattr(getattr(cfg, section), key) > 0:
            raise ConfigError(f"{source}: [{section}] {key} = {getattr(getattr(cfg, section), key)!r}: must be > 0")

    for section, key in (("camera", "width"), ("camera", "height"), ("camera", "fps"),
                         ("camera", "buffers"), ("camera", "read_timeout_s"), ("camera", "queue_frames"), ("imu", "rate_hz"),
                         ("clock", "step_threshold_s"), ("control", "status_interval_s")):
        positive(section, key)
    if cfg.wheel.metres_per_tick < 0:
        raise ConfigError(f"{source}: [wheel] metres_per_tick = {cfg.wheel.metres_per_tick}: must be >= 0")
    if not 1 <= cfg.output.jpeg_quality <= 100:
        raise ConfigError(f"{source}: [output] jpeg_quality = {cfg.output.jpeg_quality}: expected 1..100")
    try:
        cfg.output.name.format(route="R", time="T", n=1)
    except (KeyError, IndexError, ValueError) as exc:
        raise ConfigError(f"{source}: [output] name = {cfg.output.name!r}: unknown placeholder {exc}; "
                          "use {route}, {time} and {n}") from None
    if cfg.camera.backend == "file" and not cfg.camera.path:
        raise ConfigError(f"{source}: [camera] backend = 'file' needs path = '<video file or image folder>'")


def load(path: str | os.PathLike | None) -> RecordConfig:
    """Read and validate the TOML file at ``path`` (``None``: all defaults)."""
    if path is None:
        return RecordConfig()
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"configuration file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"configuration file {path} is not valid TOML: {exc}") from None
    return from_dict(data, str(path))


def as_dict(cfg: RecordConfig) -> dict:
    """``cfg`` as nested dicts (TOML-shaped)."""
    return dataclasses.asdict(cfg)


def merge(cfg: RecordConfig, overrides: dict, source: str = "overrides") -> RecordConfig:
    """A new configuration: ``cfg`` with ``overrides`` (nested dicts) applied and validated."""
    data = as_dict(cfg)
    for section, values in overrides.items():
        if section not in data:
            raise ConfigError(f"{source}: unknown section [{section}]; known sections: {', '.join(data)}")
        data[section].update(values)
    return from_dict(data, source)
