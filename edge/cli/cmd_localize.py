"""``edge localize``: live localization from a camera against the site's index."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from edge.queries import QUERIES as QUERY_CHOICES

HELP = """\
Localize every frame of --camera against the index: one JSON line per frame
on standard output ({"frame", "t_mono", "route", "position_m",
"uncertainty_m", "converged", "confidence", "match_route",
"match_position_m", "score", "latency_s"}), and on a local UNIX socket for
other programs on the wearable (--socket; mode 0660, peers of other users
are refused by their SO_PEERCRED credentials; a client may send {"ask":
"where"} for an answer).  --speak announces "corridor 3, 21 metres" through
espeak-ng by a policy (a fresh fix, a new route, every 10 metres walked;
"not sure where you are" after 10 s without a fix; faults in their own
words), configurable with --config FILE (docs/SPEECH.md); --http ADDR:PORT
serves the wearer's helper page with a token (docs/SERVE.md).

--camera accepts /dev/videoN (V4L2), a video file, a folder of images, a
recorded .pass, or synthetic:ROUTE[:PNN][:seed=N] (a walk of the synthetic
world).  Under systemd the socket defaults to $RUNTIME_DIRECTORY/localize.sock.

--query chooses how the index is searched each frame:
  exact      every row scored exactly (any model; the default: what the
             paper measures, and the answer the fast queries approximate)
  projected  compact projections of every row, the exact score of the 100 best
             (HA and the fast --cells model: chi2; VLAD: Hellinger; not LW_COLOR)
  windowed   the projected query on the temporal filter's window only, with a
             full search every 8 frames and whenever the filter is lost (needs
             the filter: not with --no-filter); the wearable's service uses it
projected and windowed fit a projection of the index at start (about a second
of one core per 10,000 frames on a workstation, several times that on a Pi).
The fast path end to end: 'edge vocab cells', 'edge graph build --cells',
'edge index add', then --query windowed.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("localize", help="live localization from a camera",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--camera", required=True, metavar="SPEC",
                   help="/dev/video0, a video file, an image folder, a .pass, or synthetic:ROUTE")
    p.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    p.add_argument("--model", required=True, type=Path, metavar="MODEL", help="the index's encoder graph")
    p.add_argument("--route", help="search only this route (default: which route am I on?)")
    p.add_argument("--no-filter", action="store_true", help="single-frame estimates (the paper's protocol)")
    p.add_argument("--query", choices=QUERY_CHOICES, default="exact",
                   help="how the index is searched: exact (default), projected or windowed "
                        "(HA and VLAD models; see above)")
    p.add_argument("--socket", type=Path, metavar="PATH",
                   help="publish JSON lines on this UNIX socket (default under systemd: "
                        "$RUNTIME_DIRECTORY/localize.sock)")
    p.add_argument("--socket-group", metavar="GROUP", help="group that may read the socket")
    p.add_argument("--speak", action="store_true", help="spoken announcements through espeak-ng")
    p.add_argument("--announce-interval", type=float, default=None, metavar="SECONDS",
                   help="least time between position announcements (overrides [speech] min_gap_s, "
                        "default 6)")
    p.add_argument("--voice", default=None, help="espeak-ng voice (overrides [speech] voice, default en)")
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="TOML of [speech], [earcons], [mute], [button] and [http] (docs/SPEECH.md)")
    p.add_argument("--http", metavar="ADDR:PORT",
                   help="serve the wearer's helper page (route, metres, certainty, what was said, "
                        "faults) on ADDR:PORT with a token (docs/SERVE.md)")
    p.add_argument("--fps", type=float, default=15.0, help="frame rate of image folders and synthetic walks")
    p.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    p.add_argument("--realtime", action="store_true",
                   help="play video files and image folders at their own pace (default: as fast as possible)")
    p.add_argument("--quiet", action="store_true", help="no JSON lines on standard output")
    p.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    p.add_argument("--record", type=Path, metavar="DIR",
                   help="keep this walk as a pass without a wheel (thumbnails, times, every "
                        "estimate) in DIR/W<date>_<time>.pass, or in DIR itself when it ends in "
                        ".pass; 'edge site grow' adds it to the site later (docs/SITE.md)")
    p.set_defaults(func=run)


def run(args) -> int:
    from edge.errors import EdgeError
    from edge.localize.broadcast import EstimateServer
    from edge.localize.live import StopFlag, run_live
    from edge.localize.pipeline import Localizer
    from edge.localize.sources import open_source
    from edge.localize.speech import open_voice

    check_localize_options(args)
    # speech first, so that a damaged index or a missing camera is said as what it is
    voice = open_voice(args.config, speak=args.speak, http=args.http, voice=args.voice,
                       min_gap_s=args.announce_interval, log=sys.stderr) \
        if args.speak or args.http or args.config else None
    try:
        source = open_source(args.camera, fps=args.fps, pace=args.realtime)
        localizer = Localizer.from_index(args.index, args.model, route=args.route,
                                         use_filter=not args.no_filter, threads=args.threads,
                                         query=args.query)
        if voice is not None:
            source = voice.attach(args.index, localizer, source)
    except EdgeError as exc:
        if voice is not None:
            voice.failed(exc)
            voice.close()
        raise
    socket_path = args.socket
    if socket_path is None and os.environ.get("RUNTIME_DIRECTORY"):
        socket_path = Path(os.environ["RUNTIME_DIRECTORY"].split(":")[0]) / "localize.sock"
    announcer = voice
    server = EstimateServer(socket_path, group=args.socket_group,
                            on_request=voice.answer if voice is not None else None) \
        if socket_path else None
    walk = _walk_recorder(args) if getattr(args, "record", None) else None
    stop = StopFlag().install()
    try:
        n = run_live(source, localizer, out=None if args.quiet else sys.stdout, server=server,
                     announcer=announcer, max_frames=args.max_frames, should_stop=lambda: stop.stop,
                     log=sys.stderr, on_frame=walk.add_frame if walk is not None else None,
                     on_estimate=walk.add_estimate if walk is not None else None)
    except BaseException:
        if walk is not None:
            walk.abandon()
            print(f"edge localize: the walk so far is kept in {walk.path} "
                  f"('edge pass recover {walk.path}' finalises it)", file=sys.stderr)
        raise
    else:
        if walk is not None:
            kept = walk.close()
            print(f"edge localize: walk of {len(walk)} frames recorded in {kept}"
                  if kept else "edge localize: no frames, no walk recorded", file=sys.stderr)
    finally:
        stop.restore()
        if server is not None:
            server.close()
        if announcer is not None:
            announcer.close()
    print(f"edge localize: {n} frames localized, query {localizer.query}"
          + _searches(localizer.matcher), file=sys.stderr)
    return 0


def _walk_recorder(args):
    """The :class:`~edge.localize.record.WalkRecorder` of ``--record``, named after the index's site."""
    from edge.index.store import open_index
    from edge.localize.record import WalkRecorder

    with open_index(args.index) as ix:
        sites = sorted({r["site"] for r in ix.routes() if r["site"]})
    return WalkRecorder(args.record, site=sites[0] if len(sites) == 1 else None,
                        index=args.index.resolve(), model=args.model.resolve(), fps=args.fps)


def check_localize_options(args) -> None:
    """ConfigError for a count or rate that cannot be meant (shared with ``edge replay``)."""
    from edge.cli.options import check_count, check_number

    check_count("--threads", args.threads, 1, "onnxruntime threads, e.g. --threads 1")
    check_number("--fps", getattr(args, "fps", None), advice="frames per second, e.g. --fps 15")
    check_count("--max-frames", getattr(args, "max_frames", None), 1, "leave it out for no limit")
    check_number("--announce-interval", getattr(args, "announce_interval", None), strict=False,
                 advice="seconds between announcements, e.g. --announce-interval 8")


def _searches(matcher) -> str:
    """`` (F of N searched in full)`` for a windowed matcher, else ``""``."""
    full, window = getattr(matcher, "full_searches", None), getattr(matcher, "window_searches", None)
    if full is None or window is None:
        return ""
    return f" ({full} of {full + window} searched in full)"
