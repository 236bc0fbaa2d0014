"""The speech, earcon, mute and button settings: TOML tables with documented defaults.

Read by ``edge localize --config FILE`` (tables ``[speech]``, ``[earcons]``,
``[mute]``, ``[button]``, ``[http]``; other tables of the file belong to other parts and
are left alone).  An unknown key is an error naming it and the known ones.
The defaults, and the trackers' reports they answer, are in ``docs/SPEECH.md``.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from edge.config_values import scalar
from edge.errors import ConfigError


@dataclass
class SpeechConfig:
    """When and how positions are said (seconds, metres, words per minute)."""

    every_m: float = 10.0          # say the position again after this many metres walked
    hysteresis_m: float = 2.0      # ... and this far past the mark, so a wobble is not read twice
    min_gap_s: float = 6.0         # least time between two position messages (no barrage)
    route_confirm_s: float = 2.0   # a new route must hold this long before it is said
    unsure_after_s: float = 10.0   # untrusted this long: "not sure where you are" (once)
    stale_s: float = 2.0           # a position not begun within this time is dropped
    camera_stall_s: float = 3.0    # no frame this long: "camera stopped"
    min_confidence: float = 0.5    # without a filter, the query confidence that is trusted
    voice: str = "en"              # espeak-ng -v
    words_per_minute: int = 175    # espeak-ng -s
    executable: str = ""           # espeak-ng (default: found on PATH)


@dataclass
class EarconConfig:
    """Short generated tones before "found", "lost" and fault messages."""

    enabled: bool = True
    volume: float = 0.3            # 0..1 of full scale
    player: str = ""               # a WAV player (default: pw-play, paplay or aplay on PATH)


@dataclass
class MuteConfig:
    """When speaking pauses: another audio stream plays (a call, a podcast)."""

    source: str = "auto"           # auto | pulse | gpio | off
    pin: str = ""                  # gpio: an input that is active while muted (e.g. 23)
    active_low: bool = True        # gpio: muted when the pin is pulled low
    poll_s: float = 1.0            # how often PulseAudio/PipeWire is asked
    pin_factory: str = ""


@dataclass
class ButtonConfig:
    """The push button: a short press asks "where am I", a long one repeats the last message."""

    pin: str = ""                  # e.g. 27 (to ground, pull-up); "" = no button
    long_press_s: float = 1.0
    pin_factory: str = ""


@dataclass
class HttpConfig:
    """The wearer's helper page of ``edge localize`` (``--http`` overrides ``address``)."""

    address: str = ""              # "ADDR:PORT"; "" = off
    token: str = ""                # 16 characters or more; "" = a new random one at each start


@dataclass
class VoiceConfig:
    speech: SpeechConfig = field(default_factory=SpeechConfig)
    earcons: EarconConfig = field(default_factory=EarconConfig)
    mute: MuteConfig = field(default_factory=MuteConfig)
    button: ButtonConfig = field(default_factory=ButtonConfig)
    http: HttpConfig = field(default_factory=HttpConfig)


CHOICES = {("mute", "source"): ("auto", "pulse", "gpio", "off")}

#: (table, key, low, high) of every number.
RANGES = (
    ("speech", "every_m", 1.0, 1000.0),
    ("speech", "hysteresis_m", 0.0, 100.0),
    ("speech", "min_gap_s", 0.0, 600.0),
    ("speech", "route_confirm_s", 0.0, 60.0),
    ("speech", "unsure_after_s", 0.0, 3600.0),
    ("speech", "stale_s", 0.1, 60.0),
    ("speech", "camera_stall_s", 0.5, 600.0),
    ("speech", "min_confidence", 0.0, 1.0),
    ("speech", "words_per_minute", 80, 450),
    ("earcons", "volume", 0.0, 1.0),
    ("mute", "poll_s", 0.05, 60.0),
    ("button", "long_press_s", 0.2, 10.0),
)


def _coerce(where: str, value, default):
    if isinstance(default, str) and where.endswith(" pin") and isinstance(value, int) \
            and not isinstance(value, bool):
        value = str(value)  # BCM numbers may be given bare
    return scalar(where, value, default)


def from_dict(data: dict, source: str = "configuration") -> VoiceConfig:
    """A validated :class:`VoiceConfig` from the file's tables (others are ignored)."""
    cfg = VoiceConfig()
    for table in dataclasses.fields(VoiceConfig):
        values = data.get(table.name, {})
        if not isinstance(values, dict):
            raise ConfigError(f"{source}: [{table.name}] must be a table of keys")
        section = getattr(cfg, table.name)
        known = {f.name for f in dataclasses.fields(section)}
        for key, value in values.items():
            if key not in known:
                raise ConfigError(f"{source}: unknown key {key!r} in [{table.name}]; known keys: "
                                  f"{', '.join(sorted(known))}")
            where = f"[{table.name}] {key}"
            try:
                setattr(section, key, _coerce(where, value, getattr(section, key)))
            except ConfigError as exc:
                raise ConfigError(f"{source}: {exc}") from None
            choices = CHOICES.get((table.name, key))
            if choices and getattr(section, key) not in choices:
                raise ConfigError(f"{source}: {where} = {value!r}: expected one of {', '.join(choices)}")
    for table, key, low, high in RANGES:
        value = getattr(getattr(cfg, table), key)
        if not low <= value <= high:
            raise ConfigError(f"{source}: [{table}] {key} = {value!r}: expected {low:g} to {high:g}")
    if cfg.mute.source == "gpio" and not cfg.mute.pin:
        raise ConfigError(f"{source}: [mute] source = 'gpio' needs pin = <the mute input>, e.g. 23")
    if cfg.mute.pin and cfg.button.pin and cfg.mute.pin == cfg.button.pin:
        raise ConfigError(f"{source}: [mute] pin and [button] pin are both {cfg.button.pin!r}; "
                          "each needs its own input")
    return cfg


def load(path: str | Path | None) -> VoiceConfig:
    """Read ``path`` (TOML; ``None``: the defaults)."""
    if path is None:
        return VoiceConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"configuration file {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"configuration file {path} is a directory; give the TOML file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"configuration file {path} is not UTF-8 text; give the TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"configuration file {path} is not valid TOML: {exc}") from None
    return from_dict(data, str(path))


def as_dict(cfg: VoiceConfig) -> dict:
    return dataclasses.asdict(cfg)
