"""``edge serve``: the wearer's helper page for a localizer that is already running."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = """\
Serve one small page (and a JSON + server-sent-events API) on --http
ADDR:PORT showing what a running 'edge localize --socket PATH' says: the
route and metres on a strip of the corridor, the certainty, the last
answer, faults.  A random token (or --token, or $EDGE_HTTP_TOKEN) is
required on every request; the page's whole address is printed at start.
The same page is part of 'edge localize --http' and, for the surveyor,
'edge record --http' (docs/SERVE.md).
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("serve", help="the live page on the phone (for a running localizer)",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--http", required=True, metavar="ADDR:PORT",
                   help="where to listen, e.g. 127.0.0.1:8080 (0.0.0.0:8080 for every interface)")
    p.add_argument("--socket", required=True, type=Path, metavar="PATH",
                   help="the localizer's UNIX socket (edge localize --socket PATH)")
    p.add_argument("--index", type=Path, metavar="FILE",
                   help="the site's index, for the routes' spoken names and lengths")
    p.add_argument("--token", default=None,
                   help="the page's token, 16 characters or more (default: $EDGE_HTTP_TOKEN, else random)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this many seconds")
    p.set_defaults(func=run)


def run(args) -> int:
    import os
    import time

    from edge.cli.options import check_number
    from edge.serve.follow import SocketFollower
    from edge.serve.run import wearer_page

    check_number("--seconds", args.seconds, advice="how long to serve, e.g. --seconds 3600")
    names, lengths = _routes(args.index) if args.index else ({}, {})
    token = args.token or os.environ.get("EDGE_HTTP_TOKEN") or None
    follower = SocketFollower(args.socket)   # before the page: no localizer, no page
    with wearer_page(args.http, token, names, lengths, ask=follower.ask, command="serve") as panel:
        follower.start(panel)
        deadline = None if args.seconds is None else time.monotonic() + args.seconds
        try:
            while not follower.ended.is_set() and (deadline is None or time.monotonic() < deadline):
                follower.ended.wait(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            follower.close()
    print(f"edge serve: {follower.lines} estimates shown", file=sys.stderr)
    return 0


def _routes(index: Path) -> tuple[dict, dict]:
    from edge.index.store import open_index

    with open_index(index) as ix:
        routes = ix.routes()
    names = {r["route"]: r["spoken_name"] for r in routes}
    lengths = {r["route"]: r.get("length_m") for r in routes if r.get("length_m")}
    return names, lengths
