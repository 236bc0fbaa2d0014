"""SF_GABOR: dense single-frame odd-Gabor descriptors pooled by 17 lobes (136-d).

The greyscale frame (ITU-R 601 luma, rounded, 0..255) is convolved with the
odd Gabor at 4 orientations, ``theta = 0, 45, 90, 135`` degrees (sigma 2,
wavelength 4, 9 x 9, mean removed, divided by its L1 norm; symmetric
borders).  Channel ``k = 0..7`` is the half-wave rectified response of
direction ``k * 45`` degrees: ``max(G_k, 0)`` for ``k < 4`` and
``max(-G_{k-4}, 0)`` for ``k >= 4`` (the odd Gabor of ``theta + 180`` is
minus that of ``theta``), so these are the paper's "8-directional" filters.
Each channel is convolved with each of the 17 pooling lobes
(:mod:`edge.descriptors.lobes`) and sampled on the dense grid (stride 3,
border 6: 65 x 35 = 2275 points on 208 x 117); descriptor entry
``lobe * 8 + channel``; each descriptor is L2-normalised.

Sign convention: responses are convolutions (see
:mod:`edge.descriptors.filters`), ``G_k ~ -dI/du_k``; channel ``k`` is
therefore large where the intensity *decreases* along direction ``k * 45``
degrees (``y`` pointing down the image): a left-to-right brightening edge
lights channel 4 (180 degrees), not channel 0.

Output shape: ``(N, 136)``, ``N`` as for every lobe-pooled method
(:mod:`edge.descriptors.lobes`): 35 x 65 = 2275 on 117 x 208 with border 6, stride 3.

Departures from the paper
-------------------------
- Four odd Gabors with both half-wave rectifications instead of eight
  filters (equivalent, see above; docs/METHOD.md, "Descriptors").
- The paper does not say how borders are handled; here both the Gabor
  filtering and the pooling use symmetric padding (at the default border of
  6 px the pooling never reaches past the frame; the Gabor does).
- Those of every lobe-pooled method (:mod:`edge.descriptors.lobes`): the
  reference's 4th-power lobes, zero rows for flat patches (``eps`` in grey
  levels), row-major grid order.

References
----------
Rivera-Rubio, Alexiou, Bharath, Pattern Recognition Letters (2015),
Sec. 3.2.1, Eq. (1)-(2), Fig. 3; docs/METHOD.md, "Descriptors".
"""

from __future__ import annotations

import functools

import numpy as np

from edge.descriptors.filters import convolve2d, odd_gabor
from edge.descriptors.lobes import N_LOBES, lobe_descriptors
from edge.descriptors.lobes import grid_points as lobe_grid_points

NAME = "sf_gabor"
ALIASES: tuple[str, ...] = ()
WINDOW = 1
#: One frame: nothing to pad (recorded as ``"replicate"``).
TEMPORAL_PAD = "replicate"
N_ORIENTATIONS = 4
N_CHANNELS = 2 * N_ORIENTATIONS
DIM = N_LOBES * N_CHANNELS  # 136
SIGMA = 2.0
WAVELENGTH = 4.0
BORDER = 6
STRIDE = 3
EPS = 1e-3


def gabor_bank() -> np.ndarray:
    """``(4, 9, 9) float64`` odd Gabors at 0, 45, 90, 135 degrees (L1-normalised)."""
    return np.stack([odd_gabor(SIGMA, WAVELENGTH, o * np.pi / N_ORIENTATIONS)
                     for o in range(N_ORIENTATIONS)])


def channels(grey: np.ndarray) -> np.ndarray:
    """``(H, W)`` grey (0..255) -> ``(8, H, W)`` rectified odd-Gabor responses."""
    g = np.stack([convolve2d(grey, k) for k in gabor_bank()])
    return np.concatenate([np.maximum(g, 0.0), np.maximum(-g, 0.0)])


#: ``grid_points(height=117, width=208, *, border=BORDER, stride=STRIDE, **describe_params)``:
#: the ``(N, 2) int64`` (row, col) descriptor centres, row-major (:func:`lobes.grid_points`).
grid_points = functools.partial(lobe_grid_points, border=BORDER, stride=STRIDE)


def describe(frames: np.ndarray, *, border: int = BORDER, stride: int = STRIDE, eps: float = EPS,
             lobe_form: str = "reference") -> np.ndarray:
    """SF_GABOR descriptors of one frame.

    Parameters
    ----------
    frames : ``(1, H, W, 3) uint8`` RGB (the pipeline's ``H, W = 117, 208``).
    border, stride : the dense grid (6, 3).
    eps : descriptors with an L2 norm below ``eps`` grey levels are returned as zeros.
    lobe_form : ``"reference"`` or ``"paper"`` (:func:`edge.descriptors.lobes.pooling_lobes`).

    Returns
    -------
    ``(N, 136) float32``, rows of unit L2 norm (or zero), ``N`` as in the module docstring.
    """
    return lobe_descriptors(frames, NAME, WINDOW, lambda grey: channels(grey[0]), border=border,
                            stride=stride, eps=eps, lobe_form=lobe_form)
