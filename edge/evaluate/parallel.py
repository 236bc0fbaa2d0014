"""Run independent jobs on the machine's cores, with progress.

``run_jobs(func, items, jobs)`` maps ``func`` over ``items`` in ``jobs``
worker processes (one BLAS/OpenCV thread each, so the cores are not
oversubscribed) or in this process when ``jobs == 1``; results come back in
the order of ``items``.  ``func`` must be a module-level function and the
items picklable.

The workers are started with ``spawn`` (a fresh interpreter each), never
``fork``: by the time the jobs run, this process has usually started the
native thread pools of OpenCV, onnxruntime and BLAS, and a forked child
inherits their locks in whatever state the other threads left them -- a
worker then waits forever in ``cv2.setNumThreads``.  A spawned worker
imports what the job needs itself, with one thread per library set before
those imports.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from typing import TypeVar

from edge.progress import progress

T = TypeVar("T")
R = TypeVar("R")


#: Thread-count variables of the native libraries, set to 1 in every worker before it imports them.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")

#: The start method of the workers (see the module docstring: never fork).
START_METHOD = "spawn"


def _one_thread() -> None:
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


def _call(args):
    func, item = args
    return func(item)


def run_jobs(
    func: Callable[[T], R], items: Sequence[T], jobs: int = 1, desc: str = "", unit: str = "job"
) -> list[R]:
    """``[func(item) for item in items]`` on ``jobs`` processes, showing progress."""
    items = list(items)
    if not items:
        return []
    if jobs <= 1 or len(items) == 1:
        return [func(it) for it in progress(items, total=len(items), desc=desc, unit=unit)]
    ctx = mp.get_context(START_METHOD)
    results: list = [None] * len(items)
    with ctx.Pool(min(jobs, len(items)), initializer=_one_thread) as pool:
        done = pool.imap(_call, [(func, it) for it in items], chunksize=1)
        for i, r in enumerate(progress(done, total=len(items), desc=desc, unit=unit)):
            results[i] = r
    return results
