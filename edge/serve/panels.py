"""What ``edge record`` and ``edge localize`` feed the page, and the page's buttons.

:class:`RecordingPanel` is the recorder's side (duck-typed by
:class:`edge.capture.recorder.Recorder`'s ``panel``): its status lines and
frames in, and the page's start/stop through the recorder's own control
channel (the button's ``toggle`` event), marks as ``mark`` events in the pass.

:class:`WearerPanel` is the localizer's side: every estimate and every
message said.
"""

from __future__ import annotations

import threading

from edge.serve.state import LiveState


class RecordingPanel:
    """The surveyor's view of a :class:`~edge.capture.recorder.Recorder`."""

    def __init__(self, state: LiveState) -> None:
        self.state = state
        self.control = None
        self.recording = False
        self._marks: list[str] = []
        self._lock = threading.Lock()
        self.marks = 0
        state.update("surveyor", state="starting", marks=0, passes=0, warnings=[])

    # -- the recorder's side ------------------------------------------------------
    def attach(self, control) -> None:
        """The recorder's :class:`~edge.capture.control.Control` (its ``toggle`` starts and stops)."""
        self.control = control
        self.state.update("surveyor", state="waiting")

    def started(self, pass_name: str) -> None:
        self.recording = True
        self.state.update("surveyor", state="recording", pass_name=pass_name, frames=0, drops=0,
                          elapsed_s=0.0, distance_m=None, speed_mps=None)

    def ended(self, passes: int) -> None:
        self.recording = False
        self.state.update("surveyor", state="waiting", passes=passes)

    def status(self, **fields) -> None:
        """A status line's values (``frames``, ``fps``, ``drops``, ``distance_m``, ...)."""
        self.state.update("surveyor", **fields)

    def frame(self, frame) -> None:
        self.state.set_frame(frame)

    def take_marks(self) -> list[str]:
        """Marks asked for since the last call (the recorder writes them as events)."""
        with self._lock:
            marks, self._marks = self._marks, []
        return marks

    # -- the page's buttons ---------------------------------------------------------
    def _toggle(self, want_recording: bool) -> tuple[bool, str]:
        if self.control is None:
            return False, "the recorder is not ready yet"
        if self.recording == want_recording:
            return False, "already recording" if want_recording else "not recording"
        self.control.toggle.set()
        return True, "starting" if want_recording else "stopping"

    def start(self) -> tuple[bool, str]:
        return self._toggle(True)

    def stop(self) -> tuple[bool, str]:
        ok, detail = self._toggle(False)
        if ok:
            self.state.update("surveyor", state="stopping")
        return ok, detail

    def mark(self) -> tuple[bool, str]:
        if not self.recording:
            return False, "not recording"
        with self._lock:
            self.marks += 1
            self._marks.append(f"mark {self.marks}")
            n = self.marks
        self.state.update("surveyor", marks=n)
        return True, f"mark {n}"

    def controls(self) -> dict:
        return {"start": self.start, "stop": self.stop, "mark": self.mark}


class WearerPanel:
    """The helper's view of ``edge localize``: estimates and what was said.

    ``names`` route id -> spoken name; ``lengths`` route id -> metres (for the strip).
    """

    def __init__(self, state: LiveState, names: dict[str, str] | None = None,
                 lengths: dict[str, float] | None = None) -> None:
        self.state = state
        self.names = dict(names or {})
        self.lengths = dict(lengths or {})
        state.update("wearer", faults=[], last_spoken=None)

    def estimate(self, est, faults: list[str] | None = None) -> None:
        from edge.speech.messages import certainty_words

        fields = {
            "frame": est.frame, "route": est.route, "route_name": self.names.get(est.route, est.route),
            "position_m": round(est.position_m, 2), "route_length_m": self.lengths.get(est.route),
            "uncertainty_m": None if est.uncertainty_m is None else round(est.uncertainty_m, 2),
            "converged": est.converged, "confidence": round(est.confidence, 3),
            "certainty": certainty_words(est.converged, est.uncertainty_m, est.confidence),
        }
        if faults is not None:
            fields["faults"] = list(faults)
        self.state.update("wearer", **fields)

    def said(self, said) -> None:
        """A message begun (:class:`edge.speech.service.Said`)."""
        self.state.update("wearer", last_spoken={"text": said.text, "kind": said.kind, "t": round(said.t, 3)})

    def faults(self, faults: list[str]) -> None:
        self.state.update("wearer", faults=list(faults))
