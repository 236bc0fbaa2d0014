"""No wheel: frames are recorded without ground truth (``[wheel] backend = "none"``)."""

from __future__ import annotations

from edge.hardware.base import WheelEdge, WheelEncoder


class NoWheel(WheelEncoder):
    """A wheel that never moves."""

    def start(self) -> None:
        pass

    def poll(self) -> list[WheelEdge]:
        return []

    def stop(self) -> None:
        pass
