"""``edge evaluate``: rerun the paper's comparison of descriptors and encodings.

A thin wrapper over :mod:`edge.evaluate`: pick the data (a synthetic world,
an existing folder of passes, the RSM dataset, two image sequences with
their ground truth, or a VPR-Bench dataset folder), run the cached stages
and write ``report.md`` and figures under ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    from edge.cli.options import add_batch_args

    p = subparsers.add_parser(
        "evaluate",
        help="reproduce the paper's descriptor comparison (Table 4, Figs. 7-9) and more",
        description="Leave-one-journey-out evaluation of every descriptor and encoding of "
        "the paper (Rivera-Rubio et al. 2015, Table 4) plus RANDOM, the temporal filter, "
        "route identification and cross-device queries. Writes OUT/report.md, "
        "OUT/results.json and OUT/figures/*.png; intermediate results are cached "
        "under OUT/cache, so a rerun with one more method costs only that method.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--synthetic", choices=("mini", "paper"),
                     help="generate (or reuse) the synthetic world of this scale in OUT/world")
    src.add_argument("--world", type=Path, metavar="DIR", help="an existing folder of passes")
    src.add_argument("--rsm", type=Path, metavar="DIR", help="the RSM dataset's root folder")
    src.add_argument("--sequences", type=Path, nargs=2, metavar=("DIR_A", "DIR_B"),
                     help="two image sequences (A = references, B = queries); by default frame "
                     "i of B shows the place of frame i of A, or give --ground-truth")
    src.add_argument("--vpr-bench", type=Path, metavar="DIR",
                     help="a VPR-Bench dataset folder: ref/ (references), query/ and "
                     "ground_truth_new.npy")
    p.add_argument("--out", type=Path, required=True, help="output folder (report, figures, cache)")
    p.add_argument("--methods", default="",
                   help="comma-separated methods to compare (default: all): sf_gabor, st_gauss, "
                   "st_gabor, dsift (or sift), hog3d, lw_color, random; name:encoding picks one "
                   "row, e.g. sf_gabor:ha")
    p.add_argument("--routes", default="", help="comma-separated routes to use (default: all)")
    p.add_argument("--preset", choices=("mini", "paper"), default=None,
                   help="vocabulary sizes and training samples (default: mini for the mini "
                   "world and for --sequences, paper otherwise)")
    p.add_argument("--k-ha", type=int, default=None, help="override the HA vocabulary size")
    p.add_argument("--k-vlad", type=int, default=None, help="override the VLAD vocabulary size")
    add_batch_args(p, "run the stages' tasks")
    p.add_argument("--cache", type=Path, metavar="DIR", default=None,
                   help="the stages' cache (default OUT/cache); with --scheduler, a folder every "
                        "worker sees at the same path")
    p.add_argument("--plan", action="store_true",
                   help="measure each kind of task on this machine, print the projected wall "
                        "time on 1..64 workers and stop (printed before every --preset paper run)")
    p.add_argument("--seed", type=int, default=0, help="seed of sampling, k-means and bootstrap")
    p.add_argument("--frame-stride", type=int, default=None,
                   help="evaluate every Nth frame of each pass, as query and as database frame "
                   "(default: 2 for the mini world, else 1)")
    p.add_argument("--engine", "--backend", dest="backend", choices=("graph", "reference", "onnx"),
                   default="graph",
                   help="descriptors from the device's ONNX graphs (graph, the default and faster; "
                   "'onnx' is its earlier name) or from the NumPy reference implementations, as "
                   "edge vocab train --engine")
    p.add_argument("--fast-path", default=None, metavar="METHODS",
                   help="comma-separated methods whose HA/chi2 row is also evaluated through the "
                   "real-time fast path (word-cells encoder; and with the projected chi2 query), "
                   "shown beside the exact row (default: all, every HA/chi2 row selected; "
                   "none to skip)")
    p.add_argument("--window-policy", choices=("consecutive", "still"), default=None,
                   help="--sequences / --vpr-bench: fill a space-time method's window with the "
                   "neighbouring frames (consecutive, the default, as on the device) or with the "
                   "frame itself repeated (still: for frames seconds apart)")
    p.add_argument("--no-route-id", action="store_true",
                   help="skip route identification (saves one encoding per other route)")
    p.add_argument("--tolerance", type=int, default=2,
                   help="--sequences: frames either side of the truth counted correct, for "
                   "identity and a correspondence CSV (2); a matrix or VPR-Bench file is taken "
                   "as it is")
    p.add_argument("--ground-truth", type=Path, metavar="FILE", default=None,
                   help="--sequences / --vpr-bench: which references show each query's place, "
                   "read by its form: VPR-Bench rows (.npy object array), a (queries, references) "
                   "matrix (.npy, .csv of 0/1, 8-bit PNG, non-zero = same place) or a CSV of "
                   "'query file, reference file or index' rows (default: identity; with "
                   "--vpr-bench, DIR/ground_truth_new.npy)")
    p.add_argument("--seqslam-length", type=int, default=10, metavar="DS",
                   help="--sequences / --vpr-bench: query frames of each SeqSLAM line (10)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from edge.cli.options import check_count, check_output
    from edge.errors import ConfigError
    from edge.evaluate.config import DEFAULT_FAST_PATH
    from edge.evaluate.run import run_passes, run_sequences

    if args.jobs < 1:
        raise ConfigError(f"--jobs {args.jobs}: give at least 1 worker process")
    check_count("--seed", args.seed, 0, "seeds are 0 or more")
    if args.seed > 2**31 - 1:
        raise ConfigError(f"--seed {args.seed}: give a seed below 2**31 (2147483648)")
    check_count("--k-ha", args.k_ha, 2, "words of the HA vocabularies")
    check_count("--k-vlad", args.k_vlad, 2, "words of the VLAD vocabularies")
    check_count("--frame-stride", args.frame_stride, 1, "1 evaluates every frame")
    check_count("--tolerance", args.tolerance, 0, "frames either side of the truth")
    check_count("--seqslam-length", args.seqslam_length, 1, "query frames of a SeqSLAM line")
    check_output("--out", args.out, folder=True)
    if args.cache is not None:
        check_output("--cache", args.cache, folder=True)
    if args.fast_path is None:
        args.fast_path = DEFAULT_FAST_PATH
    pair = args.sequences or args.vpr_bench
    if args.plan and pair:
        raise ConfigError("--plan projects an evaluation of passes; drop it with --sequences "
                          "and --vpr-bench")
    if args.window_policy and not pair:
        raise ConfigError("--window-policy belongs to --sequences or --vpr-bench; passes are "
                          "videos, described with each method's own window")
    if args.ground_truth is not None and not pair:
        raise ConfigError("--ground-truth belongs to --sequences or --vpr-bench; drop it, or "
                          "give the two folders")
    if pair:
        dir_a, dir_b = args.sequences or (None, None)
        report = run_sequences(dir_a, dir_b, args.out, methods=args.methods,
                               preset=args.preset or "mini", k_ha=args.k_ha, k_vlad=args.k_vlad,
                               jobs=args.jobs, seed=args.seed, tolerance=args.tolerance,
                               backend=args.backend, scheduler=args.scheduler,
                               ground_truth=args.ground_truth, vpr_bench=args.vpr_bench,
                               seqslam_length=args.seqslam_length, fast_path=args.fast_path,
                               window_policy=args.window_policy or "consecutive")
    else:
        preset = args.preset or ("mini" if args.synthetic == "mini" else "paper")
        report = run_passes(args.out, synthetic=args.synthetic, world=args.world, rsm=args.rsm,
                            methods=args.methods, routes=args.routes, preset=preset,
                            k_ha=args.k_ha, k_vlad=args.k_vlad, jobs=args.jobs, seed=args.seed,
                            route_id=not args.no_route_id, backend=args.backend,
                            frame_stride=args.frame_stride, fast_path=args.fast_path,
                            scheduler=args.scheduler, cache_dir=args.cache,
                            plan="only" if args.plan else "first" if preset == "paper" else "no")
    print(report)
    return 0
