"""``edge site``: grow the site's index from wearers' walks, list what was grown, undo it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

GROW_HELP = """\
Add wearers' walks (recorded by 'edge localize --record', no wheel) to the
site's index as reference passes for the conditions the survey never saw.
Each WALK is localized again against the surveyed passes only (never against
grown ones), forward and backward over the whole walk (smoothing), giving
every frame a route, a position and an uncertainty.  Only its confident,
consistent stretches are kept: one route, a walker's speed, at least
--min-frames frames over --min-length metres, and frames whose own best
matches agree with the placement (a walk of another corridor or of nothing
the site knows is refused, with the reason).  Each accepted stretch becomes
a pass '<walk>+<first frame>' with its provenance (the walk's fingerprint,
the model and surveyed passes that placed it, its confidence, when); all of
one walk's stretches are added in one transaction.  Surveyed passes are
never changed.  The live filter weighs grown passes below surveyed ones
(docs/SITE.md).  --dry-run places and judges without writing; --report DIR
writes each walk's decision and per-frame placement as JSON.
"""

STATUS_HELP = """\
List the index's surveyed passes and, for each grown pass, the walk it came
from, its frames, route, confidence, agreement, the model and number of
surveyed passes that placed it, and when it was grown (UTC).  --json prints
the same as JSON.
"""

SHRINK_HELP = """\
Remove grown passes exactly: those grown at or after --since DATE
(2026-12-17 or 2026-12-17T09:30, UTC), or named by --pass ID (a grown pass
'<walk>+<frame>' or the walk it came from, all its stretches).  Surveyed
passes are never removed; naming one is an error.  The index is checked
before anything is deleted, and all removals are one transaction: the index
is then as it was before those passes were grown.  --dry-run lists what
would go.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("site", help="grow the index from wearers' walks; status; shrink",
                              description="A site that learns from its wearers' walks (docs/SITE.md).")
    sub = p.add_subparsers(dest="site_command", metavar="SUBCOMMAND")
    g = sub.add_parser("grow", help="add wearers' walks to the index", description=GROW_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    g.add_argument("walks", nargs="+", type=Path, metavar="WALK",
                   help="walk passes (or folders of them) recorded by 'edge localize --record'")
    g.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    g.add_argument("--model", required=True, type=Path, metavar="MODEL", help="the index's encoder graph")
    g.add_argument("--dry-run", action="store_true", help="place and judge, write nothing to the index")
    g.add_argument("--report", type=Path, metavar="DIR", help="write each walk's decision as DIR/<walk>.json")
    g.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    g.add_argument("--min-confidence", type=float, metavar="P",
                   help="least smoothed confidence of a kept frame, 0..1 (default 0.6)")
    g.add_argument("--min-agreement", type=float, metavar="P",
                   help="least share of a stretch's frames whose own best match agrees with "
                        "it, 0..1 (default 0.5, within 1 m)")
    g.add_argument("--min-frames", type=int, metavar="N", help="least frames of a stretch (default 20)")
    g.add_argument("--min-length", type=float, metavar="M", help="least metres of a stretch (default 8)")
    g.set_defaults(func=run_grow)
    s = sub.add_parser("status", help="list surveyed and grown passes", description=STATUS_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.set_defaults(func=run_status)
    k = sub.add_parser("shrink", help="remove grown passes exactly", description=SHRINK_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    k.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    k.add_argument("--since", metavar="DATE", help="remove passes grown at or after DATE (UTC)")
    k.add_argument("--pass", dest="ids", action="append", default=[], metavar="ID",
                   help="remove this grown pass, or every stretch of this walk (repeatable)")
    k.add_argument("--dry-run", action="store_true", help="list what would be removed")
    k.set_defaults(func=run_shrink)


def _policy(args):
    from dataclasses import replace

    from edge.site.accept import AcceptPolicy

    policy = AcceptPolicy()
    given = {"min_confidence": args.min_confidence, "min_agreement": args.min_agreement,
             "min_frames": args.min_frames, "min_length_m": args.min_length}
    return replace(policy, **{k: v for k, v in given.items() if v is not None})


def run_grow(args) -> int:
    from edge.atomic import write_text
    from edge.cli.options import check_count, expand_passes
    from edge.site.grow import grow_site

    check_count("--threads", args.threads, 1, "onnxruntime threads, e.g. --threads 1")
    policy = _policy(args)
    walks = expand_passes(args.walks)
    results = grow_site(args.index, args.model, walks, policy, dry_run=args.dry_run,
                        threads=args.threads, log=sys.stderr)
    for r in results:
        added = r.status in ("grown", "would grow")
        for s in r.stretches:
            kept = s.accepted and added
            why = s.reason if kept or not s.accepted else r.reason   # a walk refused whole
            print(f"{r.pass_id}  frames {s.first}-{s.last}  route {s.route}  "
                  f"{'kept   ' if kept else 'refused'}  {why}")
        if not r.stretches:
            print(f"{r.pass_id}  {r.status}: {r.reason}")
        if args.report:
            write_text(args.report / f"{r.pass_id}.json", json.dumps(r.report(), indent=1) + "\n")
    grown = sum(r.status in ("grown", "would grow") for r in results)
    added = sum(len(r.added) for r in results)
    verb = "would add" if args.dry_run else "added"
    print(f"{args.index}: {grown} of {len(results)} walk(s) {verb} as {added} pass(es)")
    return 0


def run_status(args) -> int:
    from datetime import UTC, datetime

    from edge.site.grow import site_status

    status = site_status(args.index)
    if args.json:
        print(json.dumps(status, indent=1))
        return 0
    print(f"{args.index}: {len(status['surveyed'])} surveyed pass(es), "
          f"{len(status['grown'])} grown")
    for g in status["grown"]:
        when = datetime.fromtimestamp(float(g.get("grown_wall") or 0), UTC)
        first, last = g.get("frames", ["?", "?"])
        print(f"  {g['pass_id']}  route {g['route']}  {g['n_frames']} frames  "
              f"from {g.get('from_pass')} [{first}-{last}]  confidence {g.get('confidence')}  "
              f"agreement {g.get('agreement')}  by model {str(g.get('model'))[:12]} against "
              f"{len(g.get('placed_against') or [])} surveyed  grown {when:%Y-%m-%d %H:%M:%S} UTC")
    return 0


def run_shrink(args) -> int:
    from edge.site.grow import parse_since, shrink_site

    since = parse_since(args.since) if args.since else None
    removed = shrink_site(args.index, since=since, ids=args.ids, dry_run=args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    for pid in removed:
        print(f"{pid}  {verb}")
    print(f"{args.index}: {len(removed)} grown pass(es) {verb}")
    return 0
