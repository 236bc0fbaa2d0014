"""``make replay``: synthetic world -> vocabulary -> graph -> index -> replay of a held-out pass.

On a fresh machine this makes (or reuses) the mini synthetic world (one
corridor walked 10 times, every 10th camera frame: about 130 frames a
pass), trains a vocabulary of the wearable's default method
(``edge.descriptors.WEARABLE_METHOD``, SF_GABOR) on every pass but the held-out one,
builds the HA encoder graph, indexes those same passes, and replays the
held-out pass through the live pipeline twice: as the paper does (every
frame alone) and with the temporal filter.  Then it builds the wearable's
fast path from the same vocabulary (word cells with spill chosen on the
same training passes, the cells model, its own index) and replays the pass
a third time as the device runs it (``--query windowed``, docs/REALTIME.md).
It prints the summary table and writes PNGs of estimated against true
position.

Why K = 1000 words: the mini world's vocabulary is fitted on 9 passes x
~140 frames x 100 sampled descriptors = ~117,000 SF_GABOR descriptors, so
K = 1000 still leaves ~117 samples per word for k-means (HA-4000 would
leave 29, too few for stable centres); each frame's 2,275 descriptors put
~2.3 counts in a word on average.  Measured on the held-out pass C1_P04
(mean error single-frame / filtered, metres):

    K = 250: 1.40 / 0.44    K = 500: 1.34 / 0.44
    K = 1000: 0.69 / 0.46   K = 2000: 0.37 / 0.46

More words keep helping the single-frame protocol, but the filtered
error is flat from 250 to 2000, and the HA stage's cost grows with K
(2,275 x K x 136 multiply-adds a frame: 0.3 GFLOP at 1000, 0.6 at 2000,
against 0.09 for the descriptors), so 1000 is the best trade on a Pi-class
device.  The paper's HA-4000 was sized for RSM's ~15,000 frames per
corridor.

Everything is written under ``--work`` (default ``work/replay``); a second
run reuses the world, the vocabulary, the model and the index.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from edge.atomic import write_text
from edge.descriptors import WEARABLE_METHOD as METHOD
from edge.progress import done, step
from edge.routes import require_route_number


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("work/replay"))
    parser.add_argument("--route", default="C1", help="the corridor to index (default C1)")
    parser.add_argument("--held-out", default="P04", help="pass number to replay (default P04)")
    parser.add_argument("--k", type=int, default=1000, help="vocabulary size (default 1000; see above)")
    parser.add_argument("--corridors", type=int, default=0, metavar="N",
                        help="also generate corridors up to CN and index all their passes, so the "
                             "replay must also tell which corridor it is in (default: only --route)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2, help="processes for generating the world")
    args = parser.parse_args(argv)

    from edge.cli.boundary import guarded

    return guarded(lambda: run(args), debug=os.environ.get("EDGE_DEBUG") == "1")


def run(args) -> int:
    import numpy as np
    from demo_models import current_model, current_vocabulary

    from edge.index.build import index_passes
    from edge.replay import format_table, plot_replays, replay
    from edge.synth import generate

    start = time.perf_counter()
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    corridor = max(require_route_number("--route", args.route), args.corridors)

    t0 = step(f"synthetic world (mini, corridors C1..C{corridor}, 10 passes each) in {work / 'world'}")
    paths = generate(work / "world", corridors=corridor, passes=10, seed=args.seed, scale="mini",
                     jobs=args.jobs, overwrite=True)
    _forget_if_world_changed(work)
    passes = sorted(p for p in paths if p.parent.name == args.route)
    held = [p for p in passes if p.stem == f"{args.route}_{args.held_out}"]
    if not held:
        print(f"edge: error: no pass {args.route}_{args.held_out} in {work / 'world'}", file=sys.stderr)
        return 1
    held = held[0]
    train = [p for p in passes if p != held]
    others = sorted(p for p in paths if p.parent.name != args.route) if args.corridors else []
    done(t0, f"{len(paths)} passes, held out {held.stem} ")

    vocab_path = work / f"vocab_{METHOD}_k{args.k}.npz"
    ids = sorted(p.stem for p in train)
    t0 = step(f"vocabulary: {METHOD.upper()}, K={args.k}, trained on {len(train)} passes "
              f"(not {held.stem})")
    vocab, trained = current_vocabulary(vocab_path, train, args.k, args.seed)
    done(t0, f"trained, {vocab.sampling.get('n_samples')} descriptors " if trained else "reused ")

    model = work / "model.onnx"
    t0 = step(f"graph: {METHOD} + HA-{args.k} -> {model}")
    if current_model(model, vocab):
        (work / "site.sqlite").unlink(missing_ok=True)  # encodings of an older model
        done(t0, "built ")
    else:
        done(t0, "reused ")

    index = work / "site.sqlite"
    t0 = step(f"index: {len(train)} passes of {args.route}"
              + (f" and {len(others)} of the other corridors" if others else "") + f" -> {index}")
    results = index_passes(index, train + others, model)
    n_new = sum(r.status == "indexed" for r in results)
    frames = sum(r.frames for r in results)
    done(t0, f"{frames} frames, {n_new} passes encoded now, {len(results) - n_new} reused ")
    write_text(work / "held_out.txt", str(held.resolve()) + "\n")

    fast_model, fast_index = _fast_path(work, vocab, train + others)

    t0 = step(f"replay of {held.stem} (as fast as possible, one onnxruntime thread)")
    single = replay(held, index, model, use_filter=False)
    filtered = replay(held, index, model, use_filter=True)
    fast = replay(held, fast_index, fast_model, use_filter=True, query="windowed")
    done(t0)
    print()
    print(f"Held-out pass {held.stem} ({single.summary['frames']} frames, "
          f"{float(single.truth[-1]):.1f} m) against {len(train)} indexed passes of {args.route}"
          + (f" and {len(others)} of other corridors (all searched)" if others else "") + ":")
    print(format_table([single, filtered, fast]))
    print(f"(query windowed: the wearable's fast path, {fast.summary['frames']} frames; "
          "docs/REALTIME.md)")
    summary = {"single_frame": single.summary, "filtered": filtered.summary,
               "fast_windowed": fast.summary,
               "k": args.k, "held_out": held.stem, "indexed": ids + [p.stem for p in others]}
    write_text(work / "summary.json", json.dumps(summary, indent=2) + "\n")
    errs = np.abs(filtered.estimate - filtered.truth)
    print(f"\nfiltered: converged on {filtered.summary['converged']:.0%} of frames; "
          f"error after convergence median {np.median(errs[filtered.converged]):.2f} m"
          if filtered.converged.any() else "\nfiltered: never converged")
    try:
        from edge.synth import true_positions

        true = true_positions(held)
    except Exception:  # not a synthetic pass: no simulated truth to compare with
        true = None
    if true is not None and len(true) == len(filtered.truth):
        gt = filtered.truth - true
        print(f"the held-out pass's wheel ground truth is itself off the simulated truth by "
              f"median {np.median(np.abs(gt)):.2f} m, max {np.abs(gt).max():.2f} m "
              f"(surveyor's wheel scale error, as in the paper's RSM)")
        for r, name in ((single, "single frame"), (filtered, "filtered")):
            e = np.abs(r.estimate - true)
            print(f"{name:>12} against the simulated truth: median {np.median(e):.2f} m, "
                  f"p90 {np.percentile(e, 90):.2f} m, mean {e.mean():.2f} m")
        summary["against_true"] = {
            "single_median_m": float(np.median(np.abs(single.estimate - true))),
            "filtered_median_m": float(np.median(np.abs(filtered.estimate - true))),
            "wheel_gt_error_median_m": float(np.median(np.abs(gt)))}
        write_text(work / "summary.json", json.dumps(summary, indent=2) + "\n")
    png = plot_replays([single, filtered], work / "replay.png",
                       title=f"{held.stem}: single-frame (paper) vs temporal filter, "
                             f"{METHOD.upper()} HA-{args.k}, chi2",
                       true_positions=true if true is not None and len(true) == len(single.t) else None)
    fast_png = plot_replays([fast], work / "replay_fast.png",
                            title=f"{held.stem}: the wearable's fast path (word cells, windowed "
                                  f"query), {METHOD.upper()} HA-{args.k}, chi2",
                            true_positions=true if true is not None and len(true) == len(fast.t)
                            else None)
    print(f"plots: {png}, {fast_png}")
    print(f"summary: {work / 'summary.json'}")
    print(f"total {time.perf_counter() - start:.0f} s")
    return 0


def _fast_path(work: Path, vocab, passes) -> tuple[Path, Path]:
    """The fast path of ``vocab`` in ``work``: word cells (spill chosen on the vocabulary's
    own training passes), the cells model and an index of ``passes``; reused when current."""
    from edge.graphs.build import save_model
    from edge.graphs.cells import build_cells_model
    from edge.index.build import index_passes
    from edge.vocab.cells import FAST_CELLS, FAST_SPILL, WordCells, fast_params, make_cells

    cells_path, model = work / "cells.npz", work / "model_fast.onnx"
    index = work / "site_fast.sqlite"
    t0 = step(f"fast path: {FAST_CELLS} word cells with spill {FAST_SPILL:g}, cells model "
              f"-> {model}, index -> {index}")
    cells = WordCells.load(cells_path) if cells_path.exists() else None
    fresh = cells is None or cells.vocabulary.words_sha256() != vocab.words_sha256()
    if fresh:
        train_ids = set(vocab.trained_on or [])
        report = make_cells(vocab, [p for p in passes if p.stem in train_ids], show_progress=False)
        cells = report.cells
        cells.save(cells_path)
    built = build_cells_model(vocab.method, "ha", cells, params=fast_params(vocab.method))
    if fresh or not model.exists() or model.read_bytes() != built.SerializeToString():
        save_model(built, model)
        index.unlink(missing_ok=True)  # encodings of an older fast model
        what = (f"cells made: {len(cells.spill)} spilled words, {report.mean_words:.0f} of "
                f"{vocab.k} words searched per descriptor, agreement with exact HA "
                f"{report.agreement:.3f} on the training samples; " if fresh
                else "cells reused, model rebuilt; ")
    else:
        what = "cells and model reused; "
    results = index_passes(index, passes, model)
    done(t0, what + f"{sum(r.frames for r in results)} frames indexed ")
    return model, index


def _forget_if_world_changed(work: Path) -> None:
    """Drop the vocabulary, model and index made from an earlier world (other parameters
    or another generator version), so nothing derived from old frames is reused."""
    params = json.loads((work / "world" / "site.json").read_text()).get("params")
    stamp = work / "world.stamp.json"
    if stamp.exists() and json.loads(stamp.read_text()) == params:
        return
    for stale in [*work.glob("vocab_*.npz"), work / "model.onnx", work / "model.onnx.json",
                  work / "site.sqlite", work / "cells.npz", work / "model_fast.onnx",
                  work / "model_fast.onnx.json", work / "site_fast.sqlite"]:
        stale.unlink(missing_ok=True)
    write_text(stamp, json.dumps(params) + "\n")


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
