"""Speech as the configuration asks: espeak-ng, earcons, the mute source, the button."""

from __future__ import annotations

from pathlib import Path

from edge.errors import HardwareError
from edge.speech.audio import Speaker, find_espeak, find_player
from edge.speech.button import AskButton
from edge.speech.config import VoiceConfig
from edge.speech.earcons import write_earcons
from edge.speech.mute import open_mute
from edge.speech.service import SpeechService


def gpio_factory(name: str):
    """A gpiozero pin factory by name (``""``: gpiozero's default; ``"mock"``: mock pins)."""
    from edge.capture.devices import pin_factory_for
    from edge.hardware.clock import SystemClock

    return pin_factory_for(name, SystemClock())


def open_speech(cfg: VoiceConfig, names: dict[str, str] | None = None,
                wav_dir: str | Path | None = None, pin_factory=None) -> SpeechService:
    """A started :class:`SpeechService` with its button (``service.button``) when one is set."""
    espeak = cfg.speech.executable or find_espeak()
    if espeak is None:
        raise HardwareError("espeak-ng is not installed; install it (apt install espeak-ng) "
                            "or run without --speak")
    earcons, player = {}, None
    if cfg.earcons.enabled:
        player = cfg.earcons.player or find_player()
        if player is not None:
            earcons = write_earcons(cfg.earcons.volume)
    speaker = Speaker(espeak, cfg.speech.voice, cfg.speech.words_per_minute, earcons, player,
                      wav_dir=wav_dir)
    mute = open_mute(cfg.mute, pin_factory if pin_factory is not None
                     else gpio_factory(cfg.mute.pin_factory))
    service = SpeechService(cfg, speaker, names, mute, camera_stall_s=cfg.speech.camera_stall_s)
    service.button = None
    if cfg.button.pin:
        factory = pin_factory if pin_factory is not None else gpio_factory(cfg.button.pin_factory)
        service.button = AskButton(cfg.button.pin, service.ask, service.repeat,
                                   cfg.button.long_press_s, factory)
    return service.start()
