"""Options shared by the commands: descriptor parameters, counts, numbers, outputs, passes.

Each helper checks a user's value before any work starts and raises an
:class:`~edge.errors.EdgeError` (or the matching :class:`OSError`) naming the
option, the value and what to do; the error boundary
(:mod:`edge.cli.boundary`) prints it as ``edge: error: ...``.  Cheap to
import: nothing heavy at module level.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def parse_params(items: list[str] | None) -> dict:
    """``["step=3", "smooth=1.2", "name=x"]`` -> ``{"step": 3, "smooth": 1.2, "name": "x"}``.

    Values are read as JSON where they parse (numbers, true/false/null, lists),
    otherwise kept as strings.
    """
    from edge.errors import ConfigError

    params = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"descriptor parameter {item!r} is not KEY=VALUE (e.g. --param step=3)")
        if key.strip() in params:
            raise ConfigError(f"descriptor parameter {key.strip()!r} is given twice (--param {item})")
        try:
            params[key.strip()] = json.loads(value)
        except ValueError:
            params[key.strip()] = value
    return params


def check_count(option: str, value: int | None, minimum: int = 1, advice: str = "") -> None:
    """ConfigError unless the integer option ``value`` is ``None`` or at least ``minimum``.

    Shared by the commands: counts (frames, words, workers, threads) are
    positive, seeds and indices not negative.
    """
    from edge.errors import ConfigError

    if value is not None and value < minimum:
        want = "a positive number" if minimum == 1 else f"{minimum} or more"
        raise ConfigError(f"{option} {value}: give {want}" + (f" ({advice})" if advice else ""))


def check_number(option: str, value: float | None, minimum: float = 0.0, *, strict: bool = True,
                 advice: str = "") -> None:
    """ConfigError unless the number option ``value`` is ``None`` or finite and above ``minimum``
    (or equal to it, with ``strict=False``)."""
    import math

    from edge.errors import ConfigError

    if value is None:
        return
    ok = math.isfinite(value) and (value > minimum if strict else value >= minimum)
    if not ok:
        bound = f"above {minimum:g}" if strict else f"{minimum:g} or more"
        raise ConfigError(f"{option} {value:g}: give a finite number {bound}"
                          + (f" ({advice})" if advice else ""))


def check_output(option: str, path: Path | None, folder: bool = False) -> None:
    """Refuse an output path that cannot be written, before any work is done.

    The nearest existing folder of ``path`` (of its parent, unless ``folder``
    says ``path`` is an output folder) must be a directory, not a file, that
    this user may write to, and a file output must not be a directory.
    Raises the matching :class:`OSError` (``ENOTDIR``, ``EACCES``,
    ``EISDIR``) naming ``path``, which the CLI reports as ``edge: error:
    <path>: ...``.
    """
    import errno
    import os

    if path is None:
        return
    path = Path(path)
    if not folder and path.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"{option} names a directory; give a file name",
                                str(path))
    parent = path if folder else path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"{parent} is a file, not a directory "
                                 f"({option})", str(path))
    if parent.is_dir() and not os.access(parent, os.W_OK | os.X_OK):
        try:
            read_only = bool(os.statvfs(parent).f_flag & os.ST_RDONLY)
        except OSError:
            read_only = False
        if read_only:
            raise OSError(errno.EROFS, f"the folder {parent} is on a read-only filesystem "
                          f"({option})", str(path))
        raise PermissionError(errno.EACCES, f"the folder {parent} is not writable ({option})",
                              str(path))


def add_batch_args(parser: argparse.ArgumentParser, work: str, note: str = "") -> None:
    """``--jobs`` and ``--scheduler`` of a command whose ``work`` runs on :mod:`edge.batch`.

    ``work`` says what the workers do ("encode the passes"); ``note`` what
    they must see or what stays in this process.
    """
    parser.add_argument("--jobs", type=int, default=1,
                        help=f"local Dask workers that {work}, one thread each (default 1: in "
                             "this process)" + (f"; {note}" if note else ""))
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                        help=f"{work} on an existing Dask cluster's workers (default: "
                             "$EDGE_DASK_SCHEDULER; none: --jobs local workers)")


def add_method_args(parser: argparse.ArgumentParser) -> None:
    """--method and --param, shared by the commands that compute descriptors."""
    parser.add_argument("--method", required=True,
                        help="descriptor method: sf_gabor, dsift, st_gabor, st_gauss, hog3d, lw_color")
    parser.add_argument("--param", action="append", metavar="KEY=VALUE",
                        help="descriptor parameter (repeatable), e.g. --param step=3 (the grid's "
                        "spacing, also called stride); an unknown name lists the method's parameters")


def expand_passes(paths: list[Path]) -> list[Path]:
    """Pass directories as given, folders expanded to the passes under them (sorted).

    Raises :class:`~edge.errors.PassError` naming a path that does not exist or
    is neither a pass nor a folder holding passes.
    """
    from edge.errors import PassError
    from edge.passes import find_passes

    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise PassError(f"pass {p} does not exist")
        found = find_passes(p) if p.is_dir() else []
        if not found:
            raise PassError(f"{p} is neither a pass nor a folder holding passes (*.pass directories)")
        out += found
    return out
