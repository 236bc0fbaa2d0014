"""``edge describe``: dense descriptors of images, counted and optionally saved."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = """\
Compute a method's dense descriptors for each IMAGE (resized to the pipeline's
208 x 117 thumbnail) and print how many descriptors of which dimension each
gives.  --save DIR writes each image's descriptors as DIR/<image stem>.npy,
an (N, D) float32 array.

Space-time methods (st_gabor, st_gauss, hog3d, lw_color) need a window of
frames: the IMAGE list, in the order given, is then treated as one video
sequence, and each image is described as the centre of its window; where the
window runs past the sequence's ends it is filled as on a pass (the first or
last image repeated, or mirrored for st_gabor and st_gauss).
"""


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


def add_method_args(parser: argparse.ArgumentParser) -> None:
    """--method and --param, shared by the commands that compute descriptors."""
    parser.add_argument("--method", required=True,
                        help="descriptor method: sf_gabor, dsift, st_gabor, st_gauss, hog3d, lw_color")
    parser.add_argument("--param", action="append", metavar="KEY=VALUE",
                        help="descriptor parameter (repeatable), e.g. --param step=3 (the grid's "
                        "spacing, also called stride); an unknown name lists the method's parameters")


def register(subparsers) -> None:
    p = subparsers.add_parser("describe", help="compute dense descriptors of images",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_method_args(p)
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (JPEG, PNG, ...)")
    p.add_argument("--save", type=Path, metavar="DIR", help="write <stem>.npy descriptors into DIR")
    p.add_argument("--engine", choices=("reference", "graph"), default="reference",
                   help="NumPy reference describe (default) or the method's ONNX graph")
    p.set_defaults(func=run)


def _read(path: Path):
    import cv2

    from edge.errors import InputDataError
    from edge.frames import to_thumbnail

    if not path.is_file():
        raise InputDataError(f"image {path} not found" + (" (it is a directory)" if path.is_dir() else ""))
    if path.stat().st_size == 0:
        raise InputDataError(f"image {path} is empty (0 bytes); give a JPEG or PNG file")
    try:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    except cv2.error:
        bgr = None
    if bgr is None:
        raise InputDataError(f"image {path} cannot be decoded; give a JPEG or PNG file")
    return to_thumbnail(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def _save_npy(path: Path, array) -> None:
    """``np.save`` to ``path`` atomically; an OSError names ``path`` (a full disk included)."""
    import io

    import numpy as np

    from edge.atomic import atomic_open

    buf = io.BytesIO()
    np.save(buf, array)  # in memory: NumPy's own file writes report a short write without errno
    try:
        with atomic_open(path, "wb") as fh:
            fh.write(buf.getbuffer())
    except OSError as exc:
        if exc.filename is None and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise


def run(args) -> int:
    import numpy as np

    from edge.descriptors.temporal import window_indices
    from edge.errors import ConfigError
    from edge.descriptors import canonical_method, temporal_pad_for
    from edge.vocab.train import describer

    check_output("--save", args.save, folder=True)
    method = canonical_method(args.method)
    stems = [Path(p).stem for p in args.images]
    if args.save and len(set(stems)) != len(stems):
        raise ConfigError("--save writes <stem>.npy per image, but image names repeat: "
                          f"{sorted({s for s in stems if stems.count(s) > 1})}; rename them")
    describe, window = describer(method, parse_params(args.param), args.engine)
    pad = temporal_pad_for(method)
    thumbs = np.stack([_read(Path(p)) for p in args.images])
    if args.save:
        args.save.mkdir(parents=True, exist_ok=True)
    for i, (path, stem) in enumerate(zip(args.images, stems, strict=True)):
        d = np.asarray(describe(thumbs[window_indices(len(thumbs), i, window, pad)]), np.float32)
        line = f"{path}: {d.shape[0]} descriptors x {d.shape[1]}"
        if args.save:
            out = args.save / f"{stem}.npy"
            _save_npy(out, d)
            line += f" -> {out}"
        print(line)
    return 0
