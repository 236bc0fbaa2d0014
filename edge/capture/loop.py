"""The one recording loop: camera frames and wheel edges into a pass.

``edge record`` (real hardware) and the synthetic world (a synthetic camera
and a simulated wheel) both record through :func:`record`, so ground truth
is derived the same way for real and synthetic data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from edge.hardware.base import Camera, WheelEncoder
from edge.hardware.clock import Clock


@dataclass
class RecordingStatus:
    """What the loop knows after each frame (for status lines and warnings)."""

    frames: int = 0
    dropped: int = 0
    ticks: int = 0
    first_t_mono: float | None = None
    last_t_mono: float | None = None
    last_edge_t_mono: float | None = None

    @property
    def elapsed(self) -> float:
        """Seconds between the first and the latest frame."""
        if self.first_t_mono is None or self.last_t_mono is None:
            return 0.0
        return self.last_t_mono - self.first_t_mono


def record(
    camera: Camera,
    wheel: WheelEncoder,
    writer,
    clock: Clock,
    should_stop: Callable[[], bool] = lambda: False,
    on_status: Callable[[RecordingStatus], None] | None = None,
) -> RecordingStatus:
    """Record until the camera ends its stream or ``should_stop()`` is true.

    Parameters
    ----------
    camera : an opened :class:`~edge.hardware.base.Camera`.
    wheel : a started :class:`~edge.hardware.base.WheelEncoder`.
    writer : an open :class:`edge.passes.PassWriter`; the caller finalises it.
    clock : the clock the wheel's and camera's timestamps are on.
    should_stop : polled once per frame.
    on_status : called after every frame with the running :class:`RecordingStatus`.

    Returns the final status.  Wheel edges are drained after the last frame so
    every frame's position can be interpolated.
    """
    status = RecordingStatus()
    while not should_stop():
        frame = camera.read()
        for edge in wheel.poll():
            writer.add_wheel(edge.t_mono, edge.ticks)
            status.ticks = edge.ticks
            status.last_edge_t_mono = edge.t_mono
        if frame is None:
            break
        payload = frame.jpeg if frame.jpeg is not None else frame.image
        writer.add_frame(payload, frame.t_mono, frame.t_wall)
        status.frames += 1
        status.dropped = camera.dropped
        if status.first_t_mono is None:
            status.first_t_mono = frame.t_mono
        status.last_t_mono = frame.t_mono
        if on_status is not None:
            on_status(status)
    for edge in wheel.poll():
        writer.add_wheel(edge.t_mono, edge.ticks)
        status.ticks = edge.ticks
    return status
