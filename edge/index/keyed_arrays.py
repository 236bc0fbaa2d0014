"""Arrays derived from an index, kept in one ``.npz`` file under the key of what they came from.

The fast queries' projections (:mod:`edge.index.fast`,
:mod:`edge.index.vlad_compact`) and the windowed query's coarse cells and
groups' projections (:mod:`edge.index.coarse`) are fitted from the index's
rows once and kept beside the index.  :func:`save_keyed` writes them
atomically with their key; :func:`load_keyed` gives them back only when the
file is whole and holds that key, so a damaged, stale or foreign file is
built again rather than used.  :func:`kept_beside` is the one way a derived
file beside the projection's cache is loaded, or built and kept.
"""

from __future__ import annotations

import sys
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


def kept_beside(base: str | Path | None, name: str, key: str | None, n: int, load, build,
                what: str):
    """What is kept in ``<base>.<name>`` (``load(path, key, n)``, ``None`` when it does not
    hold ``key``'s), or ``build()`` and kept there; ``base`` or ``key`` ``None``: built
    and not kept.  A file that cannot be written costs a warning naming ``what``: the
    caller works either way."""
    path = None if base is None or key is None else \
        Path(base).with_name(f"{Path(base).name}.{name}")
    got = load(path, key, n) if path is not None else None
    if got is None:
        got = build()
        if path is not None:
            try:
                got.save(path)
            except OSError as exc:
                print(f"edge: warning: cannot keep {what} in {path} ({exc.strerror}); "
                      "they will be built again at the next start", file=sys.stderr)
    return got
