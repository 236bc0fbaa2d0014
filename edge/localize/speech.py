"""Spoken announcements ("corridor 3, 21 metres") through espeak-ng, rate-limited.

For a visually impaired wearer the estimate is spoken, but not every frame:
:class:`Announcer` speaks when the estimate is trustworthy (the filter has
converged, or without a filter the query's confidence is high enough), at
most once per ``min_interval_s`` seconds, and only when something changed
(another route, or moved at least ``min_move_m`` metres since the last
announcement).  espeak-ng runs as a separate process so speaking never
blocks localization; while it still speaks, new announcements are skipped.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable

from edge.errors import ConfigError, HardwareError


def phrase(route_name: str, position_m: float) -> str:
    """The words for a position: ``phrase("corridor 3", 21.4) == "corridor 3, 21 metres"``."""
    metres = int(round(max(position_m, 0.0)))
    return f"{route_name}, {metres} {'metre' if metres == 1 else 'metres'}"


def espeak_command(text: str, voice: str = "en", words_per_minute: int = 160,
                   wav: str | None = None, executable: str = "espeak-ng") -> list[str]:
    """The espeak-ng command line that says ``text`` (or writes it to ``wav``)."""
    cmd = [executable, "-v", voice, "-s", str(int(words_per_minute))]
    if wav is not None:
        cmd += ["-w", str(wav)]
    return [*cmd, "--", text]


def find_espeak() -> str | None:
    """Path of espeak-ng (or espeak) where installed, else ``None``."""
    return shutil.which("espeak-ng") or shutil.which("espeak")


class Announcer:
    """Decide when to speak an estimate, and speak it.

    Parameters
    ----------
    spoken_names : route id -> what to say (``{"C3": "corridor 3"}``); others are said as is.
    min_interval_s : least seconds between two announcements.
    min_move_m : least movement along the same route before announcing again.
    min_confidence : without a filter, the query confidence needed to speak.
    voice, words_per_minute : espeak-ng's ``-v`` and ``-s``.
    executable : the espeak-ng program (default: found on ``PATH``).
    clock : seconds, monotonic; default ``None`` times announcements by the
        estimates' own ``t_mono`` (the camera's clock, so a file played fast
        is announced at the pace of its recording).
    spawn : starts the command and returns an object with ``poll()`` (default ``subprocess.Popen``).
    """

    def __init__(self, spoken_names: dict[str, str] | None = None, min_interval_s: float = 8.0,
                 min_move_m: float = 3.0, min_confidence: float = 0.5, voice: str = "en",
                 words_per_minute: int = 160, executable: str | None = None,
                 clock: Callable[[], float] | None = None,
                 spawn: Callable | None = None) -> None:
        if min_interval_s < 0 or min_move_m < 0:
            raise ConfigError(f"announcement limits must be >= 0 (interval {min_interval_s} s, "
                              f"move {min_move_m} m)")
        self.executable = executable or find_espeak()
        if self.executable is None:
            raise HardwareError("espeak-ng is not installed; install it (apt install espeak-ng) "
                                "or run without --speak")
        self.names = dict(spoken_names or {})
        self.min_interval_s = float(min_interval_s)
        self.min_move_m = float(min_move_m)
        self.min_confidence = float(min_confidence)
        self.voice = voice
        self.wpm = words_per_minute
        self.clock = clock
        self.spawn = spawn or (lambda cmd: subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        self._last: tuple[float, str, float] | None = None  # time, route, metres
        self._proc = None
        self.spoken: list[str] = []

    def text_for(self, route: str, position_m: float) -> str:
        return phrase(self.names.get(route, route), position_m)

    def should_announce(self, route: str, position_m: float, trusted: bool,
                        now: float | None = None) -> bool:
        """Rate limit and change test at time ``now`` (default: the clock), without speaking."""
        if not trusted:
            return False
        now = self.clock() if now is None else now
        if self._last is None:
            return True
        t, r, x = self._last
        if now - t < self.min_interval_s:
            return False
        return r != route or abs(position_m - x) >= self.min_move_m

    def offer(self, estimate) -> str | None:
        """Speak ``estimate`` (an :class:`~edge.localize.pipeline.Estimate`) if due; return the text."""
        trusted = (estimate.converged if estimate.converged is not None
                   else estimate.confidence >= self.min_confidence)
        now = self.clock() if self.clock is not None else estimate.t_mono
        if not self.should_announce(estimate.route, estimate.position_m, trusted, now):
            return None
        if self._proc is not None and self._proc.poll() is None:
            return None  # still speaking the previous one
        text = self.text_for(estimate.route, estimate.position_m)
        self._proc = self.spawn(espeak_command(text, self.voice, self.wpm,
                                               executable=self.executable))
        self._last = (now, estimate.route, estimate.position_m)
        self.spoken.append(text)
        return text

    def close(self) -> None:
        """Wait briefly for the last announcement to finish."""
        if self._proc is not None and hasattr(self._proc, "wait"):
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
