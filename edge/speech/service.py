"""Speech for ``edge localize --speak``: policy, queue, speaker and mute together.

:class:`SpeechService` is what the live loop and the button talk to:

- :meth:`~SpeechService.offer` with every estimate (the loop's announcer sink),
- :meth:`~SpeechService.ask` for "where am I" (the button, the socket's ``{"ask": "where"}``),
- :meth:`~SpeechService.repeat` for the last message again (a long press),
- :meth:`~SpeechService.fault` / :meth:`~SpeechService.clear_fault` for a part that broke,
- :meth:`~SpeechService.pump` to start the next message (called by all of the
  above, and every ``tick_s`` by a background thread after :meth:`start`, which
  also says "camera stopped" when frames stop for ``camera_stall_s``).

Every message begun is kept in :attr:`said` (``Said``: start time, kind,
words, frame, the frame's capture time), every one cut or dropped in
:attr:`cut` and ``queue.dropped``: the record tests and latency figures read.
All methods are safe to call from several threads.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from edge.speech.config import VoiceConfig
from edge.speech.messages import ANSWER, POSITION, Message
from edge.speech.mute import NoMute
from edge.speech.policy import SpeechPolicy
from edge.speech.queue import SpeechQueue


@dataclass(frozen=True)
class Said:
    """A message as it began: ``t`` (monotonic s), ``kind``, ``text``, ``frame``, ``t_frame``."""

    t: float
    kind: str
    text: str
    frame: int | None
    t_frame: float | None
    earcon: str | None

    def as_dict(self) -> dict:
        return {"t": round(self.t, 6), "kind": self.kind, "text": self.text, "frame": self.frame,
                "t_frame": None if self.t_frame is None else round(self.t_frame, 6),
                "earcon": self.earcon}


class SpeechService:
    """Decide, queue and say messages.

    Parameters
    ----------
    config : the ``[speech]``... tables (:class:`~edge.speech.config.VoiceConfig`).
    speaker : a :class:`~edge.speech.audio.Speaker` (or anything with ``start``, ``busy``, ``stop``, ``close``).
    names : route id -> spoken name.
    mute : anything with ``muted() -> bool`` (default: never muted).
    clock : monotonic seconds (default ``time.monotonic``; a ManualClock's in tests).
    camera_stall_s : no frame for this long says "camera stopped" (background thread only).
    """

    def __init__(self, config: VoiceConfig | None, speaker, names: dict[str, str] | None = None,
                 mute=None, clock: Callable[[], float] = time.monotonic,
                 camera_stall_s: float = 3.0) -> None:
        self.cfg = config or VoiceConfig()
        self.policy = SpeechPolicy(self.cfg.speech, names)
        self.queue = SpeechQueue(self.cfg.speech.stale_s)
        self.speaker = speaker
        self.mute = mute or NoMute()
        self.clock = clock
        self.camera_stall_s = camera_stall_s
        self.said: list[Said] = []
        self.cut: list[tuple[float, Message, str]] = []
        self.listeners: list[Callable[[Said], None]] = []
        self.last_frame_t: float | None = None
        self.paused = False
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- inputs ----------------------------------------------------------------
    def offer(self, estimate) -> str | None:
        """Fold in one estimate; returns the words begun now, if any (the loop logs them)."""
        with self._lock:
            now = self.clock()
            self.last_frame_t = now
            if self.policy.clear_fault("camera_stopped"):
                self._push(self.policy.fault("camera_restarted", now), now)
                self.policy.clear_fault("camera_restarted")
            for message in self.policy.observe(estimate, now):
                self.queue.push(message)
            started = self.pump(now)
            return started.text if started is not None else None

    def ask(self, what: str = "where") -> Message:
        """Answer "where am I" at once (pre-empting a position being said); returns the answer."""
        with self._lock:
            now = self.clock()
            message = self.policy.answer(now)
            self._push(message, now)
            self.pump(now)
            return message

    def repeat(self) -> Message | None:
        """Say the last message again (as an answer, so it pre-empts); ``None`` if nothing was said."""
        with self._lock:
            if not self.said:
                return None
            now = self.clock()
            last = self.said[-1]
            message = Message(ANSWER, last.text, now, frame=last.frame, t_frame=last.t_frame)
            self._push(message, now)
            self.pump(now)
            return message

    def fault(self, code: str) -> Message | None:
        """Say fault ``code`` (``"camera_stopped"``, ``"index_damaged"``, ...) once per onset."""
        with self._lock:
            now = self.clock()
            message = self.policy.fault(code, now)
            if message is not None:
                self._push(message, now)
            return message

    def clear_fault(self, code: str) -> bool:
        with self._lock:
            return self.policy.clear_fault(code)

    # -- saying ----------------------------------------------------------------
    def _push(self, message: Message, now: float) -> None:
        self.queue.push(message)
        self.pump(now)

    def pump(self, now: float | None = None) -> Said | None:
        """Start the next message if it is time (pre-empting, pausing while muted); returns it."""
        with self._lock:
            now = self.clock() if now is None else now
            playing = self.speaker.playing if self.speaker.busy() else None
            if self.mute.muted():
                if playing is not None:
                    self.speaker.stop()
                    self.cut.append((now, playing, "muted"))
                    if playing.kind != POSITION:  # a position would be stale after the pause
                        self.queue.requeue(playing)
                self.paused = True
                return None
            self.paused = False
            if playing is not None:
                if not self.queue.preempted_by_waiting(playing):
                    return None
                self.speaker.stop()
                self.cut.append((now, playing, "pre-empted"))
            message = self.queue.pop(now)
            if message is None:
                return None
            self.speaker.start(message)
            said = Said(now, message.kind, message.text, message.frame, message.t_frame, message.earcon)
            self.said.append(said)
            for listener in self.listeners:
                listener(said)
            return said

    @property
    def last_said(self) -> Said | None:
        return self.said[-1] if self.said else None

    # -- background --------------------------------------------------------------
    def start(self, tick_s: float = 0.1) -> SpeechService:
        """Pump every ``tick_s`` seconds in a thread, and watch for a stalled camera."""
        def loop() -> None:
            while not self._stop.wait(tick_s):
                with self._lock:
                    now = self.clock()
                    if self.last_frame_t is not None and now - self.last_frame_t >= self.camera_stall_s:
                        message = self.policy.fault("camera_stopped", now)
                        if message is not None:
                            self.queue.push(message)
                    self.pump(now)

        self._thread = threading.Thread(target=loop, name="edge-speech", daemon=True)
        self._thread.start()
        return self

    def close(self, wait_s: float = 5.0) -> None:
        """Stop the thread; let what is waiting be said (up to ``wait_s`` seconds); release audio."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and (len(self.queue) or self.speaker.busy()):
            self.pump()
            time.sleep(0.02)
        self.speaker.close(0)
        self.mute.close()
