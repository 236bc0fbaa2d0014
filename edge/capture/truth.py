"""The simulated truth a pass may carry: ``true_positions.npy`` beside its frames.

A pass recorded from a simulation (the synthetic world of ``edge synth``, or
``edge record --camera synthetic``) knows where the walker really was at
every frame.  It is saved in the pass directory as :data:`TRUE_POSITIONS`
(``(N,)`` float64, metres along the route, one per frame) and named in the
pass's meta (``true_positions_file``), so ground truth derived from the
wheel can be checked against it.  Both recorders write it with
:func:`save_true_positions`; :func:`edge.synth.true_positions` reads it.
"""

from __future__ import annotations

from pathlib import Path

from edge.atomic import atomic_path

#: File name of the simulated true positions inside a pass directory.
TRUE_POSITIONS = "true_positions.npy"


def save_true_positions(pass_dir: Path, writer, positions) -> Path:
    """Write ``positions`` (``(N,)`` metres, one per frame) into the pass ``writer`` is writing.

    ``pass_dir`` is the pass directory of the open :class:`edge.passes.PassWriter`
    ``writer``; the file is replaced atomically and named in the meta.
    Returns the file's path.
    """
    import numpy as np

    path = Path(pass_dir) / TRUE_POSITIONS
    with atomic_path(path) as tmp:
        np.save(tmp, np.asarray(positions, np.float64))
    writer.update_meta(true_positions_file=TRUE_POSITIONS)
    return path
