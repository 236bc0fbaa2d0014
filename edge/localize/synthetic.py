"""``--camera synthetic:C2``: a walk along a synthetic corridor, rendered frame by frame.

The walk is made the way :func:`edge.synth.site.record_pass` makes a pass
(same corridor, conditions, device profile and camera for the same route,
pass number and seed), but its frames go straight to the localizer instead
of into a pass: a camera that needs no hardware.  Frames are rendered at
``fps`` (every camera capture is kept, ``stride`` 1, unless the sensor runs
faster than ``fps``).  The simulated true positions are available as
``walk.true_positions`` while it runs.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from edge.errors import ConfigError
from edge.frames import to_thumbnail
from edge.routes import require_route_number


def synthetic_walk(route: str, pass_no: int = 1, seed: int = 0, fps: float = 15.0,
                   passes: int = 10, true_positions: list | None = None
                   ) -> Iterator[tuple[float, np.ndarray]]:
    """``(t_mono, (117, 208, 3) uint8)`` frames of pass ``pass_no`` along synthetic ``route``.

    ``passes`` sets which device profile the pass number gets (as in ``edge synth``);
    the true position (m) of every yielded frame is appended to ``true_positions``.
    """
    from edge.hardware.clock import ManualClock
    from edge.synth.camera import SyntheticCamera
    from edge.synth.site import pass_setup, profile_for, resolve

    corridor = require_route_number("synthetic route", route) - 1
    if not 1 <= pass_no <= passes:
        raise ConfigError(f"synthetic pass P{pass_no:02d}: expected P01..P{passes:02d}")
    params = resolve(corridor + 1, passes, seed, "mini", None, 1, None)
    pass_index = pass_no - 1
    setup = pass_setup(corridor, params["lengths"][corridor], pass_index,
                       profile_for(pass_index, passes), seed)
    stride = max(1, int(round(setup.fps / fps)))
    clock = ManualClock(start=setup.t0)
    camera = SyntheticCamera(setup.scene, setup.trajectory, setup.profile, clock, 208, 117,
                             setup.fps, setup.captures, stride, setup.rng, t0=setup.t0)
    with camera:
        while True:
            frame = camera.read()
            if frame is None:
                return
            if true_positions is not None:
                true_positions.append(camera.true_positions[-1])
            yield frame.t_mono, to_thumbnail(frame.rgb())
