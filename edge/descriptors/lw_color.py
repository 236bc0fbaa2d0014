"""LW_COLOR: one 144-d space-time colour descriptor per frame.

Each colour channel's x, y and t derivatives (central differences over a
three-frame window) are pooled over the whole frame by 16 fixed kernels,
8 directions around the frame centre x 2 radial profiles, giving
3 colours x 3 derivatives x 16 kernels = 144 numbers.  The paper shows these
as signals over time ("spatially pooled temporal and spatial gradient
intensities") and matches them with a Euclidean distance.
"""

from __future__ import annotations

import math

import numpy as np

from edge.descriptors import gradients as shared
from edge.errors import ConfigError
from edge.frames import THUMB_H, THUMB_W

NAME = "lw_color"
ALIASES: tuple[str, ...] = ()
DIM = 144
WINDOW = 3
#: The edge frame is repeated at a pass's ends (a zero temporal derivative there).
TEMPORAL_PAD = "replicate"

N_DIRECTIONS = 8
#: Decay rates of the two radial profiles rho^3.5 exp(-a rho).
RADIAL_RATES = (25.0, 15.0)
RADIAL_POWER = 3.5


def grid_points(height: int = THUMB_H, width: int = THUMB_W, **_ignored) -> np.ndarray:
    """``(1, 2) float64``: the frame centre ``((H - 1) / 2, (W - 1) / 2)`` (row, col)."""
    return np.array([[(height - 1) / 2.0, (width - 1) / 2.0]])


def pooling_kernels(height: int = THUMB_H, width: int = THUMB_W,
                    normalise_kernels: bool = False) -> np.ndarray:
    """``(16, H, W) float32`` whole-frame kernels, index ``ring * 8 + direction``.

    Kernel ``(ring, k)`` is ``max(cos(phi - k * 45 deg), 0) * rho^3.5 * exp(-a_ring * rho)``
    with ``phi = atan2(row - rc, col - cc)`` the pixel's direction from the frame centre
    ``(rc, cc)`` (rows grow downwards, so 90 degrees points down), ``rho = r / max(H, W)``
    its normalised distance and ``a = 25, 15`` (:data:`RADIAL_RATES`).  With
    ``normalise_kernels`` each kernel is divided by its sum.
    """
    rc, cc = (height - 1) / 2.0, (width - 1) / 2.0
    yy, xx = np.mgrid[:height, :width].astype(np.float64)
    dy, dx = yy - rc, xx - cc
    rho = np.hypot(dx, dy) / max(height, width)
    phi = np.arctan2(dy, dx)
    out = []
    for rate in RADIAL_RATES:
        radial = rho**RADIAL_POWER * np.exp(-rate * rho)
        for k in range(N_DIRECTIONS):
            ker = np.maximum(np.cos(phi - k * 2 * math.pi / N_DIRECTIONS), 0) * radial
            out.append(ker / ker.sum() if normalise_kernels else ker)
    return np.asarray(out, dtype=np.float32)


def derivatives(frames: np.ndarray) -> np.ndarray:
    """``(3, H, W, 3) uint8`` -> ``(9, H, W) float32``, index ``colour * 3 + (x, y, t)``.

    Spatial derivatives of the centre frame are ``np.gradient`` (central differences,
    one-sided on the border); the temporal one is ``(f[2] - f[0]) / 2``.
    """
    f = frames.astype(np.float32).transpose(0, 3, 1, 2)  # (T, colour, H, W)
    centre = f[1]
    gy, gx = np.gradient(centre, axis=(1, 2))
    gt = (f[2] - f[0]) / np.float32(2)
    return np.stack([gx, gy, gt], axis=1).reshape(9, *centre.shape[1:]).astype(np.float32)


def describe(frames: np.ndarray, absolute: bool = False,
             normalise_kernels: bool = False) -> np.ndarray:
    """The LW_COLOR descriptor of the centre frame of a three-frame window.

    Parameters
    ----------
    frames : ``(3, H, W, 3) uint8`` RGB, consecutive frames; frame 1 is described.
        Normally ``(3, 117, 208, 3)``.  At the ends of a pass the caller replicates the
        first or last frame (a zero temporal derivative there).
    absolute : pool ``|derivative|`` instead of the signed derivative.
    normalise_kernels : divide each pooling kernel by its sum (the two radial profiles
        then weigh equally); off by default, as the paper writes the kernels.

    Returns
    -------
    ``(1, 144) float32``, L2-normalised (a zero row for a static flat scene).  Index
    ``(colour * 3 + derivative) * 16 + ring * 8 + direction`` with colour in (R, G, B),
    derivative in (x, y, t), ring 0 = ``exp(-25 rho)``, 1 = ``exp(-15 rho)`` and direction
    ``k`` at ``k * 45`` degrees (:func:`pooling_kernels`).  Compare with Euclidean distance.

    Departures from the paper / reference
    -------------------------------------
    - The paper names an 11-frame temporal smoothing; the reference never applies it and
      neither does edge.  ``WINDOW`` = 3 is the central difference in t.
    - Values are in grey levels per pixel (0..255 input), pooled with the raw kernels,
      then the whole vector is L2-normalised (the edge contract for every method).

    References
    ----------
    .. [1] J. Rivera-Rubio, I. Alexiou, A. A. Bharath, "Appearance-based indoor localization:
           a comparison of patch descriptor performance", Pattern Recognit. Lett. 2015.
    """
    frames = shared.check_window(frames, WINDOW, "LW_COLOR",
                                 "pass three consecutive RGB thumbnails", min_side=2)
    if not isinstance(absolute, bool) or not isinstance(normalise_kernels, bool):
        raise ConfigError(
            f"LW_COLOR absolute and normalise_kernels must be True or False, got "
            f"{absolute!r} and {normalise_kernels!r}"
        )
    h, w = frames.shape[1:3]
    d = derivatives(frames).reshape(9, h * w)
    if absolute:
        d = np.abs(d)
    k = pooling_kernels(h, w, normalise_kernels).reshape(16, h * w)
    return shared.l2_normalise((d @ k.T).reshape(1, DIM).astype(np.float32), 1e-12)
