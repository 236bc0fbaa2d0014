"""``edge graph``: build a method's frames-to-encoding ONNX model, inspect one."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

BUILD_HELP = """\
Build one ONNX model that maps a window of frames to the method's encoding:
the descriptor graph followed by hard assignment (--encoding ha, chi2
scoring) or VLAD (--encoding vlad, Hellinger scoring) against the vocabulary
of --vocab; lw_color, whose single descriptor is its encoding, takes
--encoding none (Euclidean scoring) and no vocabulary.

The model describes itself (method, parameters, window, scoring, the
vocabulary's provenance, in its metadata) and gets a manifest OUT.json with
the sha256 of the .onnx bytes, which the device checks before loading.

With --cells (word cells of the vocabulary, 'edge vocab cells') the HA stage
is the fast two-stage search: each descriptor goes to its best cell, then to
the best word of that cell (home and spilled words); the histogram is over
the same K words as the exact HA, and the model's encoding is "ha_cells"
(chi2 scoring, indexed and queried like an HA model).  --cells takes
--encoding ha only.  The cells file holds the vocabulary's words and
provenance, so --vocab may be left out; given, it must be the vocabulary the
cells were made from.  The model fills windows at a pass's ends as its method
does (--temporal-pad other than that is refused).  --param stride=4 (or step=4)
samples the vocabulary's descriptors on a sparser grid, the wearable's fast
model (fewer descriptors a frame from the same words; docs/REALTIME.md); no
other descriptor parameter may differ from the vocabulary's.

Examples:
  edge graph build --method sf_gabor --encoding ha --vocab C1_sf_gabor.npz --out sf_gabor_ha.onnx
  edge graph build --method sf_gabor --encoding ha --cells C1_cells.npz --param stride=4 --out sf_gabor_fast.onnx
"""


def register(subparsers) -> None:
    from edge.cli.options import add_method_args

    p = subparsers.add_parser("graph", help="build and inspect ONNX encoder models",
                              description="Build and inspect the ONNX models the device runs.")
    sub = p.add_subparsers(dest="graph_command", metavar="COMMAND", required=True)

    b = sub.add_parser("build", help="build a frames-to-encoding model", description=BUILD_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_method_args(b)
    b.add_argument("--encoding", required=True, choices=("ha", "vlad", "none"),
                   help="ha (hard assignment), vlad, or none (lw_color)")
    b.add_argument("--vocab", type=Path, metavar="FILE", help="vocabulary .npz (edge vocab train/import)")
    b.add_argument("--cells", type=Path, metavar="FILE",
                   help="word cells .npz (edge vocab cells): the fast HA search; --encoding ha only")
    b.add_argument("--count-zero", action="store_true",
                   help="count zero-norm descriptors of flat patches, as the reference does")
    b.add_argument("--temporal-pad", choices=("replicate", "symmetric"),
                   help="how windows are filled at a pass's ends (default: the method's own, "
                   "symmetric for st_gabor/st_gauss, replicate otherwise)")
    b.add_argument("--out", type=Path, required=True, metavar="MODEL", help="output .onnx path")
    b.set_defaults(func=run_build)

    i = sub.add_parser("info", help="verify a model and print what it is",
                       description="Verify MODEL against its manifest (sha256, no external data, "
                       "standard operators only), load it, and print its description.")
    i.add_argument("model", type=Path, metavar="MODEL", help=".onnx model (with MODEL.json beside it)")
    i.add_argument("--json", action="store_true", help="print the metadata as JSON")
    i.set_defaults(func=run_info)


def run_build(args) -> int:
    from edge.cli.options import check_output, parse_params
    from edge.descriptors import check_params
    from edge.graphs.build import build_model, save_model
    from edge.vocab import Vocabulary

    check_output("--out", args.out)
    params = check_params(args.method, parse_params(args.param)) if args.param else None
    vocab = Vocabulary.load(args.vocab) if args.vocab else None
    if args.cells is not None:
        from edge.errors import ModelError
        from edge.graphs.cells import build_cells_model
        from edge.vocab.cells import WordCells

        if args.cells.is_file() and args.cells.stat().st_size == 0:
            raise ModelError(f"word cells file {args.cells} is empty (0 bytes); make it again "
                             "with 'edge vocab cells'")

        model = build_cells_model(args.method, args.encoding, WordCells.load(args.cells), vocab,
                                  params=params, count_zero=args.count_zero,
                                  temporal_pad=args.temporal_pad, cells_name=str(args.cells),
                                  vocab_name=str(args.vocab))
    else:
        model = build_model(args.method, args.encoding, vocab, params=params,
                            count_zero=args.count_zero, temporal_pad=args.temporal_pad)
    manifest = save_model(model, args.out)
    meta = manifest["metadata"]
    tree = json.loads(meta["edge.tree"]) if "edge.tree" in meta else None
    cells = f" ({tree['sizes'][0]} cells)" if tree and tree.get("kind") == "cells" else ""
    print(f"{args.out}: {meta['edge.method']} + {meta['edge.encoding']}{cells} -> "
          f"({meta['edge.dim']},) {meta['edge.scoring']}, window {meta['edge.window']}, "
          f"{manifest['size']} bytes, sha256 {manifest['sha256'][:16]}...")
    return 0


def run_info(args) -> int:
    from edge.graphs.runtime import load_encoder

    enc = load_encoder(args.model, warmup=False)
    if args.json:
        print(json.dumps(enc.meta, indent=2, sort_keys=True))
        return 0
    m = enc.meta
    print(f"model      {args.model}")
    print(f"method     {m['method']}  params {json.dumps(m['params'], sort_keys=True)}")
    print(f"encoding   {m['encoding']} ({m['words']} words) -> ({m['dim']},), scoring {m['scoring']}")
    print(f"window     {m['window']} frame(s), {m['temporal_pad']} at pass ends, "
          f"descriptor dim {m['descriptor_dim']}")
    v = m["vocabulary"]
    if v:
        trained = "unknown" if v.get("trained_on") is None else ", ".join(v["trained_on"])
        print(f"vocabulary route {v.get('route')}, trained on {trained}, seed {v.get('seed')}, "
              f"source {v.get('source')}")
    print("verified   sha256 matches manifest; no external data; standard operators only")
    return 0
