"""ST_GAUSS: dense spatial-derivative, temporal-Gaussian descriptors, 8 channels x 17 lobes (136-d).

On the greyscale stack (ITU-R 601 luma, rounded, 0..255) of a window of
``WINDOW = 21`` frames centred on the encoded frame ``c = 10``:

1. an 11-tap temporal Gaussian (sigma 2, valid in time) gives frames
   ``c - 5 .. c + 5``;
2. spatial derivatives by true convolution (symmetric borders) with the
   5 x 5 odd Gabor of sigma 1, wavelength 4 (mean removed, divided by its L1
   norm: the paper's "5 x 5 derivative-of-Gaussian masks") for ``gx`` and its
   transpose for ``gy``; ``(gx, gy)`` points *down* the intensity gradient;
3. per pixel ``m = |(gx, gy)|``, 8 azimuth channels
   ``m * max(cos(atan2(gy, gx) - k 45deg), 0)^9``, ``k = 0..7`` (``y`` down);
4. the 11-tap temporal Gaussian again over those 11 frames (so the window is
   11 + 11 - 1 = 21 frames);
5. the 17-lobe pooling on the dense grid (stride 3, border 9: 2079 points
   on 208 x 117), lobe-major (``lobe * 8 + channel``), L2 normalisation.

For the first and last frames of a pass, cut the window with
:func:`edge.descriptors.temporal.pad_window` (symmetric by default).

Output shape: ``(N, 136)``, ``N`` as for every lobe-pooled method
(:mod:`edge.descriptors.lobes`): 33 x 63 = 2079 on 117 x 208 with border 9, stride 3.

Departures from the paper
-------------------------
- The paper names one 11-point temporal Gaussian; the reference smooths
  twice, before the derivatives and after the channels, so the window is 21
  frames.
- The paper's "8-directional quantization ... weighted gradient magnitude
  voting" is, as in the reference, the 8 ``cos^9`` azimuth channels.
- The paper's derivative-of-Gaussian masks are the reference's odd Gabor
  (its L1 scaling cancels in the L2 normalisation).
- Those of every lobe-pooled method (:mod:`edge.descriptors.lobes`): the
  reference's 4th-power lobes, zero rows for flat patches, row-major grid order.

References
----------
Rivera-Rubio, Alexiou, Bharath, Pattern Recognition Letters (2015),
Sec. 3.2.2 (ST_GAUSS); docs/METHOD.md, "Descriptors".
"""

from __future__ import annotations

import functools

import numpy as np

from edge.descriptors.filters import (
    azimuth_channels,
    convolve2d,
    fir_valid,
    gaussian_taps,
    odd_gabor,
)
from edge.descriptors.lobes import N_LOBES, lobe_descriptors
from edge.descriptors.lobes import grid_points as lobe_grid_points

NAME = "st_gauss"
ALIASES: tuple[str, ...] = ()
N_CHANNELS = 8
DIM = N_LOBES * N_CHANNELS  # 136
POWER = 9
SMOOTH = dict(n=11, sigma=2.0)
WINDOW = 2 * SMOOTH["n"] - 1  # 21
#: The window is mirrored at a pass's ends (MATLAB ``'symmetric'``, as the spatial borders).
TEMPORAL_PAD = "symmetric"
BORDER = 9
STRIDE = 3
EPS = 1e-3


def derivative_kernels() -> np.ndarray:
    """``(2, 5, 5)``: the x-derivative odd Gabor and its transpose (y)."""
    gx = odd_gabor(1.0, 4.0, 0.0, size=5)
    return np.stack([gx, gx.T])


def smoothing_taps() -> np.ndarray:
    """``(11,)`` temporal Gaussian, summing to 1."""
    return gaussian_taps(**SMOOTH)


def channels(grey: np.ndarray) -> np.ndarray:
    """``(21, H, W)`` grey stack -> ``(8, H, W)`` temporally smoothed channels of the centre frame."""
    smooth = fir_valid(grey, smoothing_taps(), axis=0)  # (11, H, W): frames c-5..c+5
    kx, ky = derivative_kernels()
    gx = np.stack([convolve2d(f, kx) for f in smooth])
    gy = np.stack([convolve2d(f, ky) for f in smooth])
    per_frame = azimuth_channels(gx, gy, np.hypot(gx, gy), N_CHANNELS, POWER)  # (11, 8, H, W)
    return fir_valid(per_frame, smoothing_taps(), axis=0)[0]


#: ``grid_points(height=117, width=208, *, border=BORDER, stride=STRIDE, **describe_params)``:
#: the ``(N, 2) int64`` (row, col) descriptor centres, row-major (:func:`lobes.grid_points`).
grid_points = functools.partial(lobe_grid_points, border=BORDER, stride=STRIDE)


def describe(frames: np.ndarray, *, border: int = BORDER, stride: int = STRIDE, eps: float = EPS,
             lobe_form: str = "reference") -> np.ndarray:
    """ST_GAUSS descriptors of the centre frame of a 21-frame window.

    Parameters
    ----------
    frames : ``(21, H, W, 3) uint8`` RGB; the encoded frame is ``frames[10]``.
    border, stride : the dense grid (9, 3).
    eps : descriptors with an L2 norm below ``eps`` are returned as zeros.
    lobe_form : ``"reference"`` or ``"paper"``.

    Returns
    -------
    ``(N, 136) float32``, rows of unit L2 norm (or zero).
    """
    return lobe_descriptors(frames, NAME, WINDOW, channels, border=border, stride=stride,
                            eps=eps, lobe_form=lobe_form)
