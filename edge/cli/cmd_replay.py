"""``edge replay``: replay a recorded pass through the live pipeline and report its error."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from edge.cli.cmd_localize import QUERY_CHOICES

HELP = """\
Replay PASS frame by frame through exactly the pipeline 'edge localize' runs
(stream encoder -> index query -> temporal filter), as fast as possible or
with --realtime at the recording's pace, and compare each estimate with the
pass's ground truth: mean, median and 90th-percentile error (metres, frames
on the right route), share of frames within 1 m, route accuracy and frames
per second.  --no-filter reproduces the paper's single-frame protocol (the
estimate is the best match's position).  The model's vocabulary must not
have been trained on PASS (leave-one-journey-out); if the index holds PASS
itself, its frames are left out of the search.

--query chooses how the index is searched: exact (the default: every row
scored exactly, the paper's protocol), projected or windowed (the fast
queries of HA and VLAD models, as 'edge localize --query'; windowed needs the
filter).  The summary names the query and, for windowed, the share of frames
searched in full.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("replay", help="replay a recorded pass and measure localization error",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pass_path", metavar="PASS", type=Path, help="the recorded pass (.pass directory)")
    p.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    p.add_argument("--model", required=True, type=Path, metavar="MODEL", help="the index's encoder graph")
    p.add_argument("--realtime", action="store_true", help="replay at the recording's frame rate")
    p.add_argument("--no-filter", action="store_true", help="single-frame estimates (the paper's protocol)")
    p.add_argument("--route", help="search only this route (default: all routes in the index)")
    p.add_argument("--query", choices=QUERY_CHOICES, default="exact",
                   help="how the index is searched: exact (default, the paper's protocol), "
                        "projected or windowed (HA and VLAD models)")
    p.add_argument("--plot", type=Path, metavar="PNG", help="write estimated vs true position to PNG")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    scale = p.add_mutually_exclusive_group()
    scale.add_argument("--metres-per-frame", type=float, metavar="X", default=None,
                       help="a PASS with ground truth in frames: X metres between frames (default: "
                            "as the index placed its route's passes)")
    scale.add_argument("--route-length", type=float, metavar="L", default=None,
                       help="a PASS with ground truth in frames: its last frame at L metres")
    p.set_defaults(func=run)


def run(args) -> int:
    from edge.cli.cmd_localize import check_localize_options
    from edge.cli.options import check_output
    from edge.replay import format_table, plot_replays, replay

    check_localize_options(args)
    check_output("--plot", args.plot)
    from edge.index.build import check_scale

    check_scale(args.metres_per_frame, args.route_length)
    result = replay(args.pass_path, args.index, args.model, use_filter=not args.no_filter,
                    realtime=args.realtime, route=args.route, threads=args.threads,
                    query=args.query, metres_per_frame=args.metres_per_frame,
                    route_length=args.route_length)
    if args.json:
        print(json.dumps(result.summary))
    else:
        s = result.summary
        searched = f", {s['full_search_share']:.0%} searched in full" if s["query"] == "windowed" else ""
        print(f"replay of {result.pass_id} (route {result.route}), {s['frames']} frames, "
              f"query {s['query']}{searched}"
              + (" (its own frames left out of the index)" if result.excluded_self else ""))
        print(format_table([result]))
    if args.plot:
        print(f"plot: {plot_replays([result], args.plot)}")
    return 0
