"""Whether another audio stream is playing, so speech waits (Soundscape-Android#566: a call).

- :class:`PulseMute` asks PulseAudio or PipeWire (its ``pipewire-pulse``)
  with ``pactl list sink-inputs`` every ``poll_s`` seconds: any stream that is
  playing (not corked) and is not one of ours (espeak-ng, the earcon player)
  mutes speech;
- :class:`GpioMute` reads an input pin (e.g. the headset's call switch or a
  phone dock's line), active while muted;
- :class:`NoMute` never mutes.

:func:`open_mute` picks one from the ``[mute]`` table.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Callable

from edge.errors import HardwareError

#: Programs whose streams are speech's own.
OWN_PROGRAMS = frozenset({"espeak-ng", "espeak", "pw-play", "paplay", "aplay", "pw-cat"})


class NoMute:
    source = "off"

    def muted(self) -> bool:
        return False

    def close(self) -> None:
        pass


def other_streams(pactl_output: str, own_programs=OWN_PROGRAMS) -> list[dict]:
    """The playing sink inputs of ``pactl list sink-inputs`` that are not speech's own.

    Each is ``{"index", "binary", "name", "corked"}``; corked (paused) streams are left out.
    """
    streams, cur = [], None
    for raw in pactl_output.splitlines():
        line = raw.strip()
        if line.startswith("Sink Input #"):
            cur = {"index": line.split("#", 1)[1], "binary": "", "name": "", "corked": False}
            streams.append(cur)
        elif cur is None:
            continue
        elif line.startswith("Corked:"):
            cur["corked"] = line.split(":", 1)[1].strip() == "yes"
        elif line.startswith("application.process.binary ="):
            cur["binary"] = line.split("=", 1)[1].strip().strip('"')
        elif line.startswith("application.name ="):
            cur["name"] = line.split("=", 1)[1].strip().strip('"')
    return [s for s in streams if not s["corked"] and s["binary"] not in own_programs]


class PulseMute:
    """Muted while PulseAudio/PipeWire plays another stream; asked at most every ``poll_s`` s.

    After :meth:`start` a thread asks ``pactl`` and :meth:`muted` only reads
    its latest answer, so the localization loop never waits for ``pactl``;
    without it, :meth:`muted` asks when the last answer is ``poll_s`` old.
    """

    source = "pulse"

    def __init__(self, pactl: str, poll_s: float = 1.0, clock: Callable[[], float] = time.monotonic,
                 run: Callable | None = None) -> None:
        self.pactl = pactl
        self.poll_s = poll_s
        self.clock = clock
        self.run = run or (lambda cmd: subprocess.run(cmd, capture_output=True, text=True, timeout=2))
        self._next = None
        self._muted = False
        self.streams: list[dict] = []
        self._stop = None

    def refresh(self) -> bool:
        """Ask ``pactl`` now; whether another stream plays."""
        try:
            done = self.run([self.pactl, "list", "sink-inputs"])
            self.streams = other_streams(done.stdout) if done.returncode == 0 else []
        except (OSError, subprocess.TimeoutExpired):
            self.streams = []
        self._muted = bool(self.streams)
        return self._muted

    def start(self) -> PulseMute:
        import threading

        self._stop = threading.Event()
        self.refresh()

        def loop():
            while not self._stop.wait(self.poll_s):
                self.refresh()

        threading.Thread(target=loop, name="edge-mute", daemon=True).start()
        return self

    def muted(self) -> bool:
        if self._stop is not None:
            return self._muted
        now = self.clock()
        if self._next is None or now >= self._next:
            self._next = now + self.poll_s
            self.refresh()
        return self._muted

    def close(self) -> None:
        if self._stop is not None:
            self._stop.set()


class GpioMute:
    """Muted while an input pin is active (pulled low with ``active_low``)."""

    source = "gpio"

    def __init__(self, pin: str, active_low: bool = True, pin_factory=None) -> None:
        try:
            from gpiozero import DigitalInputDevice

            self.device = DigitalInputDevice(pin, pull_up=active_low, pin_factory=pin_factory)
        except Exception as exc:  # gpiozero's PinInvalidPin, GPIOPinInUse, BadPinFactory, ...
            raise HardwareError(f"the mute input, [mute] pin = {pin!r}, could not be set up: {exc}; "
                                "check the pin number, the wiring and group gpio") from exc

    def muted(self) -> bool:
        return bool(self.device.is_active)

    def close(self) -> None:
        self.device.close()


def pulse_available(pactl: str | None) -> bool:
    """Whether ``pactl info`` reaches a PulseAudio or PipeWire server."""
    if not pactl:
        return False
    try:
        return subprocess.run([pactl, "info"], capture_output=True, timeout=2).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def open_mute(cfg, pin_factory=None):
    """The mute source the ``[mute]`` table (:class:`edge.speech.config.MuteConfig`) asks for.

    ``auto``: PulseAudio/PipeWire when a server answers, else the GPIO input
    when ``pin`` is set, else none.
    """
    pactl = shutil.which("pactl")
    if cfg.source == "off":
        return NoMute()
    if cfg.source == "pulse":
        if not pulse_available(pactl):
            raise HardwareError("[mute] source = 'pulse' but no PulseAudio/PipeWire server answers "
                                "'pactl info'; start one, or set source = 'gpio' or 'off'")
        return PulseMute(pactl, cfg.poll_s).start()
    if cfg.source == "gpio" or (cfg.source == "auto" and cfg.pin and not pulse_available(pactl)):
        return GpioMute(cfg.pin, cfg.active_low, pin_factory)
    if cfg.source == "auto" and pulse_available(pactl):
        return PulseMute(pactl, cfg.poll_s).start()
    return NoMute()
