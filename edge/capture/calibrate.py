"""Wheel calibration: walk a known distance, store metres per tick.

``edge wheel calibrate --distance 10``: roll the wheel along a measured
10 m line; the counted ticks give ``metres_per_tick = distance / |ticks|``.
The result is written as a small TOML file that ``edge record`` reads when
``[wheel] metres_per_tick`` is not set.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from edge.errors import ConfigError, HardwareError
from edge.hardware.base import WheelEncoder


@dataclass(frozen=True)
class Calibration:
    """``metres_per_tick`` from ``ticks`` counted over ``distance_m``."""

    metres_per_tick: float
    distance_m: float
    ticks: int
    backend: str
    calibrated_wall: float

    def to_toml(self) -> str:
        return (
            "# edge wheel calibration (edge wheel calibrate)\n"
            f"metres_per_tick = {self.metres_per_tick!r}\n"
            f"distance_m = {self.distance_m!r}\n"
            f"ticks = {self.ticks}\n"
            f'backend = "{self.backend}"\n'
            f"calibrated_wall = {self.calibrated_wall!r}  # {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime(self.calibrated_wall))}\n"
        )


def calibrate(wheel: WheelEncoder, distance_m: float, wait: Callable[[], None], backend: str = "",
              wall: float | None = None) -> Calibration:
    """Count ``wheel`` ticks while ``wait()`` runs (the user walks ``distance_m`` metres)."""
    if not distance_m > 0:
        raise ConfigError(f"--distance {distance_m}: give the walked distance in metres, > 0")
    with wheel:
        wheel.poll()
        start = wheel.ticks
        wait()
        wheel.poll()
        ticks = wheel.ticks - start
    if ticks == 0:
        raise HardwareError(
            f"the wheel counted no ticks over the {distance_m:g} m walk; check the encoder wiring "
            "and [wheel] in the configuration (edge doctor lists GPIO, serial and input devices)"
        )
    return Calibration(distance_m / abs(ticks), float(distance_m), int(ticks), backend,
                       time.time() if wall is None else wall)


def write(cal: Calibration, path: Path) -> Path:
    """Write ``cal`` to ``path`` atomically (``path.tmp`` then rename)."""
    from edge.atomic import write_text

    return write_text(path, cal.to_toml())
