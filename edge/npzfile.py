"""The one file format of ``edge``'s arrays with provenance: an ``.npz`` with a JSON record.

Vocabularies (:class:`edge.vocab.Vocabulary`) and word cells
(:class:`edge.vocab.cells.WordCells`) are saved as NumPy ``.npz`` archives
holding their arrays and one more entry, ``provenance``: a JSON object
(what made the file, from which passes, with which parameters, the SHA-256
of the arrays that matter).  NumPy only, so the device reads them.

:func:`write_npz` writes one atomically (:mod:`edge.atomic`);
:func:`read_npz` reads one back and turns every way a file can be wrong (missing,
empty, cut short, not an archive, an archive without the arrays, a
provenance that is not a JSON object, arrays that are not numbers) into one
:class:`~edge.errors.ModelError` naming the file, what is wrong and what to do.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from edge.errors import ModelError


def write_npz(path: str | Path, arrays: dict[str, np.ndarray], provenance: dict) -> Path:
    """Write ``arrays`` and the JSON ``provenance`` to ``path`` (``.npz``) atomically."""
    from edge.atomic import atomic_open

    path = Path(path)
    text = json.dumps(provenance, sort_keys=True)
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays, provenance=np.array(text))
    return path


def read_npz(path: str | Path, required: Sequence[str], what: str, advice: str,
             missing_advice: str | None = None) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays (``required`` ones and any others) and the provenance of ``path``.

    ``what`` names the kind of file in messages ("vocabulary", "word cells"),
    ``advice`` says what to give instead, ``missing_advice`` what to do when
    the file does not exist (default ``advice``).  Numeric arrays only:
    ``required`` arrays of another dtype are refused.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{what} file {path} not found; {missing_advice or advice}")
    if path.stat().st_size == 0:
        raise ModelError(f"{what} file {path} is empty (0 bytes); {advice}")
    wanted = [*required, "provenance"]
    try:
        data = np.load(path, allow_pickle=False)
        if not hasattr(data, "files"):
            raise ValueError("it is a single .npy array, not an .npz archive")
        with data:
            missing = [k for k in wanted if k not in data.files]
            if missing:
                raise ValueError(f"it has no {' and no '.join(map(repr, missing))} "
                                 f"(arrays: {', '.join(data.files) or 'none'})")
            arrays = {k: data[k] for k in data.files if k != "provenance"}
            provenance = json.loads(str(data["provenance"]))
    except Exception as exc:  # noqa: BLE001 - NumPy's reader of a damaged file raises
        # OSError, ValueError, EOFError, SyntaxError, tokenize.TokenError, zipfile.BadZipFile,
        # zlib.error, ...: every one means the same, this is not such a file
        reason = str(exc) or type(exc).__name__
        if "pickled" in reason:  # what NumPy says of bytes that are no .npy/.npz at all
            reason = "it is neither an .npz archive nor an .npy array"
        raise ModelError(
            f"{path} is not an edge {what} (.npz with {', '.join(map(repr, wanted))}): "
            f"{reason}; {advice}") from None
    if not isinstance(provenance, dict):
        raise ModelError(f"{path}: the {what}'s provenance is not a JSON object; {advice}")
    for name in required:
        a = arrays[name]
        if not np.issubdtype(a.dtype, np.number) or a.dtype == np.bool_:
            raise ModelError(f"{path}: the {what}'s {name} are {a.dtype} values, not numbers; "
                             f"{advice}")
    return arrays, provenance
