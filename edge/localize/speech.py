"""What ``edge localize`` says, and the helper's page beside it.

:class:`LiveVoice` (made by :func:`open_voice`) is the live loop's
announcer: it hands every estimate to the speech policy of
:mod:`edge.speech` (``docs/SPEECH.md``) and to the wearer's helper page
(:mod:`edge.serve`), answers "where am I" for the socket and the page, and
says a failure (a damaged index, a camera that stops) as the fault it is.

:class:`Announcer` is the plain rate limit it replaced (speak a trusted
estimate at most every ``min_interval_s`` seconds, after a move of
``min_move_m`` or another route), kept for programs that want no more.
The words and the espeak-ng command line are :mod:`edge.speech`'s.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable

from edge.errors import ConfigError, HardwareError
from edge.speech.audio import espeak_command, find_espeak
from edge.speech.messages import position_words as phrase

__all__ = ["Announcer", "LiveVoice", "espeak_command", "find_espeak", "open_voice", "phrase"]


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


class LiveVoice:
    """What ``edge localize --speak`` and ``--http`` add to the live loop (its ``announcer``).

    ``service`` an :class:`edge.speech.service.SpeechService` (``None``: silent);
    ``panel`` an :class:`edge.serve.panels.WearerPanel` (``None``: no page).
    It takes every estimate, answers the socket's and the page's "where am I",
    and turns a failure at start or a camera that stops into a spoken fault
    (never into "not sure where you are").
    """

    #: Which failure is which fault (checked in order).
    FAULTS = (("IndexStoreError", "index_damaged"), ("ModelError", "model_damaged"),
              ("HardwareError", "camera_stopped"))

    def __init__(self, service=None, panel=None, server=None) -> None:
        self.service, self.panel, self.server = service, panel, server
        if service is not None and panel is not None:
            service.listeners.append(panel.said)

    def attach(self, index_path, localizer, source):
        """Route names (the index's) and lengths (its rows' furthest position, metres);
        returns ``source`` watched for a camera that fails."""
        import numpy as np

        from edge.index.store import open_index

        with open_index(index_path) as ix:
            names = {r["route"]: r["spoken_name"] for r in ix.routes()}
        db = localizer.matcher.db
        routes, positions = np.asarray(db.routes), np.asarray(db.positions, dtype=float)
        lengths = {str(r): float(positions[routes == r].max()) for r in np.unique(routes)}
        if self.service is not None:
            self.service.policy.names.update(names)
        if self.panel is not None:
            self.panel.names.update(names)
            self.panel.lengths.update(lengths)
        return self._watch(source)

    def _watch(self, source):
        frames = 0
        try:
            for item in source:
                frames += 1
                yield item
        except Exception as exc:
            self.failed(exc, first_frame=frames == 0)
            raise

    def offer(self, estimate) -> str | None:
        said = self.service.offer(estimate) if self.service is not None else None
        if self.panel is not None:
            self.panel.estimate(estimate, self.service.policy.faults if self.service else None)
        return said

    def answer(self, ask: str = "where") -> dict:
        """The socket's ``{"ask": ...}`` and the page's button: said aloud, and returned."""
        if self.service is None:
            return {"text": None}
        message = self.service.repeat() if ask == "repeat" else self.service.ask(ask)
        if message is None:
            return {"text": None}
        return {"text": message.text, "route": message.detail.get("route"),
                "position_m": message.detail.get("position_m")}

    def failed(self, exc: BaseException, first_frame: bool = False) -> str | None:
        """Say the fault ``exc`` is (an index, a model, the camera: ``"no camera"`` when it
        failed before its ``first_frame``); returns its code."""
        names = {cls.__name__ for cls in type(exc).__mro__}
        code = next((c for name, c in self.FAULTS if name in names), None)
        if code == "camera_stopped" and first_frame:
            code = "camera_missing"
        if code is None:
            return None
        if self.service is not None:
            self.service.fault(code)
        if self.panel is not None:
            self.panel.faults([code])
        return code

    def close(self) -> None:
        if self.service is not None:
            button = getattr(self.service, "button", None)
            if button is not None:
                button.close()
            self.service.close()
        if self.server is not None:
            self.server.close()


def open_voice(config_path=None, speak: bool = False, http: str | None = None, voice: str | None = None,
               min_gap_s: float | None = None, log=None) -> LiveVoice:
    """Speech and the helper's page as ``edge localize`` asks: ``config_path`` the TOML of
    ``[speech]`` ... ``[http]`` (``docs/SPEECH.md``), the options overriding it."""
    from edge.speech import config as speech_config

    cfg = speech_config.load(config_path)
    if voice is not None:
        cfg.speech.voice = voice
    if min_gap_s is not None:
        cfg.speech.min_gap_s = float(min_gap_s)
    address = http or cfg.http.address
    service = panel = server = None
    if speak:
        from edge.speech.build import open_speech

        service = open_speech(cfg)
    try:
        if address:
            from edge.serve.panels import WearerPanel
            from edge.serve.run import announce
            from edge.serve.server import PanelServer, parse_address
            from edge.serve.state import LiveState

            host, port = parse_address(address)
            state = LiveState("localize")
            panel = WearerPanel(state)
            live = LiveVoice(service, panel)
            server = PanelServer(state, host, port, cfg.http.token or None,
                                 ask=lambda what: {"answer": what, **live.answer(what)}).start()
            live.server = server
            announce("localize", server, log)
            return live
    except BaseException:
        if service is not None:
            service.close(0)
        raise
    return LiveVoice(service, panel, server)
