"""A synthetic camera: renders the corridor along a walk, frame by frame, on a manual clock.

It behaves like a real backend for :func:`edge.capture.loop.record`: ``open()``
reports a :class:`~edge.hardware.base.CameraInfo`, ``read()`` delivers the
next :class:`~edge.hardware.base.Frame` (``None`` at the end of the walk).
Before delivering a frame it moves the :class:`~edge.hardware.clock.ManualClock`
to the frame's capture time, so the simulated wheel, which reads the same
clock, releases the edges that happened before it.

The sensor runs at ``fps`` with jittered intervals (:func:`edge.synth.motion.frame_times`);
only every ``stride``-th capture is rendered and delivered (``stride = 10``
gives about 2.5 frames/s from a 24-30 fps camera); timestamps stay the
sensor's.  ``true_positions`` lists the walker's true position (m) at each
delivered frame, the simulated truth that ground truth is checked against.
"""

from __future__ import annotations

import numpy as np

from edge.errors import ConfigError
from edge.hardware.base import Camera, CameraInfo, Frame
from edge.hardware.clock import ManualClock
from edge.synth.motion import Trajectory
from edge.synth.profiles import DeviceProfile, Response
from edge.synth.render import Intrinsics, Renderer
from edge.synth.scene import Scene


class SyntheticCamera(Camera):
    """Renders ``scene`` from ``trajectory`` as a ``profile`` device.

    Parameters
    ----------
    scene : the corridor during this pass (:func:`edge.synth.scene.build_scene`).
    trajectory : the walk (pass time ``t = 0`` is monotonic time ``t0``).
    profile : the device profile (field of view, response).
    clock : the recording's :class:`ManualClock`; ``t0`` defaults to its time at construction.
    width, height : image size, pixels.
    fps : sensor frame rate; capture times come from :func:`edge.synth.motion.frame_times`.
    capture_times : sensor capture times (s, pass time), increasing.
    stride : deliver every ``stride``-th capture.
    rng : randomness of sensor noise.
    """

    def __init__(self, scene: Scene, trajectory: Trajectory, profile: DeviceProfile,
                 clock: ManualClock, width: int, height: int, fps: float,
                 capture_times: np.ndarray, stride: int, rng: np.random.Generator,
                 t0: float | None = None) -> None:
        if not (isinstance(width, int) and isinstance(height, int) and width >= 16 and height >= 9):
            raise ConfigError(f"synthetic camera size {width}x{height}: expected integers >= 16x9")
        if not (isinstance(stride, int) and stride >= 1):
            raise ConfigError(f"frame stride={stride!r}: expected an integer >= 1")
        self.scene, self.traj, self.profile, self.clock = scene, trajectory, profile, clock
        self.intr = Intrinsics(width, height, profile.hfov_deg)
        self.fps, self.stride, self.rng = float(fps), stride, rng
        self.t0 = clock.monotonic() if t0 is None else float(t0)
        self.times = np.asarray(capture_times, np.float64)[::stride]
        self.true_positions: list[float] = []
        self._renderer: Renderer | None = None
        self._response: Response | None = None
        self._i = 0

    def open(self) -> CameraInfo:
        self._renderer = Renderer(self.scene, self.intr)
        self._response = Response(self.profile, self.intr.width, self.intr.height, self.rng)
        return CameraInfo(
            width=self.intr.width, height=self.intr.height, fps=self.fps / self.stride,
            backend="synthetic", intrinsics=self.intr.as_dict(),
            extra={"sensor_fps": self.fps, "frame_stride": self.stride, "profile": self.profile.name},
        )

    def __len__(self) -> int:
        return len(self.times)

    def render(self, t: float) -> np.ndarray:
        """The ``(H, W, 3) uint8`` RGB image the camera captures at pass time ``t`` (s)."""
        if self._renderer is None:
            self.open()
        pose = self.traj.pose(t)
        radiance = self._renderer.render(pose, t)
        yaw_rate, pitch_rate = self.traj.rates(t)
        e, f = self.profile.exposure_s, self.intr.f
        return self._response(radiance, t, (yaw_rate * e * f, -pitch_rate * e * f))

    def read(self) -> Frame | None:
        if self._i >= len(self.times):
            end = self.t0 + self.traj.duration
            if self.clock.monotonic() < end:
                self.clock.set(end)  # let the wheel's last edges come due
            return None
        t = float(self.times[self._i])
        self.clock.set(self.t0 + t)
        image = self.render(t)
        self.true_positions.append(float(self.traj.position(t)))
        frame = Frame(seq=self._i, t_mono=self.clock.monotonic(), t_wall=self.clock.wall(), image=image)
        self._i += 1
        return frame

    def close(self) -> None:
        self._renderer = None
