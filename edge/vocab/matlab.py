"""Import vocabularies from the reference code's MATLAB ``.mat`` files.

The reference stores its words as variable ``VWords``, a ``D x K`` single
precision matrix (one word per column).  :func:`import_mat` reads it with
``scipy.io.loadmat`` (build-time dependency) into a :class:`Vocabulary`
``(K, D)``.  The file does not record which passes trained it: pass
``trained_on`` (and ``route``) when known, otherwise the vocabulary's
training passes are *unknown* and ``ensure_not_trained_on`` refuses it for
evaluation unless told to allow that.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from edge.errors import InputDataError, ModelError
from edge.vocab.model import Vocabulary, check_words


def _method_dim(method: str) -> int | None:
    from edge.descriptors import get_method

    try:
        return int(get_method(method).DIM)
    except ModuleNotFoundError:  # reference module not installed: trust the file's layout
        return None


def import_mat(path, method: str, variable: str = "VWords", trained_on=None, route: str | None = None,
               params: dict | None = None) -> Vocabulary:
    """Read ``variable`` (``D x K``) from the ``.mat`` file ``path`` as a vocabulary.

    Raises InputDataError naming the file when it cannot be read, lacks the
    variable, or holds a matrix that does not fit the method's dimension.
    """
    import scipy.io

    from edge.descriptors import canonical_method

    path = Path(path)
    method = canonical_method(method)
    if not path.is_file():
        raise InputDataError(f"MATLAB file {path} not found")
    if path.stat().st_size == 0:
        raise InputDataError(f"MATLAB file {path} is empty (0 bytes); copy or export it again")
    try:
        data = scipy.io.loadmat(path)
    except Exception as exc:  # noqa: BLE001 - SciPy's reader raises TypeError, zlib.error, ... on damaged files
        raise InputDataError(f"{path} cannot be read as a MATLAB .mat file "
                             f"({type(exc).__name__}: {exc}); it is damaged or not a .mat file; "
                             "save it with MATLAB's -v7 format or earlier") from None
    if variable not in data:
        found = sorted(k for k in data if not k.startswith("__"))
        raise InputDataError(f"{path} has no variable {variable!r} (found: {', '.join(found) or 'none'}); "
                             "name the words' variable with --variable")
    m = np.asarray(data[variable])
    if (m.ndim != 2 or not np.issubdtype(m.dtype, np.number) or np.iscomplexobj(m)
            or m.size == 0):
        raise InputDataError(f"{path}: {variable} must be a numeric D x K matrix, got shape {m.shape} {m.dtype}")
    dim = _method_dim(method)
    layout = "D x K"
    if dim is not None and m.shape[0] != dim:
        if m.shape[1] != dim:
            raise InputDataError(f"{path}: {variable} is {m.shape[0]} x {m.shape[1]}, but {method} "
                                 f"descriptors are {dim}-d; is this a {method} vocabulary?")
        m, layout = m.T, "K x D"
    words = np.ascontiguousarray(m.T, dtype=np.float32)
    if not np.all(np.isfinite(words)):
        raise InputDataError(f"{path}: {variable} contains NaN or infinite values")
    try:
        check_words(words, f"{path}: {variable}",
                    advice="check that the file holds the vocabulary's words (--variable names them)")
    except ModelError as exc:
        raise InputDataError(str(exc)) from None
    return Vocabulary(
        words=words,
        method=method,
        trained_on=None if trained_on is None else list(trained_on),
        route=route,
        params=dict(params or {}),
        seed=None,
        source=f"mat:{path.name}",
        sampling={},
        extra={"variable": variable, "layout": layout,
               "file_sha256": hashlib.sha256(path.read_bytes()).hexdigest()},
    )
