"""``edge import``: turn real datasets (RSM, image sequences, videos) into passes."""

from __future__ import annotations

import argparse
from pathlib import Path

RSM_HELP = """\
Import passes of the RSM dataset.  ROOT holds C<c>/videos/<p>/frames_resized_w208p/*.jpg
and ground_truth_C<c>_P<p>.csv (at ROOT or in ROOT/C<c>/; header Filename,position,
centimetres).  Each pass becomes DIR/C<c>/C<c>_P<pp>.pass with positions in metres.
RSM has no per-frame times: they are synthesized as frame index / --fps.
"""

SEQUENCE_HELP = """\
Import one traversal given as a folder of images (natural file-name order).
Ground truth is a frame correspondence: by default the identity (image k of
every traversal shows the same place; positions in frames), or a CSV
Filename,position with one row per image (--correspondences, --unit).
"""

VIDEO_HELP = """\
Import a video file with a CSV of one row per frame and columns [frame,][t,][position]
(t in seconds, position in metres).  Without a position column, ground truth
comes from a wheel log CSV t,ticks (--wheel) and --metres-per-tick.
"""


STRICT_HELP = ("refuse ground truth that goes backwards (positions or wheel ticks that "
               "decrease); without it such input is imported with a warning")


def register(subparsers) -> None:
    p = subparsers.add_parser("import", help="import RSM, image sequences or videos as passes",
                              description="Convert real datasets into passes.")
    sub = p.add_subparsers(dest="import_command", metavar="FORMAT", required=True)
    raw = argparse.RawDescriptionHelpFormatter

    r = sub.add_parser("rsm", help="the RSM dataset's layout", description=RSM_HELP,
                       formatter_class=raw)
    r.add_argument("root", type=Path, metavar="ROOT")
    r.add_argument("--corridor", type=int, metavar="C", help="only this corridor")
    r.add_argument("--pass", dest="pass_no", type=int, metavar="P", help="only this pass")
    r.add_argument("--fps", type=float, default=30.0, help="nominal frame rate (default 30)")
    r.add_argument("--device-profile", help="meta device_profile (e.g. handheld, headworn)")
    r.add_argument("--out", type=Path, required=True, metavar="DIR")
    r.add_argument("--strict", action="store_true", help=STRICT_HELP)
    r.set_defaults(func=run_rsm)

    s = sub.add_parser("sequence", help="a folder of images with frame correspondences",
                       description=SEQUENCE_HELP, formatter_class=raw)
    s.add_argument("folder", type=Path, metavar="FOLDER")
    s.add_argument("--correspondences", type=Path, metavar="CSV",
                   help="Filename,position CSV (default: identity)")
    s.add_argument("--unit", choices=("frame", "m"), default="frame",
                   help="unit of the CSV's positions (default frame)")
    s.add_argument("--fps", type=float, default=30.0, help="nominal frame rate (default 30)")
    s.add_argument("--site")
    s.add_argument("--route", help="route name (default: the folder's parent's name)")
    s.add_argument("--pass-id", help="pass id (default: the folder's name)")
    s.add_argument("--out", type=Path, required=True, metavar="DIR")
    s.add_argument("--strict", action="store_true", help=STRICT_HELP)
    s.set_defaults(func=run_sequence)

    v = sub.add_parser("video", help="a video file with a per-frame CSV", description=VIDEO_HELP,
                       formatter_class=raw)
    v.add_argument("video", type=Path, metavar="VIDEO")
    v.add_argument("--csv", type=Path, required=True, help="per-frame CSV [frame,][t,][position]")
    v.add_argument("--wheel", type=Path, metavar="CSV", help="wheel log t,ticks")
    v.add_argument("--metres-per-tick", type=float, help="wheel calibration")
    v.add_argument("--site")
    v.add_argument("--route")
    v.add_argument("--pass-id", help="pass id (default: the video's file stem)")
    v.add_argument("--quality", type=int, default=90, help="JPEG quality of stored frames (default 90)")
    v.add_argument("--out", type=Path, required=True, metavar="DIR")
    v.add_argument("--strict", action="store_true", help=STRICT_HELP)
    v.set_defaults(func=run_video)


def _check_out(args) -> None:
    from edge.cli.options import check_output

    check_output("--out", args.out, folder=True)


def _done(paths) -> int:
    for path in paths:
        print(path)
    return 0


def run_rsm(args) -> int:
    from edge.importers import import_rsm

    _check_out(args)
    return _done(import_rsm(args.root, args.out, corridor=args.corridor, pass_no=args.pass_no,
                            fps=args.fps, device_profile=args.device_profile,
                            strict=args.strict))


def run_sequence(args) -> int:
    from edge.importers import import_sequence

    _check_out(args)
    return _done([import_sequence(args.folder, args.out, correspondences=args.correspondences,
                                  unit=args.unit, fps=args.fps, site=args.site, route=args.route,
                                  pass_id=args.pass_id, strict=args.strict)])


def run_video(args) -> int:
    from edge.importers import import_video

    _check_out(args)
    return _done([import_video(args.video, args.csv, args.out, wheel=args.wheel,
                               metres_per_tick=args.metres_per_tick, site=args.site,
                               route=args.route, pass_id=args.pass_id,
                               jpeg_quality=args.quality, strict=args.strict)])
