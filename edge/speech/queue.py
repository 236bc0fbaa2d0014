"""The queue of messages waiting to be said.

Rules (hulop/NavCogIOS#7: overlapping or late utterances are missed by fast walkers):

- a newer position or "unsure" replaces every waiting position and "unsure"
  (what was true a few metres ago is stale);
- a position still waiting ``stale_s`` seconds after it was decided is dropped;
- the most urgent message is said first (fault, answer, unsure, position;
  in order of arrival within a kind);
- :meth:`SpeechQueue.preempts` tells whether a message should cut the one
  being said: a fault or an answer cuts a position or an "unsure".
"""

from __future__ import annotations

from edge.speech.messages import POSITION, UNSURE, Message

_REPLACEABLE = (POSITION, UNSURE)


class SpeechQueue:
    """Messages waiting, with the drops counted in :attr:`dropped` (``(message, why)``)."""

    def __init__(self, stale_s: float = 2.0) -> None:
        self.stale_s = stale_s
        self.waiting: list[Message] = []
        self.dropped: list[tuple[Message, str]] = []

    def __len__(self) -> int:
        return len(self.waiting)

    def push(self, message: Message) -> None:
        if message.kind in _REPLACEABLE:
            keep = []
            for m in self.waiting:
                if m.kind in _REPLACEABLE:
                    self.dropped.append((m, "replaced"))
                else:
                    keep.append(m)
            self.waiting = keep
        self.waiting.append(message)

    def pop(self, now: float) -> Message | None:
        """The next message to say at ``now`` (stale positions dropped), or ``None``."""
        fresh = []
        for m in self.waiting:
            if m.kind == POSITION and now - m.t > self.stale_s:
                self.dropped.append((m, "stale"))
            else:
                fresh.append(m)
        self.waiting = fresh
        if not fresh:
            return None
        best = max(range(len(fresh)), key=lambda i: (fresh[i].priority, -i))
        return self.waiting.pop(best)

    def requeue(self, message: Message) -> None:
        """Put back a message that was cut (by a pause) at the head of its kind."""
        self.waiting.insert(0, message)

    @staticmethod
    def preempts(new: Message, playing: Message | None) -> bool:
        """Whether ``new`` should interrupt ``playing``: a fault or an answer cuts a position or "unsure"."""
        return playing is not None and playing.kind in _REPLACEABLE and new.priority > playing.priority

    def preempted_by_waiting(self, playing: Message | None) -> bool:
        """Whether a waiting message should interrupt ``playing``."""
        return any(self.preempts(m, playing) for m in self.waiting)
