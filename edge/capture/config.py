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
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from edge.config_values import scalar
from edge.errors import ConfigError
from edge.routes import NAME_MAX, check_name, route_name, route_number

MODES = ("warn", "refuse", "off")
PIN_KEYS = ("pin_a", "pin_b", "button_pin", "led_pin")

#: The highest BCM GPIO number of a Raspberry Pi's SoC (GPIO0..GPIO53).
MAX_BCM = 53
#: gpiozero pin names: a BCM number (``17``, ``GPIO17``, ``BCM17``), a header pin
#: (``BOARD11``, ``J8:11``, ``P1:11``) or a wiringPi number (``WPI0``).
_PIN = re.compile(r"^(?:(?P<prefix>GPIO|BCM|BOARD|WPI)?(?P<number>\d+)|(?P<header>[A-Z][A-Z0-9]*):(?P<hpin>\d+))$",
                  re.IGNORECASE)

def canonical_pin(value: str) -> str:
    """A comparable form of a pin name: ``17``, ``"BCM17"`` and ``"GPIO17"`` are all ``"GPIO17"``."""
    m = _PIN.fullmatch(str(value).strip())
    if not m:
        return str(value).strip().upper()
    if m.group("number") is not None and (m.group("prefix") or "GPIO").upper() in ("GPIO", "BCM"):
        return f"GPIO{int(m.group('number'))}"
    if m.group("number") is not None:
        return f"{m.group('prefix').upper()}{int(m.group('number'))}"
    return f"{m.group('header').upper()}:{int(m.group('hpin'))}"


def check_pin(where: str, value) -> str:
    """A pin setting as gpiozero takes it (``"GPIO17"``), or ConfigError naming ``where``."""
    if isinstance(value, int) and not isinstance(value, bool):
        if not 0 <= value <= MAX_BCM:
            raise ConfigError(f"{where} = {value!r}: a BCM GPIO number is 0 to {MAX_BCM} "
                              "(GPIO17 is 17)")
        return f"GPIO{value}"
    if not isinstance(value, str):
        raise ConfigError(f"{where} = {value!r}: expected a pin, a BCM number such as 17 or a "
                          "gpiozero name such as \"GPIO17\"")
    if value == "":
        return value
    m = _PIN.fullmatch(value.strip())
    if not m:
        raise ConfigError(f"{where} = {value!r}: not a pin name; give a BCM number such as 17 or "
                          "a gpiozero name such as \"GPIO17\", \"BOARD11\" or \"J8:11\"")
    if m.group("number") is not None and (m.group("prefix") or "GPIO").upper() in ("GPIO", "BCM"):
        if int(m.group("number")) > MAX_BCM:
            raise ConfigError(f"{where} = {value!r}: a BCM GPIO number is 0 to {MAX_BCM}")
    if m.group("number") is not None and (m.group("prefix") or "").upper() == "BOARD":
        if not 1 <= int(m.group("number")) <= 40:
            raise ConfigError(f"{where} = {value!r}: a header pin is 1 to 40")
    return value.strip()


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
class HttpConfig:
    address: str = ""  # the live page, "ADDR:PORT" (empty: off; --http overrides)
    token: str = ""  # the page's token, 16 characters or more (empty: a new random one each start)


@dataclass
class SyntheticConfig:
    corridor: int = 0  # the synthetic world's corridor, from 1; 0: the route's (C<n>), else 1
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
    http: HttpConfig = field(default_factory=HttpConfig)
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
    if isinstance(default, str):
        if key in PIN_KEYS:
            return check_pin(where, value)  # BCM numbers may be given bare
        value = scalar(where, value, default)
        choices = CHOICES.get((section, key))
        if choices and value not in choices:
            raise ConfigError(f"{where} = {value!r}: expected one of {', '.join(choices)}")
        return value
    return scalar(where, value, default)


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
    for section, key, low, high in _RANGES:
        value = getattr(getattr(cfg, section), key)
        if not low <= value <= high:
            shown = f"{value:g}" if isinstance(value, float) else repr(value)
            raise ConfigError(f"{source}: [{section}] {key} = {shown}: expected {_span(low, high)}")
    check_name(f"{source}: [output] route", cfg.output.route,
               "set [output] route or --route to the corridor's name")
    example = cfg.output.name.format(route=cfg.output.route, time="20260101T120000", n=1)
    check_name(f"{source}: [output] name (with route {cfg.output.route!r})", example,
               "the name may hold {route}, {time} and {n} and safe characters around them",
               max_length=2 * NAME_MAX)
    if cfg.camera.backend == "synthetic":
        synthetic_corridor(cfg, source)
    _check_pins(cfg, source)


def synthetic_corridor(cfg: RecordConfig, source: str = "configuration") -> int:
    """The synthetic world's corridor (from 1) that ``[camera] backend = "synthetic"`` walks.

    ``[synthetic] corridor``, or, when it is 0 (the default), the number of
    a corridor route ``[output] route = "C<n>"`` (else corridor 1): so
    ``edge record --camera synthetic --route C2`` walks the world's ``C2``.
    A corridor that contradicts a ``C<n>`` route is a ConfigError.
    """
    named = route_number(cfg.output.route)
    corridor = cfg.synthetic.corridor
    if corridor and named is not None and named != corridor:
        raise ConfigError(f"{source}: [synthetic] corridor = {corridor} but [output] route = "
                          f"{cfg.output.route!r} is the world's {route_name(named)}; set corridor = "
                          f"{named} or 0 (the route's), or name the route {route_name(corridor)}")
    return corridor or named or 1


def _span(low, high) -> str:
    if high == math.inf:
        return f">= {low:g}" if isinstance(low, float) else f"an integer >= {low}"
    return f"{low:g} to {high:g}" if isinstance(low, float) else f"an integer from {low} to {high}"


#: Ranges of the numbers that ``positive`` above does not cover: (section, key, low, high).
_RANGES = (
    ("output", "jpeg_quality", 1, 100),
    ("camera", "width", 1, 16384),
    ("camera", "height", 1, 16384),
    ("camera", "fps", 0.001, 1000.0),
    ("camera", "index", 0, 63),
    ("camera", "buffers", 1, 64),
    ("camera", "frames", 0, math.inf),
    ("camera", "restarts", 0, 1000),
    ("camera", "queue_frames", 1, 100000),
    ("wheel", "glitch_us", 0.0, 1e6),
    ("wheel", "baudrate", 1, 10_000_000),
    ("imu", "bus", 0, 255),
    ("imu", "address", 0, 0x7F),
    ("imu", "rate_hz", 0.001, 10000.0),
    ("checks", "disk_min_mb", 0.0, math.inf),
    ("checks", "fps_floor", 0.0, math.inf),
    ("checks", "fps_window_s", 0.001, math.inf),
    ("checks", "wheel_idle_s", 0.001, math.inf),
    ("checks", "stall_s", 0.001, math.inf),
    ("control", "max_seconds", 0.0, math.inf),
    ("synthetic", "corridor", 0, 99),
    ("synthetic", "length_m", 3.0, 500.0),
    ("synthetic", "seed", 0, 2**31 - 1),
    ("synthetic", "width", 16, 4096),
    ("synthetic", "height", 9, 4096),
    ("synthetic", "stride", 1, 1000),
    ("synthetic", "wheel_scale_error", -0.05, 0.05),
)


def _check_pins(cfg: RecordConfig, source: str) -> None:
    """No pin is used twice: the wheel's two channels, the button and the LED are distinct."""
    used: dict[str, str] = {}
    pins = []
    if cfg.wheel.backend == "gpio":
        for key in ("pin_a", "pin_b"):
            if not getattr(cfg.wheel, key):
                raise ConfigError(f"{source}: [wheel] {key} is empty; backend = 'gpio' needs both "
                                  "encoder channels, e.g. pin_a = 17, pin_b = 18")
            pins.append((f"[wheel] {key}", getattr(cfg.wheel, key)))
    pins += [(f"[control] {key}", getattr(cfg.control, key)) for key in ("button_pin", "led_pin")
             if getattr(cfg.control, key)]
    for where, pin in pins:
        canon = canonical_pin(pin)
        if canon in used:
            raise ConfigError(f"{source}: {where} = {pin!r} is the same pin as {used[canon]}; "
                              "each signal needs its own pin (e.g. pin_a = 17, pin_b = 18)")
        used[canon] = f"{where} = {pin!r}"


def load(path: str | os.PathLike | None) -> RecordConfig:
    """Read and validate the TOML file at ``path`` (``None``: all defaults)."""
    if path is None:
        return RecordConfig()
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"configuration file {path} is a directory; give the TOML file "
                          "(e.g. -c /etc/edge/record.toml)")
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"configuration file {path} does not exist") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"configuration file {path} is not a text file (byte {exc.start} is "
                          "not UTF-8); give the TOML configuration, not a binary file") from None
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
