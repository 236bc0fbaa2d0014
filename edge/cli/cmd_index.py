"""``edge index``: build and inspect the site's SQLite localization index."""

from __future__ import annotations

import argparse
from pathlib import Path

ADD_HELP = """\
Encode every frame of each PASS through the ONNX encoder MODEL and store the
frames (times, ground-truth positions, device profile), the model's identity
(sha256, method, encoding, vocabulary provenance) and the encodings in the
index FILE (created if missing).  A PASS may also be a folder: every *.pass
under it is added.

Crash-safe and resumable: each pass is encoded in memory, then its frames,
encodings and completion marker are written in one SQLite transaction, so a
run that is killed or loses power leaves every pass either complete or
absent.  Run the same command again: passes already indexed with this model
are skipped, the rest are added, and the index ends as a clean run leaves it.

A pass is known by its pass_id and its content fingerprint (identity, frame
times and CRCs, ground truth).  The same pass again is skipped ("already
indexed").  A different pass with a pass_id the index already holds is
refused, naming both directories: give the new pass another pass_id, or
pass --replace to replace the indexed pass (its frames and every model's
encodings of it) by the new one, atomically.

Many passes: --jobs N encodes them on N local Dask workers, --scheduler
tcp://HOST:8786 (or EDGE_DASK_SCHEDULER) on an existing cluster's workers,
which must see the passes and MODEL at the same paths (checked, with the
workers' edge version and the model's sha256, before any work).  This
process alone writes the index, in the order the passes are given, so the
file is the one a run in one process makes.

A pass with ground truth in frames (an image sequence brought in with 'edge
import sequence') is indexed with --metres-per-frame X or --route-length L;
the scale is kept with the pass, and 'edge replay' of another traversal of
that route uses it.
"""

MERGE_HELP = """\
Union the indexes of one site (made on several devices, or by several
surveyors) into the new file --out.  Every input is checked completely
first, and a damaged one is refused.  A pass is known by its content
fingerprint: the same pass in two inputs is kept once, with every model's
encodings of it (checksums must agree); a pass_id with other content in
another input, or a route of another site, is a conflict and is refused,
naming both files.  The result is built in a temporary file, checked, and
only then appears at --out; an existing file is never overwritten.
"""

INFO_HELP = """\
Print what an index holds: schema version, models, routes and passes, and
how many frames each model has encoded.  The tables are plain SQLite
(docs/INDEX.md): sqlite3 FILE '.tables' shows them too.  The counts are
checked first (frames against passes.n_frames, encodings against what was
written, the catalog against its checksum); a file where they disagree is
reported as damaged (exit status 1) instead of summarised.  'edge index
verify' checks everything.
"""

VERIFY_HELP = """\
Check an index file completely: SQLite's PRAGMA integrity_check (every page
and index), then edge's own cross-checks: the catalog (meta, routes, models,
passes, indexed_passes) against meta.catalog_sha256; each pass's frames rows
against passes.n_frames and numbered 0..N-1; rows that belong to no pass,
frame or model; for each indexed pass and model, the number of encodings and
their checksum recomputed from the rows and compared with the ones stored
when it was indexed; every encoding against its model's storage kind and
dimension; and each pass's content fingerprint, recomputed from its
directory (given with --passes, or where it was indexed from when that still
exists), against the stored one.  Passes migrated from schema version 1 have
no fingerprint yet: when their directory holds the same frames and nothing
else is wrong, verify fills it in.

Exit status 0 when the file is sound; otherwise 1, one 'edge: problem:' line
per problem and a last line 'edge: error: index FILE has N problem(s)'.
Reading a whole index takes about as long as loading it for localization.
"""


def register(subparsers) -> None:
    from edge.cli.options import add_batch_args

    p = subparsers.add_parser("index", help="build and inspect the SQLite localization index",
                              description="Build and inspect the site's localization index.")
    sub = p.add_subparsers(dest="index_command", metavar="SUBCOMMAND")
    a = sub.add_parser("add", help="encode passes into the index", description=ADD_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("passes", nargs="+", metavar="PASS", type=Path, help="pass directories or folders of passes")
    a.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    a.add_argument("--model", required=True, type=Path, metavar="MODEL", help="encoder graph (.onnx with its manifest)")
    a.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    scale = a.add_mutually_exclusive_group()
    scale.add_argument("--metres-per-frame", type=float, metavar="X", default=None,
                       help="a PASS with ground truth in frames (an imported image sequence): "
                            "X metres between consecutive frames")
    scale.add_argument("--route-length", type=float, metavar="L", default=None,
                       help="a PASS with ground truth in frames: its first frame at 0, its last "
                            "at L metres")
    add_batch_args(a, "encode the passes", "this process alone writes the index; the workers "
                   "must see the passes and MODEL at the same paths")
    a.add_argument("--replace", action="store_true",
                   help="a PASS whose pass_id is indexed with different content replaces the "
                        "indexed pass (all models' encodings of it) instead of being refused")
    a.set_defaults(func=run_add)
    m = sub.add_parser("merge", help="union indexes of one site into a new file",
                       description=MERGE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    m.add_argument("inputs", nargs="+", type=Path, metavar="INDEX", help="the indexes to merge (two or more)")
    m.add_argument("--out", required=True, type=Path, metavar="FILE", help="the new merged index")
    m.set_defaults(func=run_merge)
    i = sub.add_parser("info", help="summarise an index", description=INFO_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    i.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    i.set_defaults(func=run_info)
    v = sub.add_parser("verify", help="check an index completely (integrity, counts, checksums, "
                       "fingerprints)", description=VERIFY_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    v.add_argument("--index", required=True, type=Path, metavar="FILE", help="the site's .sqlite index")
    v.add_argument("--passes", nargs="+", type=Path, metavar="DIR", default=[],
                   help="pass directories or folders of passes to check the fingerprints against "
                        "(default: where each pass was indexed from, when it still exists)")
    v.set_defaults(func=run_verify)


def run_add(args) -> int:
    from edge.batch import open_engine
    from edge.cli.options import check_count, expand_passes
    from edge.index.build import index_passes

    check_count("--jobs", args.jobs, 1, "1 encodes in this process")
    from edge.index.build import check_scale

    check_scale(args.metres_per_frame, args.route_length)
    passes = expand_passes(args.passes)
    model = Path(args.model)
    from edge.graphs.artifact import manifest_path

    shared = [model, manifest_path(model)] if model.is_file() else []
    with open_engine(args.jobs, args.scheduler, files=shared, paths=passes) as engine:
        results = index_passes(args.index, passes, args.model, threads=args.threads,
                               replace=args.replace, engine=engine,
                               metres_per_frame=args.metres_per_frame,
                               route_length=args.route_length)
    for r in results:
        if r.status == "skipped":
            how = "already indexed"
        else:
            how = f"{r.seconds:.1f} s, {r.frames / r.seconds:.1f} frames/s" if r.seconds > 0 \
                else "0 s"
            if r.status == "replaced":
                how += "; the earlier pass of this pass_id and all its encodings were removed"
        print(f"{r.pass_id}  route {r.route}  {r.frames} frames  {r.status} ({how})")
    done = sum(r.status != "skipped" for r in results)
    replaced = sum(r.status == "replaced" for r in results)
    print(f"{args.index}: {done} pass(es) indexed"
          + (f" ({replaced} replaced)" if replaced else "")
          + f", {len(results) - done} skipped")
    return 0


def _report(index, problems: list[str]) -> None:
    """Print each problem as an ``edge: problem:`` line; raise the summary, the one
    ``edge: error:`` line (exit status 1)."""
    import sys

    from edge.errors import IndexStoreError

    for p in problems:
        print(f"edge: problem: index {index}: {p}", file=sys.stderr)
    raise IndexStoreError(f"index {index} has {len(problems)} problem(s)")


def run_merge(args) -> int:
    from edge.cli.options import check_output
    from edge.index.merge import merge_indexes

    check_output("--out", args.out)
    merge_indexes(args.inputs, args.out)
    return 0


def run_verify(args) -> int:
    from edge.cli.options import expand_passes
    from edge.index.store import verify_index

    dirs = expand_passes(args.passes) if args.passes else []
    problems, notes = verify_index(args.index, dirs)
    for n in notes:
        print(f"{args.index}: {n}")
    if problems:
        _report(args.index, problems)
    print(f"{args.index}: sound (integrity_check ok, counts, checksums and fingerprints match)")
    return 0


def run_info(args) -> int:
    from edge.index.store import open_index

    with open_index(args.index) as ix:
        problems, notes = ix.count_problems()
        if problems:
            _report(args.index, problems)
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
        for n in notes:
            print(f"note: {n}")
    return 0
