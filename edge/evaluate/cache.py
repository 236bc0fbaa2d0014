"""On-disk cache of intermediate results, keyed by their inputs.

Every stage writes its result under the output folder at a path that
contains a short hash of everything the result depends on (method,
parameters, training passes, seeds, the inputs' own keys), so a rerun reuses
what is already there and a changed input lands in a new file.  Files are
written to a temporary name and renamed, so an interrupted run never leaves a
half-written result that a rerun would trust.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from edge.atomic import atomic_open, write_text


def key(**parts) -> str:
    """A 12-hex-digit hash of ``parts`` (JSON-serialisable values), order-independent."""
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha1(blob).hexdigest()[:12]


def save_npz(path: Path, **arrays) -> Path:
    """Write ``arrays`` to ``path`` (``.npz``) atomically; returns ``path``."""
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, loaded into memory."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def save_json(path: Path, data) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically; returns ``path``."""
    return write_text(path, json.dumps(data, indent=1, sort_keys=False) + "\n")
