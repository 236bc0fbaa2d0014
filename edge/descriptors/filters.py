"""Filter kernels and orientation channels of the lobe-pooled descriptors.

Conventions
-----------
- Every filtering here is a true **convolution**, ``(f * h)(p) = sum_q h(q) f(p - q)``,
  as the paper's ``*``.  OpenCV's ``filter2D`` is a correlation, so
  :func:`convolve2d` flips the kernel first.
- Spatial borders are **symmetric** (the edge pixel repeated: MATLAB's
  ``'symmetric'``, ``cv2.BORDER_REFLECT``).  Temporal filters are applied in
  *valid* mode: a window holds exactly the frames they need.
- The odd Gabor is ``sin(2 pi u / wavelength) * exp(-(x^2 + y^2) / sigma^2)``
  with ``u = x cos(theta) + y sin(theta)``, ``x`` along columns and ``y``
  along rows (pointing down the image).  Near the centre it is positive on
  the side ``u > 0``, so *convolving* with it gives the **negative**
  directional derivative: ``I * g_theta ~ -c dI/du`` with ``c > 0``.  An
  intensity that increases to the right gives a negative response at
  ``theta = 0``.
- Taps that are mathematically zero (``sin(k pi)``, about ``1e-16`` in
  floating point) are set to exactly zero, and odd kernels are made exactly
  antisymmetric, so flat input gives exactly zero responses.

References
----------
Rivera-Rubio, Alexiou, Bharath, Pattern Recognition Letters (2015), Sec. 3;
docs/METHOD.md, "Descriptors" (SF_GABOR, ST_GABOR, ST_GAUSS) for the parameters.
"""

from __future__ import annotations

import numpy as np

from edge.errors import ConfigError


# ---------------------------------------------------------------- kernels
def odd_gabor(sigma: float, wavelength: float, theta: float = 0.0, size: int | None = None,
              normalise: str = "l1") -> np.ndarray:
    """The imaginary (odd) part of a complex Gabor.

    Parameters
    ----------
    sigma : envelope scale, ``exp(-(x^2 + y^2) / sigma^2)``.
    wavelength : of the carrier, pixels.
    theta : carrier direction, radians (``y`` down).
    size : odd side; default ``4 sigma + 1``.
    normalise : ``"l1"``: mean removed (exactly zero by odd symmetry), then
        divided by the sum of absolute values (SF_GABOR); ``"none"``.

    Returns
    -------
    ``(size, size) float64``, exactly antisymmetric (``g[::-1, ::-1] == -g``).
    """
    if size is None:
        size = int(round(4 * sigma + 1))
    if size < 3 or size % 2 == 0 or sigma <= 0 or wavelength <= 0:
        raise ConfigError(
            f"odd Gabor needs an odd size >= 3 and positive sigma and wavelength; "
            f"got size={size}, sigma={sigma}, wavelength={wavelength}"
        )
    half = size // 2
    y, x = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
    u = x * np.cos(theta) + y * np.sin(theta)
    g = np.sin(2 * np.pi * u / wavelength) * np.exp(-(x**2 + y**2) / sigma**2)
    g = 0.5 * (g - g[::-1, ::-1])  # exactly odd: removes the (zero) mean and round-off
    g[np.abs(g) < 1e-12 * np.abs(g).max()] = 0.0
    if normalise == "l1":
        g = g / np.abs(g).sum()
    elif normalise != "none":
        raise ConfigError(f"odd Gabor normalise={normalise!r}; choose 'l1' or 'none'")
    return g


def odd_gabor_taps(sigma: float, wavelength: float) -> np.ndarray:
    """The centre row of :func:`odd_gabor` at ``theta = 0``, L2-normalised: ``(4 sigma + 1,)``."""
    g = odd_gabor(sigma, wavelength, 0.0, normalise="none")
    row = g[g.shape[0] // 2]
    return row / np.linalg.norm(row)


def gaussian_taps(n: int = 11, sigma: float = 2.0) -> np.ndarray:
    """``(n,)`` samples of ``exp(-t^2 / (2 sigma^2))``, ``t = -(n//2)..n//2``, summing to 1."""
    if n < 1 or n % 2 == 0 or sigma <= 0:
        raise ConfigError(f"Gaussian taps need an odd count and sigma > 0; got n={n}, sigma={sigma}")
    t = np.arange(n) - n // 2
    w = np.exp(-(t**2) / (2.0 * sigma**2))
    return w / w.sum()


# ---------------------------------------------------------------- filtering
def convolve2d(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``(H, W)`` true 2-D convolution with symmetric borders, float64 (OpenCV ``filter2D``)."""
    import cv2

    flipped = np.ascontiguousarray(np.asarray(kernel, np.float64)[::-1, ::-1])
    return cv2.filter2D(np.asarray(image, np.float64), cv2.CV_64F, flipped,
                        borderType=cv2.BORDER_REFLECT)


def fir_valid(x: np.ndarray, taps: np.ndarray, axis: int = 0) -> np.ndarray:
    """Valid-mode 1-D convolution of ``x`` with odd-length ``taps`` along ``axis``.

    ``out[i] = sum_tau h(tau) x[i + r - tau]`` for ``tau = -r..r``, ``r = len(taps) // 2``,
    ``h(tau) = taps[tau + r]``; the axis shrinks by ``2 r``.  Symmetric and
    antisymmetric taps are summed in pairs, ``h(tau) (x[t - tau] +- x[t + tau])``,
    so equal inputs cancel exactly.  (:mod:`edge.graphs.lobe_ops` sums in
    the same order.)
    """
    taps = np.asarray(taps, np.float64)
    n = taps.size
    if n % 2 == 0:
        raise ConfigError(f"filter taps must have odd length, got {n}")
    r = n // 2
    x = np.moveaxis(np.asarray(x, np.float64), axis, 0)
    length = x.shape[0] - 2 * r
    if length < 1:
        raise ConfigError(f"{n}-tap filter needs at least {n} samples along axis {axis}, got {x.shape[0]}")

    def at(offset: int) -> np.ndarray:
        return x[offset:offset + length]

    out = np.zeros((length,) + x.shape[1:])
    for tau, sign, weight in tap_pairs(taps):
        if sign == 0:
            out += weight * at(r - tau)
        else:
            out += weight * (at(r - tau) + sign * at(r + tau))
    return np.moveaxis(out, 0, axis)


def tap_pairs(taps: np.ndarray) -> list[tuple[int, int, float]]:
    """How :func:`fir_valid` sums ``taps``: ``(tau, sign, weight)`` terms.

    ``sign = +1 / -1``: ``weight * (x[t - tau] + sign * x[t + tau])`` (symmetric /
    antisymmetric taps); ``sign = 0``: ``weight * x[t - tau]`` alone.  Zero
    taps are skipped.
    """
    taps = np.asarray(taps, np.float64)
    r = taps.size // 2
    h = {tau: float(taps[tau + r]) for tau in range(-r, r + 1)}
    if np.array_equal(taps, taps[::-1]) or np.array_equal(taps, -taps[::-1]):
        sign = 1 if np.array_equal(taps, taps[::-1]) else -1
        terms = [(0, 0, h[0])] if h[0] != 0 else []
        return terms + [(tau, sign, h[tau]) for tau in range(1, r + 1) if h[tau] != 0]
    return [(tau, 0, h[tau]) for tau in range(-r, r + 1) if h[tau] != 0]


def convolve1d(x: np.ndarray, taps: np.ndarray, axis: int) -> np.ndarray:
    """Same-size 1-D convolution along ``axis`` with symmetric borders."""
    r = len(taps) // 2
    pad = [(0, 0)] * x.ndim
    pad[axis] = (r, r)
    return fir_valid(np.pad(np.asarray(x, np.float64), pad, mode="symmetric"), taps, axis)


# ---------------------------------------------------------------- channels
def int_power(x: np.ndarray, p: int) -> np.ndarray:
    """``x ** p`` for an integer ``p >= 1`` by repeated squaring (``np.power`` is slow for 9)."""
    result, base = None, x
    while p:
        if p & 1:
            result = base if result is None else result * base
        p >>= 1
        if p:
            base = base * base
    return result


def azimuth_channels(gx: np.ndarray, gy: np.ndarray, weight: np.ndarray, n: int = 8,
                     power: int = 9, undefined: str = "zero") -> np.ndarray:
    """``weight * max(cos(az - k 2 pi / n), 0)^power``, ``az = atan2(gy, gx)``, ``k = 0..n-1``.

    ``undefined`` says what a pixel with ``gx = gy = 0`` (no azimuth) votes:
    ``"zero"`` nothing; ``"bin0"`` as if ``az = 0`` (what ``atan2(0, 0) = 0``
    does in the reference).

    Returns
    -------
    ``(..., n, H, W)`` for ``(..., H, W)`` inputs.
    """
    if undefined not in ("zero", "bin0"):
        raise ConfigError(f"undefined_azimuth={undefined!r}; choose 'zero' or 'bin0'")
    az = np.arctan2(gy, gx)
    flat = (gx == 0) & (gy == 0)
    out = []
    for k in range(n):
        v = weight * int_power(np.maximum(np.cos(az - 2 * np.pi * k / n), 0.0), power)
        if undefined == "zero":
            v = np.where(flat, 0.0, v)
        out.append(v)
    return np.stack(out, axis=-3)


def elevation_channels(gx: np.ndarray, gy: np.ndarray, gt: np.ndarray, n: int = 5,
                       power: int = 9) -> np.ndarray:
    """``m * max(cos(el - j pi / (n - 1)), 0)^power``, ``el = acos(gt / m)``, ``j = 0..n-1``.

    ``m = sqrt(gx^2 + gy^2 + gt^2)``; pixels with ``m = 0`` give zeros.
    Returns ``(..., n, H, W)`` for ``(..., H, W)`` inputs.
    """
    m = np.sqrt(gx**2 + gy**2 + gt**2)
    cos_el = np.divide(gt, m, out=np.zeros_like(m), where=m > 0)
    el = np.arccos(np.clip(cos_el, -1.0, 1.0))
    out = [m * int_power(np.maximum(np.cos(el - np.pi * j / (n - 1)), 0.0), power)
           for j in range(n)]
    return np.stack(out, axis=-3)
