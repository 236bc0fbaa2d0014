"""Spoken messages: their kinds, priorities and words.

Four kinds, most urgent first:

========  ========  =====================================================
kind      priority  example
========  ========  =====================================================
fault     3         "camera stopped" (a part of the device failed)
answer    2         "corridor 3, 21 metres, within 2 metres" (asked for)
unsure    1         "not sure where you are" (the filter lost its fix)
position  0         "corridor 3, 21 metres" (walking on)
========  ========  =====================================================

A fault's words never speak of the position: a broken camera is not
"trouble finding your location" (soundscape#35, Soundscape-Android#651).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from edge.errors import ConfigError

FAULT, ANSWER, UNSURE, POSITION = "fault", "answer", "unsure", "position"

#: Higher is more urgent; a message pre-empts one of lower priority.
PRIORITY = {FAULT: 3, ANSWER: 2, UNSURE: 1, POSITION: 0}

#: What each fault says: short, distinct, about the device and never about the position.
FAULT_WORDS = {
    "camera_stopped": "camera stopped",
    "camera_missing": "no camera",
    "camera_restarted": "camera working again",
    "index_damaged": "index damaged",
    "model_damaged": "model damaged",
    "disk_full": "storage full",
    "localizer_stopped": "localizer stopped",
}

UNSURE_WORDS = "not sure where you are"
NO_FIX_WORDS = "no position yet"


@dataclass(frozen=True)
class Message:
    """One thing to say.

    ``kind`` one of :data:`PRIORITY`; ``text`` the words; ``t`` when it was
    decided (monotonic seconds); ``earcon`` a tone played first (``"found"``,
    ``"lost"``, ``"fault"`` or ``None``); ``frame`` the estimate's frame
    number (``None`` when not about a frame); ``t_frame`` that frame's capture
    time (monotonic seconds), for latency.
    """

    kind: str
    text: str
    t: float
    earcon: str | None = None
    frame: int | None = None
    t_frame: float | None = None
    detail: dict = field(default_factory=dict, compare=False)

    @property
    def priority(self) -> int:
        return PRIORITY[self.kind]


def metres_words(position_m: float) -> str:
    """``"21 metres"`` (rounded to the metre, never negative; ``"1 metre"``)."""
    metres = int(round(max(position_m, 0.0)))
    return f"{metres} {'metre' if metres == 1 else 'metres'}"


def position_words(route_name: str, position_m: float) -> str:
    """``position_words("corridor 3", 21.4) == "corridor 3, 21 metres"``."""
    return f"{route_name}, {metres_words(position_m)}"


def certainty_words(converged: bool | None, uncertainty_m: float | None, confidence: float) -> str:
    """How sure an answer is: ``"within 2 metres"``, ``"probably"`` or ``"not certain"``."""
    if converged and uncertainty_m is not None:
        return f"within {metres_words(max(uncertainty_m, 1.0))}"
    if converged is None and confidence >= 0.5:
        return "probably"
    return "not certain"


def fault_words(code: str) -> str:
    """The words of fault ``code`` (:data:`FAULT_WORDS`), or ConfigError naming the known ones."""
    try:
        return FAULT_WORDS[code]
    except KeyError:
        raise ConfigError(f"unknown fault {code!r}; known faults: {', '.join(FAULT_WORDS)}") from None
