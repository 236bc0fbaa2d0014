"""Run independent jobs on the machine's cores, with progress.

``run_jobs(func, items, jobs)`` maps ``func`` over ``items`` in ``jobs``
worker processes (one BLAS/OpenCV thread each, so the cores are not
oversubscribed) or in this process when ``jobs == 1``; results come back in
the order of ``items``.  ``func`` must be a module-level function and the
items picklable.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Sequence
from typing import TypeVar

from edge.progress import progress

T = TypeVar("T")
R = TypeVar("R")


def _one_thread() -> None:
    os.environ["OMP_NUM_THREADS"] = "1"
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
    method = "fork" if sys.platform.startswith("linux") else "spawn"
    ctx = mp.get_context(method)
    results: list = [None] * len(items)
    with ctx.Pool(min(jobs, len(items)), initializer=_one_thread) as pool:
        done = pool.imap(_call, [(func, it) for it in items], chunksize=1)
        for i, r in enumerate(progress(done, total=len(items), desc=desc, unit=unit)):
            results[i] = r
    return results
