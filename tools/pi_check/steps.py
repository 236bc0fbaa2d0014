"""Progress of ``make pi-check``: one line per step with its elapsed time, and its one error line."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager

START = time.perf_counter()


class PiCheckError(Exception):
    """A failure that ends the check; the message names what to do."""


def elapsed() -> str:
    """Time since the check started, as ``[mm:ss]``."""
    s = int(time.perf_counter() - START)
    return f"[{s // 60:02d}:{s % 60:02d}]"


def say(text: str) -> None:
    """One progress line, stamped with the elapsed time."""
    print(f"{elapsed()} {text}", flush=True)


@contextmanager
def step(title: str, timings: dict | None = None):
    """A step: its title, then ``done`` (or ``failed``) with its seconds.

    ``timings`` (when given) gets ``title -> seconds``.  Inside, ``yield`` gives a
    list the step may append its outcome to (printed after ``done``).
    """
    say(f"{title} ...")
    t0 = time.perf_counter()
    outcome: list[str] = []
    try:
        yield outcome
    except BaseException:
        say(f"{title}: failed after {time.perf_counter() - t0:.1f} s")
        raise
    seconds = time.perf_counter() - t0
    if timings is not None:
        timings[title] = round(seconds, 1)
    say(f"{title}: {'; '.join(outcome) + ', ' if outcome else ''}done in {seconds:.1f} s")


def one_line(message: str, limit: int = 400) -> str:
    """``message`` on one line (its lines joined by ``; ``), at most ``limit`` characters."""
    text = "; ".join(part.strip() for part in str(message).splitlines() if part.strip())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def fail(message: str) -> int:
    """Print the error line; the exit status."""
    print(f"pi-check: error: {one_line(message)}", file=sys.stderr, flush=True)
    return 1
