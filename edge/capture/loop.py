"""The one recording loop: camera frames and wheel edges into a pass.

``edge record`` (real hardware) and the synthetic world (a synthetic camera
and a simulated wheel) both record through :func:`record`, so ground truth
is derived the same way for real and synthetic data.

Per frame the loop also

- watches ``t_wall - t_mono``: a jump (an NTP step, ``date -s``) is logged
  as a ``clock_step`` event (:class:`~edge.hardware.clock.StepDetector`);
  frames stay ordered by the monotonic clock, which never steps;
- drops a frame whose monotonic time is not after the previous one
  (``frame_out_of_order`` event) instead of corrupting the order;
- logs a ``camera_stall`` event when frames stop for more than ``stall_s``;
- drains the optional IMU into the pass.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from edge.hardware.base import Camera, WheelEncoder
from edge.hardware.clock import Clock, StepDetector


@dataclass
class RecordingStatus:
    """What the loop knows after each frame (for status lines and warnings)."""

    frames: int = 0
    dropped: int = 0
    ticks: int = 0
    first_t_mono: float | None = None
    last_t_mono: float | None = None
    last_edge_t_mono: float | None = None
    clock_steps: int = 0
    stalls: int = 0
    out_of_order: int = 0
    imu_samples: int = 0
    events: list = field(default_factory=list)  # (t_mono, kind, detail) logged by the loop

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
    *,
    imu=None,
    step_detector: StepDetector | None = None,
    stall_s: float | None = None,
    status: RecordingStatus | None = None,
    on_frame: Callable[[object], None] | None = None,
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
    imu : optional sensor with ``poll() -> list[ImuSample]`` (see :mod:`edge.hardware.imu`).
    step_detector : wall-clock step detector (default: 0.1 s threshold).
    stall_s : a gap between frames longer than this logs ``camera_stall`` (``None``: not watched).
    status : continue counting into this status (a camera restarted mid-pass).
    on_frame : called with every :class:`~edge.hardware.base.Frame` written (the live page's thumbnail).

    Returns the final status.  Wheel edges are drained after the last frame so
    every frame's position can be interpolated.  Exceptions from the camera
    (:class:`~edge.errors.HardwareError`) propagate after the wheel and IMU
    are drained, so everything already seen is in the writer.
    """
    status = status if status is not None else RecordingStatus()
    steps = step_detector if step_detector is not None else StepDetector()

    def event(t, kind, detail):
        writer.add_event(t, kind, detail)
        status.events.append((t, kind, detail))

    def drain():
        for edge in wheel.poll():
            writer.add_wheel(edge.t_mono, edge.ticks)
            status.ticks = edge.ticks
            status.last_edge_t_mono = edge.t_mono
        if imu is not None:
            for s in imu.poll():
                writer.add_imu(s.t_mono, s.accel, s.gyro)
                status.imu_samples += 1

    try:
        while not should_stop():
            frame = camera.read()
            drain()
            if frame is None:
                break
            last = status.last_t_mono
            if last is not None and not frame.t_mono > last:
                status.out_of_order += 1
                event(frame.t_mono, "frame_out_of_order",
                      {"seq": frame.seq, "t_mono": frame.t_mono, "previous_t_mono": last})
                continue
            step = steps.observe(frame.t_mono, frame.t_wall)
            if step is not None:
                status.clock_steps += 1
                event(frame.t_mono, "clock_step", {**step.detail(), "seq": frame.seq})
            if stall_s is not None and last is not None and frame.t_mono - last > stall_s:
                status.stalls += 1
                event(last, "camera_stall", {"gap_s": frame.t_mono - last, "seq": frame.seq})
            payload = frame.jpeg if frame.jpeg is not None else frame.image
            writer.add_frame(payload, frame.t_mono, frame.t_wall)
            if on_frame is not None:
                on_frame(frame)
            status.frames += 1
            status.dropped = camera.dropped
            if status.first_t_mono is None:
                status.first_t_mono = frame.t_mono
            status.last_t_mono = frame.t_mono
            if on_status is not None:
                on_status(status)
    finally:
        drain()
    return status
