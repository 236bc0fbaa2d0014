"""VLFeat's dense SIFT through ``ctypes``: the yardstick for :mod:`edge.descriptors.dsift`.

This module binds the few C functions of VLFeat's shared library (``libvl``,
Debian package ``libvlfeat1``) that the reference system used:
``vl_imsmooth_f`` and the ``vl_dsift_*`` filter.  It exists for parity tests
and benchmarks on a workstation; it is **never** imported by the device's
runtime, and edge does not depend on VLFeat.

The ``vl_dsift_set_*`` / ``vl_dsift_get_*`` accessors are ``static inline``
in ``vl/dsift.h`` and are not exported by the library, so the filter's
structure is declared here (VLFeat 0.9.21 layout) and its fields are read and
written directly, exactly as those accessors do.

Example::

    from edge.descriptors import vlfeat_ref
    if vlfeat_ref.available():
        keypoints, mass, descriptors = vlfeat_ref.dsift(grey, step=3, bin_size=3, smooth=1.2)
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

import numpy as np

from edge.errors import ConfigError, InputDataError

#: Library names tried in order (``EDGE_LIBVL`` overrides them with a path).
_CANDIDATES = ("libvl.so.1", "libvl.so", "libvl.so.0", "libvl.dylib")


class _Keypoint(ctypes.Structure):
    _fields_ = [("x", ctypes.c_double), ("y", ctypes.c_double),
                ("s", ctypes.c_double), ("norm", ctypes.c_double)]


class _Geometry(ctypes.Structure):
    _fields_ = [("numBinT", ctypes.c_int), ("numBinX", ctypes.c_int), ("numBinY", ctypes.c_int),
                ("binSizeX", ctypes.c_int), ("binSizeY", ctypes.c_int)]


class _DsiftFilter(ctypes.Structure):
    _fields_ = [
        ("imWidth", ctypes.c_int), ("imHeight", ctypes.c_int),
        ("stepX", ctypes.c_int), ("stepY", ctypes.c_int),
        ("boundMinX", ctypes.c_int), ("boundMinY", ctypes.c_int),
        ("boundMaxX", ctypes.c_int), ("boundMaxY", ctypes.c_int),
        ("geom", _Geometry),
        ("useFlatWindow", ctypes.c_int), ("windowSize", ctypes.c_double),
        ("numFrames", ctypes.c_int), ("descrSize", ctypes.c_int),
        ("frames", ctypes.POINTER(_Keypoint)), ("descrs", ctypes.POINTER(ctypes.c_float)),
        ("numBinAlloc", ctypes.c_int), ("numFrameAlloc", ctypes.c_int),
        ("numGradAlloc", ctypes.c_int),
        ("grads", ctypes.POINTER(ctypes.POINTER(ctypes.c_float))),
        ("convTmp1", ctypes.POINTER(ctypes.c_float)), ("convTmp2", ctypes.POINTER(ctypes.c_float)),
    ]


_LIB: list = []  # the loaded library, once (empty until first use: no work at import)


def _load():
    if _LIB:
        return _LIB[0]
    names = [os.environ["EDGE_LIBVL"]] if os.environ.get("EDGE_LIBVL") else list(_CANDIDATES)
    found = ctypes.util.find_library("vl")
    if found and found not in names:
        names.append(found)
    lib = None
    for name in names:
        try:
            lib = ctypes.CDLL(name)
            break
        except OSError:
            continue
    if lib is not None:
        lib.vl_dsift_new_basic.restype = ctypes.POINTER(_DsiftFilter)
        lib.vl_dsift_new_basic.argtypes = [ctypes.c_int] * 4
        lib.vl_dsift_delete.argtypes = [ctypes.POINTER(_DsiftFilter)]
        lib.vl_dsift_process.argtypes = [ctypes.POINTER(_DsiftFilter), ctypes.POINTER(ctypes.c_float)]
        lib._vl_dsift_update_buffers.argtypes = [ctypes.POINTER(_DsiftFilter)]
        fptr = ctypes.POINTER(ctypes.c_float)
        lib.vl_imsmooth_f.argtypes = [fptr, ctypes.c_size_t, fptr, ctypes.c_size_t,
                                      ctypes.c_size_t, ctypes.c_size_t,
                                      ctypes.c_double, ctypes.c_double]
    _LIB.append(lib)
    return lib


def available() -> bool:
    """Whether VLFeat's shared library can be loaded on this machine."""
    return _load() is not None


def _require():
    lib = _load()
    if lib is None:
        raise ConfigError(
            "VLFeat's shared library (libvl) was not found; install Debian's libvlfeat1 "
            "or set EDGE_LIBVL to the path of libvl.so"
        )
    return lib


def _as_image(grey) -> np.ndarray:
    img = np.ascontiguousarray(grey, dtype=np.float32)
    if img.ndim != 2 or min(img.shape) < 1:
        raise InputDataError(f"VLFeat needs a 2-D greyscale image, got shape {np.shape(grey)}")
    return img


def imsmooth(grey, sigma: float) -> np.ndarray:
    """``vl_imsmooth_f``: isotropic Gaussian smoothing of an ``(H, W)`` image."""
    lib = _require()
    img = _as_image(grey)
    h, w = img.shape
    out = np.empty_like(img)
    fptr = ctypes.POINTER(ctypes.c_float)
    lib.vl_imsmooth_f(out.ctypes.data_as(fptr), w, img.ctypes.data_as(fptr), w, h, w,
                      float(sigma), float(sigma))
    return out


def dsift(grey, step: int = 3, bin_size: int = 3, smooth: float | None = 1.2,
          flat_window: bool = False, window_size: float = 2.0):
    """VLFeat dense SIFT of an ``(H, W)`` greyscale image (row-major, as C sees it).

    Parameters
    ----------
    grey : ``(H, W)`` array, converted to float32.
    step, bin_size : sampling step and spatial bin size in pixels (4 x 4 bins, 8 orientations).
    smooth : sigma of ``vl_imsmooth_f`` applied first, or ``None`` for none.
    flat_window : VLFeat's fast flat-window approximation instead of the Gaussian window.
    window_size : the Gaussian window's sigma in bins (VLFeat's default 2).

    Returns
    -------
    keypoints : ``(N, 2) float64`` (x, y) descriptor centres, 0-based pixels.
    mass : ``(N,) float64`` VLFeat's keypoint ``norm``: the raw descriptor's sum divided by
        the squared descriptor extent, ``(3 * bin_size + 1) ** 2`` (its contrast).
    descriptors : ``(N, 128) float32`` as ``vl_dsift_process`` leaves them (L2-normalised,
        clamped at 0.2, renormalised), bin order ``t + 8 * (bx + 4 * by)``.
    """
    lib = _require()
    img = _as_image(grey)
    if smooth is not None:
        img = imsmooth(img, smooth)
    h, w = img.shape
    filt = lib.vl_dsift_new_basic(w, h, int(step), int(bin_size))
    if not filt:
        raise ConfigError(f"vl_dsift_new_basic refused width {w}, height {h}, step {step}, "
                          f"bin size {bin_size}")
    try:
        f = filt.contents
        seen = (f.imWidth, f.imHeight, f.stepX, f.stepY, f.geom.binSizeX, f.geom.numBinT)
        if seen != (w, h, step, step, bin_size, 8):
            raise ConfigError(
                f"this libvl's VlDsiftFilter layout differs from VLFeat 0.9.21's (read back "
                f"{seen}); use Debian's libvlfeat1 0.9.21 or point EDGE_LIBVL at one"
            )
        filt.contents.useFlatWindow = int(bool(flat_window))
        filt.contents.windowSize = float(window_size)
        lib._vl_dsift_update_buffers(filt)
        lib.vl_dsift_process(filt, img.ctypes.data_as(ctypes.POINTER(ctypes.c_float)))
        n, d = filt.contents.numFrames, filt.contents.descrSize
        descrs = np.ctypeslib.as_array(filt.contents.descrs, shape=(n * d,)).reshape(n, d).copy()
        kp = np.ctypeslib.as_array(
            ctypes.cast(filt.contents.frames, ctypes.POINTER(ctypes.c_double)), shape=(n * 4,)
        ).reshape(n, 4).copy()
    finally:
        lib.vl_dsift_delete(filt)
    return kp[:, :2], kp[:, 3], descrs
