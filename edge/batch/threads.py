"""One native thread per batch worker.

Each Dask worker of ``edge`` runs one task at a time (one worker thread), so
the native libraries must not start a pool of their own per process: the
cores would be oversubscribed ``jobs`` times over.  :func:`one_thread` caps
OpenMP/BLAS (environment and threadpoolctl) and OpenCV; onnxruntime sessions
of the evaluation are made with one thread (:func:`edge.graphs.runtime.make_session`).

Worker processes are started with ``spawn`` (a fresh interpreter), never
``fork``: by the time batch work starts, the client has usually started the
thread pools of OpenCV, onnxruntime and BLAS, and a forked child inherits
their locks in whatever state the other threads left them (a worker then
waits forever, e.g. in ``cv2.setNumThreads``).
"""

from __future__ import annotations

import os

#: Thread-count variables of the native libraries, 1 in every worker.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")

#: How worker processes are started (see the module docstring: never fork).
START_METHOD = "spawn"

_done = False


def one_thread() -> None:
    """Cap this process's native thread pools at one thread (idempotent, cheap after the first)."""
    global _done
    if _done:
        return
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover
        pass
    _done = True
