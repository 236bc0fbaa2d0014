"""ST_GABOR: dense space-time odd-Gabor descriptors, 13 channels x 17 lobes (221-d).

On the greyscale stack (ITU-R 601 luma, rounded, 0..255) of a window of
``WINDOW = 19`` frames centred on the encoded frame ``c = 9``:

1. three 1-D odd-Gabor filters (true convolutions, :mod:`edge.descriptors.filters`):
   ``gx`` along columns and ``gy`` along rows with the 5-tap centre row of
   the odd Gabor of sigma 1, wavelength 4, L2-normalised (its taps are
   exactly ``(0, -1, 0, 1, 0) / sqrt(2)``, a central difference; symmetric
   spatial borders), and ``gt`` along time with the 9-tap row of the odd Gabor of
   sigma 2, wavelength 8, L2-normalised (valid in time);
2. per pixel, ``m = |(gx, gy, gt)|``, azimuth ``atan2(gy, gx)``, elevation
   ``acos(gt / m)``, and 13 channels: 8 azimuth channels
   ``m * max(cos(az - k 45deg), 0)^9`` (``k = 0..7``) and 5 elevation channels
   ``m * max(cos(el - j 45deg), 0)^9`` (``j = 0..4``), on frames ``c - 5 .. c + 5``;
3. each channel smoothed over those 11 frames with the 11-tap Gaussian of
   sigma 2 (so the window is the temporal support, 9 + 11 - 1 = 19 frames);
4. the 17-lobe pooling on the dense grid (stride 3, border 9: 63 x 33 = 2079
   points on 208 x 117), lobe-major layout (``lobe * 13 + channel``), L2
   normalisation.

With convolutions, ``(gx, gy, gt)`` points *down* the intensity gradient
(``gx ~ -dI/dx``; ``y`` points down the image, ``t`` forward in time).

For the first and last frames of a pass, cut the window with
:func:`edge.descriptors.temporal.pad_window` (symmetric by default).

Output shape: ``(N, 221)``, ``N`` as for every lobe-pooled method
(:mod:`edge.descriptors.lobes`): 33 x 63 = 2079 on 117 x 208 with border 9, stride 3.

Departures from the paper
-------------------------
- The paper's "13 histogram bins according to azimuth and elevation" over
  "around 16 x 16 pixels" are, as in the reference, 8 azimuth plus 5
  elevation channels with ``cos^9`` weights, pooled by the 11 x 11 lobes.
- The paper describes a 9-frame support; the reference's 11-tap temporal
  smoothing of the channels makes the window 19 frames.
- Where ``gx = gy = 0`` the azimuth is undefined: ``undefined_azimuth="zero"``
  (default) gives no azimuth vote; ``"bin0"`` votes as for azimuth 0, what
  the reference's ``atan2(0, 0) = 0`` does (on rounded grey levels
  ``gx = gy = 0`` is common in flat regions, where ``gt`` need not vanish).
- Those of every lobe-pooled method (:mod:`edge.descriptors.lobes`): the
  reference's 4th-power lobes, zero rows for flat patches, row-major grid order.

References
----------
Rivera-Rubio, Alexiou, Bharath, Pattern Recognition Letters (2015),
Sec. 3.2.2 (ST_GABOR); docs/METHOD.md, "Descriptors".
"""

from __future__ import annotations

import functools

import numpy as np

from edge.descriptors.filters import (
    azimuth_channels,
    convolve1d,
    elevation_channels,
    fir_valid,
    gaussian_taps,
    odd_gabor_taps,
)
from edge.descriptors.lobes import N_LOBES, lobe_descriptors
from edge.descriptors.lobes import grid_points as lobe_grid_points

NAME = "st_gabor"
ALIASES: tuple[str, ...] = ()
N_AZIMUTH = 8
N_ELEVATION = 5
N_CHANNELS = N_AZIMUTH + N_ELEVATION
DIM = N_LOBES * N_CHANNELS  # 221
POWER = 9
SPATIAL = dict(sigma=1.0, wavelength=4.0)
TEMPORAL = dict(sigma=2.0, wavelength=8.0)
SMOOTH = dict(n=11, sigma=2.0)
WINDOW = int(4 * TEMPORAL["sigma"] + 1) + SMOOTH["n"] - 1  # 19
#: The window is mirrored at a pass's ends (MATLAB ``'symmetric'``, as the spatial borders).
TEMPORAL_PAD = "symmetric"
BORDER = 9
STRIDE = 3
EPS = 1e-3


def spatial_taps() -> np.ndarray:
    """``(5,)`` spatial derivative taps (applied along x; transposed along y)."""
    return odd_gabor_taps(**SPATIAL)


def temporal_taps() -> np.ndarray:
    """``(9,)`` temporal odd-Gabor taps."""
    return odd_gabor_taps(**TEMPORAL)


def smoothing_taps() -> np.ndarray:
    """``(11,)`` temporal Gaussian, summing to 1."""
    return gaussian_taps(**SMOOTH)


def channels(grey: np.ndarray, undefined_azimuth: str = "zero") -> np.ndarray:
    """``(19, H, W)`` grey stack -> ``(13, H, W)`` temporally smoothed channels of the centre frame."""
    s = SMOOTH["n"] // 2
    a = len(temporal_taps()) // 2
    c = WINDOW // 2
    gt = fir_valid(grey[c - s - a:c + s + a + 1], temporal_taps(), axis=0)  # frames c-s..c+s
    mid = grey[c - s:c + s + 1]
    gx = convolve1d(mid, spatial_taps(), axis=2)
    gy = convolve1d(mid, spatial_taps(), axis=1)
    m = np.sqrt(gx**2 + gy**2 + gt**2)
    per_frame = np.concatenate(
        [azimuth_channels(gx, gy, m, N_AZIMUTH, POWER, undefined_azimuth),
         elevation_channels(gx, gy, gt, N_ELEVATION, POWER)], axis=1)  # (11, 13, H, W)
    return fir_valid(per_frame, smoothing_taps(), axis=0)[0]


#: ``grid_points(height=117, width=208, *, border=BORDER, stride=STRIDE, **describe_params)``:
#: the ``(N, 2) int64`` (row, col) descriptor centres, row-major (:func:`lobes.grid_points`).
grid_points = functools.partial(lobe_grid_points, border=BORDER, stride=STRIDE)


def describe(frames: np.ndarray, *, border: int = BORDER, stride: int = STRIDE, eps: float = EPS,
             lobe_form: str = "reference", undefined_azimuth: str = "zero") -> np.ndarray:
    """ST_GABOR descriptors of the centre frame of a 19-frame window.

    Parameters
    ----------
    frames : ``(19, H, W, 3) uint8`` RGB; the encoded frame is ``frames[9]``.
    border, stride : the dense grid (9, 3).
    eps : descriptors with an L2 norm below ``eps`` are returned as zeros.
    lobe_form : ``"reference"`` or ``"paper"``.
    undefined_azimuth : ``"zero"`` or ``"bin0"`` (module docstring).

    Returns
    -------
    ``(N, 221) float32``, rows of unit L2 norm (or zero).
    """
    return lobe_descriptors(frames, NAME, WINDOW, lambda grey: channels(grey, undefined_azimuth),
                            border=border, stride=stride, eps=eps, lobe_form=lobe_form)
