"""``edge vocab``: train, import and inspect vocabularies."""

from __future__ import annotations

import argparse
from pathlib import Path

TRAIN_HELP = """\
Train one route's vocabulary with k-means on descriptors sampled from the
given passes (per pass: --frames-per-pass random frames, and from each
--descriptors-per-frame random descriptors, both with replacement, as the
reference does).  PASS is a pass directory or a folder of passes; --exclude
leaves passes out by id (leave-one-journey-out: exclude the query pass).
The vocabulary records the ids of the passes that trained it, so a query
pass can never be matched with a vocabulary that saw it.
"""

CELLS_HELP = """\
Group a flat HA vocabulary's words into cells for the fast encoder (k-means
of the unit words): a descriptor then goes to its best cell and is compared
with that cell's words only, about 300 words instead of 4000 at the defaults
(32 cells, spill 1.0).  A cell also holds spilled words of neighbouring cells
(up to SPILL x K memberships), the ones most often the exact answer for
descriptors routed to it.

With --passes the spill is chosen from descriptors of those passes, sampled
as the vocabulary was trained (its recorded frames per pass, descriptors per
frame, engine and seed: by default the very descriptors that trained it);
they must be the vocabulary's own training passes, and any other pass is
refused (the model would otherwise be tuned on passes it is judged on).
Without --passes the spill is chosen from the words alone.  Prints the cells,
the spilled memberships and, with --passes, the mean words searched per
descriptor and the agreement with the exact HA on those descriptors.

Then: edge graph build --method M --encoding ha --cells OUT --param stride=4 --out fast.onnx
Example: edge vocab cells --vocab C1_ha4000.npz --passes passes/C1 --exclude C1_P10 --out C1_cells.npz
"""


def register(subparsers) -> None:
    from edge.cli.options import add_batch_args, add_method_args

    p = subparsers.add_parser("vocab", help="train, import and inspect vocabularies",
                              description="Visual-word vocabularies for HA and VLAD encodings.")
    sub = p.add_subparsers(dest="vocab_command", metavar="COMMAND", required=True)

    t = sub.add_parser("train", help="k-means vocabulary from passes", description=TRAIN_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_method_args(t)
    size = t.add_mutually_exclusive_group(required=True)
    size.add_argument("--k", type=int, help="number of words")
    size.add_argument("--encoding", choices=("ha", "vlad"),
                      help="use the paper's size for this encoding: 4000 words for ha, 256 for vlad")
    t.add_argument("passes", nargs="+", type=Path, metavar="PASS", help="pass directories or folders of passes")
    t.add_argument("--exclude", action="append", default=[], metavar="PASS_ID",
                   help="leave out this pass id (repeatable)")
    t.add_argument("--seed", type=int, default=0, help="seed of sampling and k-means (default 0)")
    t.add_argument("--frames-per-pass", type=int, default=800, help="frames drawn per pass (default 800)")
    t.add_argument("--descriptors-per-frame", type=int, default=200,
                   help="descriptors drawn per frame (default 200)")
    t.add_argument("--iterations", type=int, default=20, help="k-means iterations (default 20)")
    t.add_argument("--algorithm", choices=("kmeans", "minibatch"), default="kmeans",
                   help="scikit-learn KMeans (default) or MiniBatchKMeans (faster for large K)")
    t.add_argument("--init", choices=("random", "k-means++"), default="random",
                   help="k-means initialisation: random samples (default, as VLFeat) or k-means++")
    t.add_argument("--threads", type=int, default=1, help="threads for k-means (default 1)")
    add_batch_args(t, "sample the passes", "the k-means runs here; the workers must see the "
                   "passes at the same paths")
    t.add_argument("--engine", choices=("reference", "graph"), default="reference",
                   help="compute descriptors with the NumPy reference (default) or the ONNX graph")
    t.add_argument("--out", type=Path, required=True, metavar="FILE", help="output .npz")
    t.set_defaults(func=run_train)

    i = sub.add_parser("import", help="import the reference's MATLAB vocabulary",
                       description="Import words from a MATLAB .mat file (variable VWords, D x K).")
    i.add_argument("mat", type=Path, metavar="FILE.mat")
    i.add_argument("--method", required=True, help="descriptor method the words belong to")
    i.add_argument("--variable", default="VWords", help="variable holding the D x K words (default VWords)")
    i.add_argument("--trained-on", metavar="ID,ID,...",
                   help="ids of the passes that trained it (without: unknown, refused for evaluation)")
    i.add_argument("--route", help="route the vocabulary belongs to")
    i.add_argument("--out", type=Path, required=True, metavar="FILE", help="output .npz")
    i.set_defaults(func=run_import)

    c = sub.add_parser("cells", help="word cells of an HA vocabulary for the fast encoder",
                       description=CELLS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    c.add_argument("--vocab", type=Path, required=True, metavar="FILE",
                   help="flat HA vocabulary .npz (edge vocab train/import)")
    c.add_argument("--passes", nargs="+", type=Path, default=[], metavar="PASS",
                   help="the vocabulary's training passes (pass directories or folders of passes)")
    c.add_argument("--exclude", action="append", default=[], metavar="PASS_ID",
                   help="leave out this pass id of the folders given (repeatable)")
    c.add_argument("--cells", type=int, default=32, metavar="N", help="cells (default 32)")
    c.add_argument("--spill", type=float, default=1.0, metavar="S",
                   help="spilled memberships as a share of the words, >= 0 (default 1.0)")
    c.add_argument("--seed", type=int, default=0, help="seed of the cells' k-means (default 0)")
    c.add_argument("--iterations", type=int, default=20, help="k-means iterations (default 20)")
    c.add_argument("--frames-per-pass", type=int, metavar="N",
                   help="frames drawn per pass (default: the vocabulary's own sampling)")
    c.add_argument("--descriptors-per-frame", type=int, metavar="N",
                   help="descriptors drawn per frame (default: the vocabulary's own sampling)")
    c.add_argument("--out", type=Path, required=True, metavar="FILE", help="output .npz")
    c.set_defaults(func=run_cells)

    n = sub.add_parser("info", help="print a vocabulary's provenance",
                       description="Print the words' shape and the provenance of a vocabulary.")
    n.add_argument("vocab", type=Path, metavar="FILE")
    n.set_defaults(func=run_info)


def _check_seed(seed: int) -> None:
    from edge.cli.options import check_count
    from edge.errors import ConfigError

    check_count("--seed", seed, 0, "seeds are 0 or more")
    if seed > 2**32 - 1:
        raise ConfigError(f"--seed {seed}: give a seed below 2**32 (4294967296)")


def run_train(args) -> int:
    from edge.cli.options import check_count, check_output, parse_params
    from edge.encodings import DEFAULT_WORDS
    from edge.vocab import train_vocabulary

    check_count("--k", args.k, 1, "the number of words, e.g. --k 4000")
    check_count("--frames-per-pass", args.frames_per_pass)
    check_count("--descriptors-per-frame", args.descriptors_per_frame)
    check_count("--iterations", args.iterations)
    check_count("--threads", args.threads, 1, "threads of the k-means fit, e.g. --threads 1")
    _check_seed(args.seed)
    check_output("--out", args.out)
    k = args.k if args.k is not None else DEFAULT_WORDS[args.encoding]
    check_count("--jobs", args.jobs, 1, "1 samples the passes in this process")
    from edge.batch import open_engine

    readers = _readers_except(args.passes, args.exclude)
    with open_engine(args.jobs, args.scheduler, paths=[r.path for r in readers]) as batch:
        vocab = train_vocabulary(readers, args.method, k, seed=args.seed,
                                 frames_per_pass=args.frames_per_pass,
                                 descriptors_per_frame=args.descriptors_per_frame,
                                 params=parse_params(args.param), max_iter=args.iterations,
                                 algorithm=args.algorithm, engine=args.engine, init=args.init,
                                 threads=args.threads, batch=batch)
    vocab.save(args.out)
    print(f"{args.out}: {vocab.k} words x {vocab.dim} ({vocab.method}), route {vocab.route}, "
          f"trained on {', '.join(vocab.trained_on)} ({vocab.sampling['n_samples']} descriptors)")
    return 0


def _readers_except(items: list[Path], exclude: list[str]) -> list:
    """Open the passes of ``items`` but those whose id is in ``exclude`` (all must exist)."""
    from edge.cli.options import expand_passes
    from edge.errors import ConfigError
    from edge.passes import open_pass

    readers = [open_pass(p) for p in expand_passes(items)]
    excluded = set(exclude)
    unknown = excluded - {str(r.meta.get("pass_id")) for r in readers}
    if unknown:
        raise ConfigError(f"--exclude {', '.join(sorted(unknown))}: no such pass among the given ones")
    return [r for r in readers if str(r.meta.get("pass_id")) not in excluded]


def run_cells(args) -> int:
    from edge.cli.options import check_count, check_output
    from edge.errors import ConfigError
    from edge.vocab import Vocabulary
    from edge.vocab.cells import make_cells

    check_output("--out", args.out)
    # --cells and --spill are checked by make_cells
    check_count("--iterations", args.iterations)
    check_count("--frames-per-pass", args.frames_per_pass)
    check_count("--descriptors-per-frame", args.descriptors_per_frame)
    _check_seed(args.seed)
    vocab = Vocabulary.load(args.vocab)
    if args.exclude and not args.passes:
        raise ConfigError("--exclude leaves passes out of --passes; give --passes too")
    readers = _readers_except(args.passes, args.exclude) if args.passes else []
    if args.passes and not readers:
        raise ConfigError("every pass given to --passes is excluded; nothing to sample")
    report = make_cells(vocab, readers, cells=args.cells, spill=args.spill, seed=args.seed,
                        max_iter=args.iterations, frames_per_pass=args.frames_per_pass,
                        descriptors_per_frame=args.descriptors_per_frame)
    report.cells.save(args.out)
    print(f"{args.out}: {report.n_cells} cells of {vocab.k} words x {vocab.dim} ({vocab.method}), "
          f"{report.spilled} spilled memberships, {report.mean_cell_size():.1f} words a cell")
    if report.descriptors:
        print(f"spill chosen from {report.descriptors} descriptors of {', '.join(report.passes)}: "
              f"{report.mean_words:.1f} words searched per descriptor on average, "
              f"agreement with exact HA {report.agreement:.3f}")
    else:
        print("spill chosen from the words alone (no --passes: no descriptors to measure "
              "the words searched or the agreement with exact HA)")
    return 0


def run_import(args) -> int:
    from edge.cli.options import check_output
    from edge.vocab import import_mat

    check_output("--out", args.out)
    trained = None
    if args.trained_on:
        trained = [s.strip() for s in args.trained_on.split(",") if s.strip()]
    vocab = import_mat(args.mat, args.method, variable=args.variable, trained_on=trained, route=args.route)
    vocab.save(args.out)
    print(f"{args.out}: {vocab.k} words x {vocab.dim} ({vocab.method}) from {args.mat}")
    return 0


def run_info(args) -> int:
    from edge.vocab import Vocabulary

    v = Vocabulary.load(args.vocab)
    trained = "unknown" if v.trained_on is None else ", ".join(v.trained_on)
    print(f"vocabulary {args.vocab}")
    print(f"words      {v.k} x {v.dim} float32 ({v.method}), sha256 {v.words_sha256()[:16]}...")
    print(f"route      {v.route}")
    print(f"trained on {trained}")
    print(f"source     {v.source}, seed {v.seed}, params {v.params}")
    if v.sampling:
        print("sampling   " + ", ".join(f"{k}={val}" for k, val in sorted(v.sampling.items())))
    if v.extra:
        print("k-means    " + ", ".join(f"{k}={val}" for k, val in sorted(v.extra.items())))
    return 0
