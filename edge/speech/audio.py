"""Saying a message: the earcon player and espeak-ng as interruptible processes.

:class:`Speaker` starts a message as a short chain of commands (the
earcon's player, then espeak-ng) and advances it on :meth:`Speaker.busy`,
so nothing here blocks or needs a thread; :meth:`Speaker.stop` cuts the
message being said (a fault pre-empts a position).  With ``wav_dir`` every
utterance is also written as a WAV file (espeak-ng ``-w``) instead of being
played, for measurements and tests.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

from edge.speech.messages import Message


def find_espeak() -> str | None:
    """Path of espeak-ng (or espeak) where installed, else ``None``."""
    return shutil.which("espeak-ng") or shutil.which("espeak")


def find_player() -> str | None:
    """A WAV player on ``PATH``: pw-play (PipeWire), paplay (PulseAudio) or aplay (ALSA)."""
    for name in ("pw-play", "paplay", "aplay"):
        path = shutil.which(name)
        if path:
            return path
    return None


def espeak_command(text: str, voice: str = "en", words_per_minute: int = 175,
                   wav: str | None = None, executable: str = "espeak-ng") -> list[str]:
    """The espeak-ng command line that says ``text`` (or writes it to ``wav``)."""
    cmd = [executable, "-v", voice, "-s", str(int(words_per_minute))]
    if wav is not None:
        cmd += ["-w", str(wav)]
    return [*cmd, "--", text]


def player_command(player: str, wav: str | Path) -> list[str]:
    name = Path(player).name
    return [player, "-q", str(wav)] if name == "aplay" else [player, str(wav)]


def _popen(cmd: list[str]):
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


class Speaker:
    """Plays messages one at a time.

    Parameters
    ----------
    espeak : the espeak-ng program.
    voice, words_per_minute : espeak-ng's ``-v`` and ``-s``.
    earcons : earcon name -> WAV path (``{}``: no earcons).
    player : the WAV player for earcons (``None``: earcons are skipped).
    wav_dir : write each utterance to ``<wav_dir>/<n>.wav`` instead of playing it.
    spawn : ``(cmd) -> process`` with ``poll()``, ``kill()``, ``wait()`` (default ``subprocess.Popen``).
    """

    def __init__(self, espeak: str, voice: str = "en", words_per_minute: int = 175,
                 earcons: dict[str, Path] | None = None, player: str | None = None,
                 wav_dir: str | Path | None = None, spawn: Callable | None = None) -> None:
        self.espeak = espeak
        self.voice = voice
        self.wpm = words_per_minute
        self.earcons = dict(earcons or {})
        self.player = player
        self.wav_dir = Path(wav_dir) if wav_dir is not None else None
        self.spawn = spawn or _popen
        self.wavs: list[Path] = []
        self._steps: list[list[str]] = []
        self._proc = None
        self.playing: Message | None = None

    def commands(self, message: Message) -> list[list[str]]:
        """The chain of commands that says ``message``."""
        steps = []
        if message.earcon and self.player and message.earcon in self.earcons and self.wav_dir is None:
            steps.append(player_command(self.player, self.earcons[message.earcon]))
        wav = None
        if self.wav_dir is not None:
            wav = self.wav_dir / f"{len(self.wavs):04d}.wav"
            self.wavs.append(wav)
        steps.append(espeak_command(message.text, self.voice, self.wpm, wav=None if wav is None
                                    else str(wav), executable=self.espeak))
        return steps

    def start(self, message: Message) -> None:
        """Begin saying ``message`` (whatever was being said is cut)."""
        self.stop()
        self.playing = message
        self._steps = self.commands(message)
        self._next()

    def _next(self) -> None:
        self._proc = self.spawn(self._steps.pop(0)) if self._steps else None

    def busy(self) -> bool:
        """Whether a message is still being said (advances its chain of commands)."""
        while self._proc is not None and self._proc.poll() is not None:
            self._next()
        if self._proc is None:
            self.playing = None
        return self._proc is not None

    def stop(self) -> None:
        """Cut the message being said."""
        self._steps = []
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            try:
                self._proc.wait(timeout=2)
            except subprocess.TimeoutExpired:  # pragma: no cover - kill is not refused
                pass
        self._proc = None
        self.playing = None

    def close(self, wait_s: float = 5.0) -> None:
        """Let the message being said finish (up to ``wait_s`` seconds in all), then stop."""
        import time

        deadline = time.monotonic() + wait_s
        while self._proc is not None and hasattr(self._proc, "wait"):
            try:
                self._proc.wait(timeout=max(0.01, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                break
            self._next()
        self.stop()
