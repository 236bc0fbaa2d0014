"""``edge index``: build and inspect the site's SQLite localization index."""

from __future__ import annotations

import argparse
from pathlib import Path

ADD_HELP = """\
Encode every frame of each PASS through the ONNX encoder MODEL and store the
frames (times, ground-truth positions, device profile), the model's identity
(sha256, method, encoding, vocabulary provenance) and the encodings in the
index FILE (created if missing).  A PASS may also be a folder: every *.pass
under it is added.  Resumable: passes already indexed with this model are
skipped, so an interrupted run can simply be started again.
"""

INFO_HELP = """\
Print what an index holds: schema version, models, routes and passes, and
how many frames each model has encoded.  The tables are plain SQLite
(docs/INDEX.md): sqlite3 FILE '.tables' shows them too.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("index", help="build and inspect the SQLite localization index",
                              description="Build and inspect the site's localization index.")
    sub = p.add_subparsers(dest="index_command", metavar="SUBCOMMAND")
    a = sub.add_parser("add", help="encode passes into the index", description=ADD_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("passes", nargs="+", metavar="PASS", type=Path, help="pass directories or folders of passes")
    a.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    a.add_argument("--model", required=True, type=Path, metavar="MODEL", help="encoder graph (.onnx with its manifest)")
    a.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    a.set_defaults(func=run_add)
    i = sub.add_parser("info", help="summarise an index", description=INFO_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    i.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    i.set_defaults(func=run_info)


def expand_passes(paths: list[Path]) -> list[Path]:
    """Pass directories as given, folders expanded to the passes under them."""
    from edge.errors import PassError
    from edge.passes import find_passes

    out: list[Path] = []
    for p in paths:
        if not p.exists():
            raise PassError(f"pass {p} does not exist")
        found = find_passes(p)
        if not found:
            raise PassError(f"{p} is not a pass and holds no passes (*.pass directories)")
        out += found
    return out


def run_add(args) -> int:
    from edge.index.build import index_passes

    passes = expand_passes(args.passes)
    results = index_passes(args.index, passes, args.model, threads=args.threads)
    for r in results:
        how = f"{r.seconds:.1f} s, {r.frames / r.seconds:.1f} frames/s" if r.status == "indexed" \
            and r.seconds > 0 else "already indexed"
        print(f"{r.pass_id}  route {r.route}  {r.frames} frames  {r.status} ({how})")
    done = sum(r.status == "indexed" for r in results)
    print(f"{args.index}: {done} pass(es) indexed, {len(results) - done} skipped")
    return 0


def run_info(args) -> int:
    from edge.index.store import open_index

    with open_index(args.index) as ix:
        meta = ix.meta()
        print(f"{args.index}: edge index, schema version {meta.get('schema_version')}, "
              f"created by {meta.get('created_by')}")
        for m in ix.models():
            n = ix.conn.execute("SELECT count(*) FROM encodings WHERE model_sha256 = ?",
                                (m["sha256"],)).fetchone()[0]
            print(f"model {m['sha256'][:12]}  {m['method']}/{m['encoding']} ({m['scoring']}), "
                  f"E={m['dim']}, window {m['window']}, vocabulary K={m['vocab_k']} of route "
                  f"{m['vocab_route']}: {n} frames encoded")
        for r in ix.routes():
            passes = ix.passes(r["route"])
            frames = sum(p["n_frames"] for p in passes)
            print(f"route {r['route']} ('{r['spoken_name']}', {r['length_m'] or 0:.1f} m): "
                  f"{len(passes)} passes, {frames} frames: "
                  + ", ".join(p["pass_id"] for p in passes))
    return 0
