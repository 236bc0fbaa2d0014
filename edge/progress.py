"""Progress display for long jobs, on standard error.

``progress(iterable, total=..., desc=...)`` uses tqdm where it is installed
(a workstation extra) and otherwise prints a plain line every few seconds, so
the device's runtime never needs tqdm.  Set ``EDGE_PROGRESS=0`` to silence it.
:func:`step` and :func:`done` head and close the stages of a long tool
(``make replay``, ``make scale``) on standard output.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")


def progress(
    items: Iterable[T], total: int | None = None, desc: str = "", unit: str = "it"
) -> Iterator[T]:
    """Yield ``items`` while showing progress on stderr.

    Parameters
    ----------
    items : iterable to walk.
    total : number of items, if known (taken from ``len(items)`` where possible).
    desc : short label shown before the count.
    unit : name of one item ("frame", "pass", ...).
    """
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    if os.environ.get("EDGE_PROGRESS", "1") == "0":
        yield from items
        return
    try:
        from tqdm import tqdm
    except ImportError:
        tqdm = None
    if tqdm is not None:
        yield from tqdm(items, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)
        return
    start = last = time.monotonic()
    for count, item in enumerate(items, 1):
        yield item
        now = time.monotonic()
        if now - last >= 2.0 or count == total:
            last = now
            rate = count / max(now - start, 1e-9)
            of = f"/{total}" if total else ""
            print(f"{desc}: {count}{of} {unit}s ({rate:.1f}/s)", file=sys.stderr, flush=True)


def step(text: str) -> float:
    """Print a stage heading ``== text``; return its start time (``time.perf_counter``)."""
    print(f"\n== {text}", flush=True)
    return time.perf_counter()


def done(t0: float, what: str = "") -> None:
    """Close the stage started at ``t0``: ``what`` and the seconds it took."""
    print(f"   {what}({time.perf_counter() - t0:.1f} s)", flush=True)
