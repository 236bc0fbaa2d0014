"""The interfaces every hardware backend implements.

- :class:`Camera` yields :class:`Frame` objects (RGB image or JPEG bytes, with
  a monotonic and a wall-clock timestamp).
- :class:`WheelEncoder` yields :class:`WheelEdge` objects: the cumulative,
  signed tick count of a surveyor's wheel after each counted edge.
- Clocks are in :mod:`edge.hardware.clock`.

Backends are context managers: ``with camera: ...`` opens and closes them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One camera frame.

    Attributes
    ----------
    seq : the camera's frame number, starting at 0; a gap means dropped frames.
    t_mono : capture time on the monotonic clock, seconds.
    t_wall : capture time on the wall clock (UTC, NTP-disciplined), seconds since the epoch.
    image : ``(H, W, 3) uint8`` RGB, or ``None`` when only ``jpeg`` is given.
    jpeg : the frame as JPEG bytes (MJPG cameras deliver this), or ``None``.
    """

    seq: int
    t_mono: float
    t_wall: float
    image: np.ndarray | None = None
    jpeg: bytes | None = None

    def rgb(self) -> np.ndarray:
        """The frame as ``(H, W, 3) uint8`` RGB, decoding the JPEG if needed."""
        if self.image is not None:
            return self.image
        if self.jpeg is None:
            raise ValueError(f"frame {self.seq} has neither an image nor JPEG bytes")
        import cv2

        bgr = cv2.imdecode(np.frombuffer(self.jpeg, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"frame {self.seq}: JPEG bytes do not decode")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@dataclass(frozen=True)
class WheelEdge:
    """One counted encoder edge: cumulative signed ``ticks`` at ``t_mono`` seconds."""

    t_mono: float
    ticks: int


@dataclass
class CameraInfo:
    """What a camera reports about itself once open."""

    width: int
    height: int
    fps: float
    backend: str
    intrinsics: dict | None = None  # {"fx", "fy", "cx", "cy", "dist": [...]} where known
    extra: dict = field(default_factory=dict)


class Camera(ABC):
    """A source of frames."""

    @abstractmethod
    def open(self) -> CameraInfo:
        """Open the device; return what it delivers."""

    @abstractmethod
    def read(self) -> Frame | None:
        """The next frame, or ``None`` at the end of a finite stream (file, synthetic)."""

    @abstractmethod
    def close(self) -> None:
        """Release the device; safe to call twice."""

    @property
    def dropped(self) -> int:
        """Frames the backend knows it lost (sequence gaps)."""
        return 0

    def __enter__(self) -> Camera:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class WheelEncoder(ABC):
    """A surveyor's wheel: counts edges and timestamps them on the monotonic clock."""

    #: metres travelled per tick (calibration); ``None`` until calibrated.
    metres_per_tick: float | None = None

    @abstractmethod
    def start(self) -> None:
        """Start counting."""

    @abstractmethod
    def poll(self) -> list[WheelEdge]:
        """Edges counted since the previous call, oldest first."""

    @abstractmethod
    def stop(self) -> None:
        """Stop counting; safe to call twice."""

    @property
    def ticks(self) -> int:
        """The current cumulative tick count."""
        return 0

    def __enter__(self) -> WheelEncoder:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading: ``accel`` (3,) m/s^2 and ``gyro`` (3,) rad/s at ``t_mono`` seconds."""

    t_mono: float
    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]


class Imu(ABC):
    """An accelerometer and gyroscope sampled at a fixed rate; drained by the recording loop."""

    @abstractmethod
    def start(self) -> None:
        """Configure the sensor and start sampling."""

    @abstractmethod
    def poll(self) -> list[ImuSample]:
        """Samples taken since the previous call, oldest first."""

    @abstractmethod
    def stop(self) -> None:
        """Stop sampling; safe to call twice."""

    def __enter__(self) -> Imu:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
