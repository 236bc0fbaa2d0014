"""Reference descriptors in NumPy/OpenCV, written to read like the paper.

Each method is one module ``edge/descriptors/<name>.py`` defining:

- ``DIM``: descriptor dimension;
- ``WINDOW``: frames the descriptor needs (1 for purely spatial methods); the
  encoded frame is the centre one, ``WINDOW // 2``;
- ``describe(frames, **params) -> (N, DIM) float32``, ``frames`` being
  ``(WINDOW, 117, 208, 3) uint8`` RGB; rows are L2-normalised;
- ``grid_points(height=117, width=208, **params) -> (N, 2)`` the (row, col)
  centres of the dense grid (``(1, 2)`` of the frame centre for whole-frame methods).

:func:`get_method` returns that module; :data:`METHOD_NAMES` lists them.
"""

from __future__ import annotations

import importlib
from types import ModuleType

METHOD_NAMES = ("sf_gabor", "dsift", "st_gabor", "st_gauss", "hog3d", "lw_color")


def get_method(name: str) -> ModuleType:
    """The descriptor module for ``name`` (one of :data:`METHOD_NAMES`)."""
    from edge.errors import ConfigError

    key = name.lower().replace("-", "_")
    aliases = {"sift": "dsift", "dense_sift": "dsift"}
    key = aliases.get(key, key)
    if key not in METHOD_NAMES:
        raise ConfigError(
            f"unknown descriptor method {name!r}; choose one of {', '.join(METHOD_NAMES)}"
        )
    return importlib.import_module(f"edge.descriptors.{key}")
