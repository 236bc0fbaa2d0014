"""``edge pass``: inspect, check, recover and export recorded passes."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RECOVER_HELP = """\
Finalise a pass whose recording was interrupted (process killed, power cut),
or repair a complete pass that does not validate.

Every committed frame whose index row and bytes are intact is kept; the
uncommitted tail of the data files is cut off; ground truth is derived from
the wheel log and the pass is marked complete (meta recovered = true, or
repaired = true for a complete pass).  A damaged write-ahead log
(pass.sqlite-wal) or database is salvaged page by page instead of being
dropped.  Frames whose bytes are missing or fail their CRC are lost and
listed (meta lost_frames); the others are renumbered in order.

Nothing is changed before the new pass.sqlite is built and verified; every
file that changes is first copied beside it as NAME.orig (.orig.1, ... if
that exists), and the cut-off tail of a data file as NAME.tail.orig
(`cat frames.mjpeg.tail.orig >> frames.mjpeg` puts it back).  Delete the
copies once you are satisfied.  Running it again on a sound pass changes
nothing.

Exit status: 0  every committed frame is intact (recovered, or already complete);
             3  recovered or repaired only in part: damage was found, and the
                report names what was lost (frames, bytes) and what was kept;
             1  nothing usable could be recovered (edge: error: ...); no file
                was changed.
"""

EXPORT_HELP = """\
Write the pass in the RSM dataset's layout under DIR:
C<c>/videos/<p>/frames_resized_w208p/00001.jpg ... (208 x 117 JPEG) and
ground_truth_C<c>_P<p>.csv (header Filename,position; centimetres, 2 decimals).
<c> and <p> default to the numbers in the pass's route ("C2") and pass id ("C2_P05").
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("pass", help="inspect, validate, recover and export passes",
                              description="Recorded passes (directories '<name>.pass').")
    sub = p.add_subparsers(dest="pass_command", metavar="COMMAND", required=True)

    i = sub.add_parser("info", help="metadata, frames, duration, length, fps, completeness",
                       description="Print a pass's metadata and a summary of its contents.")
    i.add_argument("path", type=Path, metavar="PASS")
    i.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    i.set_defaults(func=run_info)

    v = sub.add_parser("validate", help="check integrity; exit 1 on any problem",
                       description="Check a pass: SQLite integrity_check, complete, frame "
                       "count, monotonic timestamps, every frame's CRC and decoding, "
                       "thumbnails, and ground truth present (and equal to the wheel log's "
                       "when it came from the wheel).")
    v.add_argument("path", type=Path, metavar="PASS")
    v.set_defaults(func=run_validate)

    r = sub.add_parser("recover", help="finalise an interrupted or repair a damaged pass "
                       "(exit 3: in part)",
                       description=RECOVER_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("path", type=Path, metavar="PASS")
    r.set_defaults(func=run_recover)

    e = sub.add_parser("export", help="write the pass in the RSM dataset's layout",
                       description=EXPORT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("path", type=Path, metavar="PASS")
    e.add_argument("--out", type=Path, required=True, metavar="DIR", help="dataset root to write into")
    e.add_argument("--corridor", type=int, metavar="C", help="corridor number (default: from route)")
    e.add_argument("--pass", dest="pass_no", type=int, metavar="P",
                   help="pass number (default: from pass id)")
    e.add_argument("--quality", type=int, default=95,
                   help="JPEG quality of re-encoded thumbnails (default 95)")
    e.set_defaults(func=run_export)


def summary(reader) -> dict:
    """Frames, duration (s), length (metres covered), measured fps, completeness of a pass."""
    import numpy as np

    from edge.errors import PassError

    t = reader.times()
    n = len(reader)
    duration = float(t[-1] - t[0]) if n > 1 else 0.0
    try:
        pos = reader.positions()
        length = float(np.max(pos) - np.min(pos)) if n else 0.0
    except PassError:
        if reader.complete and reader.meta.get("gt_source") in ("wheel", "given"):
            raise  # it has ground truth, which is damaged: not "no length"
        length = None
    return {
        "path": str(reader.path), "frames": n, "duration_s": duration,
        "length": length, "position_unit": reader.meta.get("position_unit", "m"),
        "fps_measured": (n - 1) / duration if duration > 0 else None,
        "complete": reader.complete, "wheel_samples": int(reader.wheel()[0].size),
    }


def run_info(args) -> int:
    from edge.passes import open_pass

    with open_pass(args.path) as reader:
        s = summary(reader)
        if args.json:
            print(json.dumps({"summary": s, "meta": reader.meta}, indent=2))
            return 0
        unit = s["position_unit"]
        print(f"pass      {s['path']}")
        print(f"complete  {'yes' if s['complete'] else 'NO (interrupted; run edge pass recover)'}")
        print(f"frames    {s['frames']}")
        print(f"duration  {s['duration_s']:.2f} s")
        fps = s["fps_measured"]
        print(f"fps       {fps:.2f} measured" if fps else "fps       -")
        length = s["length"]
        print(f"length    {length:.2f} {unit}" if length is not None else "length    - (no ground truth)")
        print(f"wheel     {s['wheel_samples']} samples")
        print("meta")
        for key in sorted(reader.meta):
            print(f"  {key:<20} {json.dumps(reader.meta[key])}")
    return 0


def run_validate(args) -> int:
    import sys

    from edge.passes.validate import validate_pass

    problems = validate_pass(args.path, progress_desc="validate")
    if not problems:
        print(f"{args.path}: ok")
        return 0
    for problem in problems:
        print(f"edge: problem: {problem}", file=sys.stderr)
    print(f"edge: error: {args.path}: {len(problems)} problem(s) found", file=sys.stderr)
    return 1


def run_recover(args) -> int:
    import sys

    from edge.passes.recover import frame_ranges, recover_pass

    report = recover_pass(args.path)
    print(f"{args.path}: {report['status']}: {report['frames']} frames, "
          f"ground truth from {report['gt_source']}, "
          f"{report['truncated_bytes']} uncommitted bytes cut, "
          f"{report['dropped_frames']} frames lost"
          + (f", {report['frames_without_rows']} more whose index rows are lost"
             if report["exit_status"] and report["frames_without_rows"] else ""))
    for line in report["notes"]:
        print(f"  note: {line}")
    if report["lost_frames"]:
        print(f"  lost frames (original indices): {frame_ranges(report['lost_frames'])}")
    if report["kept_files"]:
        print(f"  originals kept in {args.path}: {', '.join(report['kept_files'])}")
    for line in report["damage"]:
        print(f"edge: damage: {line}", file=sys.stderr)
    if report["exit_status"]:
        print(f"edge: warning: {args.path} was recovered only in part "
              f"(exit status {report['exit_status']})", file=sys.stderr)
    return report["exit_status"]


def run_export(args) -> int:
    from edge.passes import open_pass
    from edge.passes.export import export_rsm

    with open_pass(args.path) as reader:
        csv = export_rsm(reader, args.out, args.corridor, args.pass_no, quality=args.quality)
        print(f"wrote {len(reader)} frames and {csv}")
    return 0
