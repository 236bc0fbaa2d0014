"""``edge describe``: dense descriptors of images, counted and optionally saved."""

from __future__ import annotations

import argparse
from pathlib import Path

from edge.cli.options import add_method_args, check_output, parse_params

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
    from edge.errors import InputDataError
    from edge.frames import read_rgb, to_thumbnail

    if not path.is_file():
        raise InputDataError(f"image {path} not found" + (" (it is a directory)" if path.is_dir() else ""))
    if path.stat().st_size == 0:
        raise InputDataError(f"image {path} is empty (0 bytes); give a JPEG or PNG file")
    rgb = read_rgb(path)
    if rgb is None:
        raise InputDataError(f"image {path} cannot be decoded; give a JPEG or PNG file")
    return to_thumbnail(rgb)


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

    from edge.descriptors import canonical_method, temporal_pad_for
    from edge.descriptors.temporal import window_indices
    from edge.errors import ConfigError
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
