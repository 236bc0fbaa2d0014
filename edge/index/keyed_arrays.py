"""Arrays derived from an index, kept in one ``.npz`` file under the key of what they came from.

The windowed query's coarse cells and groups' projections
(:mod:`edge.index.coarse`) are fitted from the index's rows once and kept
beside the projection's cache.  :func:`save_keyed` writes them
atomically with their key; :func:`load_keyed` gives them back only when the
file is whole and holds that key, so a damaged, stale or foreign file is
built again rather than used.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np


def save_keyed(path: str | Path, key: str, **arrays: np.ndarray) -> None:
    """``arrays`` and ``key`` into ``path`` (``.npz``), atomically."""
    from edge.atomic import atomic_open

    with atomic_open(path, "wb") as fh:
        np.savez(fh, key=np.array(key), **arrays)


def load_keyed(path: str | Path, key: str, names: tuple[str, ...]
               ) -> dict[str, np.ndarray] | None:
    """The arrays ``names`` kept in ``path`` under ``key``; ``None`` when the file is missing,
    damaged or another key's."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            if str(f["key"]) != key:
                return None
            return {name: f[name] for name in names}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
