"""When something is worth saying: the position policy, "unsure", faults, answers.

:class:`SpeechPolicy` sees every estimate (anything with ``frame``,
``t_mono``, ``route``, ``position_m``, ``converged``, ``confidence``,
``uncertainty_m``) and returns the messages it decides on, never more than
one a frame:

- **position** when the first fix is found (with the "found" earcon), when the
  route changes and the new one has held ``route_confirm_s``, and every
  ``every_m`` metres walked: the route is cut in marks ``every_m`` apart, and a
  mark counts as passed only ``hysteresis_m`` beyond it, so an estimate that
  wobbles across a mark is not read out twice; never sooner than
  ``min_gap_s`` after the previous position (a "constant barrage" is what
  wearers complain of, soundscape#103); standing still says nothing
  (the right moment beats frequency, OsmAnd#8749);
- **unsure** ("not sure where you are", with the "lost" earcon) once, after
  ``unsure_after_s`` seconds without a trusted estimate; the next trusted one
  is a fresh fix ("found");
- **answer** on request (:meth:`answer`): the current estimate and its certainty;
- **fault** (:meth:`fault`): the device's own words for what broke, once per onset.
"""

from __future__ import annotations

import math

from edge.speech.config import SpeechConfig
from edge.speech.messages import (
    ANSWER,
    FAULT,
    NO_FIX_WORDS,
    POSITION,
    UNSURE,
    UNSURE_WORDS,
    Message,
    certainty_words,
    fault_words,
    position_words,
)


def trusted(estimate, min_confidence: float) -> bool:
    """Converged filter, or (without a filter) a confident single-frame match."""
    if estimate.converged is not None:
        return bool(estimate.converged)
    return estimate.confidence >= min_confidence


class SpeechPolicy:
    """Decides messages from estimates.  ``names``: route id -> spoken name."""

    def __init__(self, config: SpeechConfig | None = None, names: dict[str, str] | None = None) -> None:
        self.cfg = config or SpeechConfig()
        self.names = dict(names or {})
        self.latest = None                 # the latest estimate
        self._spoken_route: str | None = None
        self._mark: int | None = None      # index of the last mark said on that route
        self._last_position_t: float | None = None
        self._candidate: tuple[str, float] | None = None   # a new route and when it was first seen
        self._last_trusted_t: float | None = None
        self._first_t: float | None = None
        self._lost = False
        self._faults: set[str] = set()

    def spoken_name(self, route: str) -> str:
        return self.names.get(route, route)

    # -- per frame -------------------------------------------------------------
    def observe(self, estimate, now: float | None = None) -> list[Message]:
        """Messages due after ``estimate`` at ``now`` (default: its ``t_mono``)."""
        now = estimate.t_mono if now is None else now
        self.latest = estimate
        if self._first_t is None:
            self._first_t = now
        if not trusted(estimate, self.cfg.min_confidence):
            since = self._last_trusted_t if self._last_trusted_t is not None else self._first_t
            if not self._lost and now - since >= self.cfg.unsure_after_s:
                self._lost = True
                self._spoken_route = None
                self._candidate = None
                return [Message(UNSURE, UNSURE_WORDS, now, earcon="lost", frame=estimate.frame,
                                t_frame=estimate.t_mono)]
            return []
        self._last_trusted_t = now
        if self._spoken_route is None:                   # a fresh fix
            self._lost = False
            return [self._position(estimate, now, earcon="found")]
        if estimate.route != self._spoken_route:
            if self._candidate is None or self._candidate[0] != estimate.route:
                self._candidate = (estimate.route, now)
            if now - self._candidate[1] >= self.cfg.route_confirm_s and self._gap_ok(now):
                return [self._position(estimate, now)]
            return []
        self._candidate = None
        if self._passed_mark(estimate.position_m) and self._gap_ok(now):
            return [self._position(estimate, now)]
        return []

    def _gap_ok(self, now: float) -> bool:
        return self._last_position_t is None or now - self._last_position_t >= self.cfg.min_gap_s

    def _mark_of(self, position_m: float) -> int:
        return int(math.floor(position_m / self.cfg.every_m))

    def _passed_mark(self, position_m: float) -> bool:
        """Whether ``position_m`` is past another mark than the last said, by ``hysteresis_m``."""
        mark = self._mark_of(position_m)
        if self._mark is None or mark == self._mark:
            return False
        if mark > self._mark:
            return position_m >= mark * self.cfg.every_m + self.cfg.hysteresis_m
        return position_m <= (mark + 1) * self.cfg.every_m - self.cfg.hysteresis_m

    def _position(self, estimate, now: float, earcon: str | None = None) -> Message:
        self._spoken_route = estimate.route
        self._mark = self._mark_of(estimate.position_m)
        self._last_position_t = now
        self._candidate = None
        text = position_words(self.spoken_name(estimate.route), estimate.position_m)
        return Message(POSITION, text, now, earcon=earcon, frame=estimate.frame,
                       t_frame=estimate.t_mono,
                       detail={"route": estimate.route, "position_m": estimate.position_m})

    # -- on request ------------------------------------------------------------
    def answer(self, now: float) -> Message:
        """ "Where am I": the latest estimate and how sure it is, at once."""
        est = self.latest
        if est is None:
            return Message(ANSWER, NO_FIX_WORDS, now)
        if not trusted(est, self.cfg.min_confidence) and est.converged is not None:
            text = f"{UNSURE_WORDS}; perhaps {position_words(self.spoken_name(est.route), est.position_m)}"
        else:
            text = (f"{position_words(self.spoken_name(est.route), est.position_m)}, "
                    f"{certainty_words(est.converged, est.uncertainty_m, est.confidence)}")
        return Message(ANSWER, text, now, frame=est.frame, t_frame=est.t_mono,
                       detail={"route": est.route, "position_m": est.position_m})

    def fault(self, code: str, now: float) -> Message | None:
        """The message of fault ``code`` the first time it is raised (``None`` while it lasts)."""
        words = fault_words(code)
        if code in self._faults:
            return None
        self._faults.add(code)
        return Message(FAULT, words, now, earcon="fault", detail={"fault": code})

    def clear_fault(self, code: str) -> bool:
        """Forget fault ``code`` (it may be said again); whether it was active."""
        was = code in self._faults
        self._faults.discard(code)
        return was

    @property
    def faults(self) -> list[str]:
        return sorted(self._faults)
