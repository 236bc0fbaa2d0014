"""``edge doctor``: report the cameras, GPIO, I2C, serial ports, clock and disk this machine offers."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "doctor",
        help="what this machine offers the runtime (cameras, GPIO, I2C, serial, NTP, disk)",
        description="Probe, without opening any device, for V4L2 cameras, GPIO chips, I2C buses, "
        "serial ports and kernel rotary encoders; report whether the clock is NTP-synchronised "
        "(adjtimex) and its error bound, the onnxruntime version and providers, the Python "
        "version, and the free disk where passes are stored.  Hardware that is absent is "
        "reported as 'none found'.",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--passes", type=Path, default=None, metavar="DIR",
                   help="where passes are stored (default: $EDGE_PASSES or /var/lib/edge/passes)")
    p.add_argument("--root", type=Path, default=Path("/"), help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def run(args) -> int:
    from edge.doctor import probe, report

    info = probe(args.root, args.passes)
    if args.json:
        print(json.dumps(info, indent=2, sort_keys=True))
    else:
        print(report(info))
    return 0
