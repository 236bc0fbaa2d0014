"""``edge localize --record DIR``: keep a wearer's walk as a pass without a wheel.

A wearer walks the same corridors every day, under conditions a survey never
saw (night, lights off, doors open).  :class:`WalkRecorder` keeps what the
live loop had of such a walk as an ordinary pass (``docs/PASS_FORMAT.md``),
so it can later be placed and added to the site (``edge site grow``,
``docs/SITE.md``):

- the 208 x 117 thumbnails only, never full-resolution frames (the people in
  them keep their privacy; ``frames.mjpeg`` holds the thumbnail itself as a
  JPEG, so the pass plays like any other);
- every frame's monotonic time and wall-clock time (the system clock, which
  NTP disciplines on the device);
- IMU samples where the caller has them (:meth:`WalkRecorder.add_imu`);
- every estimate of the live loop, as an ``estimate`` event holding its JSON
  line (:meth:`edge.localize.pipeline.Estimate.to_json`).

Its meta says ``source = "localized"``, ``gt_source = "none"`` (no wheel:
positions come later from smoothing) and which index and model the live
estimates came from.  Like every pass it is committed in batches, so a walk
cut off by a crash or a flat battery keeps every committed frame
(``edge pass recover`` finalises it).
"""

from __future__ import annotations

import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from edge.errors import ConfigError
from edge.passes.schema import SUFFIX

#: ``meta.source`` of a recorded wearer's walk.
SOURCE = "localized"


def walk_path(target: str | Path, now: float | None = None) -> Path:
    """The pass directory of a new walk: ``target`` itself when it ends in ``.pass``,
    else ``target/W<YYYYmmdd>_<HHMMSS>.pass`` (UTC)."""
    target = Path(target)
    if target.suffix == SUFFIX:
        return target
    stamp = datetime.fromtimestamp(time.time() if now is None else now, UTC)
    return target / f"W{stamp:%Y%m%d_%H%M%S}{SUFFIX}"


class WalkRecorder:
    """Record the live loop's frames and estimates into a new pass.

    Parameters
    ----------
    target : a ``.pass`` path, or a folder for a new ``W<date>_<time>.pass``.
    site : the site's name (from the index), or ``None``.
    index, model : paths of the index and model the live estimates came from.
    device_profile : e.g. ``"headworn"``.
    fps : the camera's nominal rate, frames per second.
    durable : fsync every commit (the device: ``True``).
    """

    def __init__(self, target: str | Path, site: str | None = None, index=None, model=None,
                 device_profile: str = "headworn", fps: float | None = None,
                 durable: bool = True) -> None:
        from edge.passes import PassWriter

        self.path = walk_path(target)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise ConfigError(f"--record {self.path}: it exists already and is not empty; "
                              "choose a new pass name or a folder for the walks")
        meta = {"route": "unplaced", "pass_id": self.path.stem, "device_profile": device_profile,
                "source": SOURCE, "site": site,
                "localized_with": {"index": str(index) if index else None,
                                   "model": str(model) if model else None}}
        if fps:
            meta["fps"] = float(fps)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--record {self.path.parent}: cannot create it ({exc.strerror}); "
                              "choose a writable folder") from None
        self._writer = PassWriter(self.path, meta, durable=durable, thumb_codec="png")
        # wall-clock time of a CLOCK_MONOTONIC instant: the offset measured now
        self._wall_offset = time.time() - time.monotonic()
        self._frames = 0

    def __len__(self) -> int:
        return self._frames

    def add_frame(self, t_mono: float, thumbnail: np.ndarray) -> None:
        """One ``(117, 208, 3) uint8`` thumbnail captured at ``t_mono`` seconds."""
        self._writer.add_frame(np.ascontiguousarray(thumbnail), float(t_mono),
                               float(t_mono) + self._wall_offset)
        self._frames += 1

    def add_imu(self, t_mono: float, accel_xyz, gyro_xyz) -> None:
        """One IMU sample (m/s^2, rad/s)."""
        self._writer.add_imu(t_mono, accel_xyz, gyro_xyz)

    def add_estimate(self, estimate) -> None:
        """One :class:`~edge.localize.pipeline.Estimate` of the live loop, as an event."""
        self._writer.add_event(float(estimate.t_mono), "estimate", estimate.to_json())

    def close(self) -> Path | None:
        """Finalise the pass; a walk without frames is abandoned (nothing kept)."""
        if self._frames == 0:
            self._writer.abandon()
            import shutil

            shutil.rmtree(self.path, ignore_errors=True)
            return None
        self._writer.close()
        return self.path

    def abandon(self) -> None:
        """Stop after an error: commit what was added and leave the pass for ``edge pass recover``."""
        self._writer.abandon()
