"""``make scale``: the fast path against a paper-sized index of real frames.

``make bench`` times the fast path on synthetic index rows; this check runs
it where it matters, on frames: it makes (or reuses) the paper-scale
synthetic world (6 corridors x 10 passes, every camera frame: about 76,000
frames of 208 x 117), trains an SF_GABOR HA-4000 vocabulary on route C1's
passes but the held-out ones (as ``make replay`` does, one route's words
serve the whole site), groups its words into the fast path's 32 spilled
cells (spill chosen on the same training samples), builds the cells model
and indexes every pass but the held-out ones with it: the database, about
73,000 frames of six routes.  Then it replays each held-out pass through
the live pipeline (:class:`edge.localize.pipeline.Localizer`, the real
cells model on the pass's thumbnails, the temporal filter on, every route
searched) with each query:

- ``exact``: :class:`edge.index.Matcher`, the exhaustive chi2 inverted file;
- ``projected``: :class:`edge.index.fast.ProjectedMatcher`, every frame a full search;
- ``windowed``: :class:`edge.index.windowed.WindowedMatcher`, the wearable's query;

and prints, per query, the CPU ms of ``Localizer.push`` per frame (median,
mean, 95th percentile; one thread), the share of full searches, and the
single-frame (best match) and filtered errors (mean and median over frames
on the right route, route accuracy).  On every 5th frame it also measures
the projected search against the exhaustive one on the same encodings:
recall (the exact best row among the 100 re-ranked) and the exact chi2 of
the projected answer over the exact best's.

Results go to ``--work`` (default ``work/scale``): ``scale.json``,
``scale_errors.png`` (error CDFs) and ``scale_<pass>.png`` (estimated
against true position).  Everything is cached there: a second run only
replays.  A first run takes about half an hour on two x86 cores (rendering
the world, encoding 73,000 frames, and the exact query's 0.1 s a frame).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from edge.atomic import atomic_path, write_text
from edge.index.choose import QUERIES
from edge.progress import done, step


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("work/scale"))
    parser.add_argument("--held-out", default="C1_P04,C1_P08",
                        help="passes of route C1 to replay, comma-separated (default C1_P04,C1_P08: "
                             "one hand-held, one head-worn)")
    parser.add_argument("--k", type=int, default=4000, help="vocabulary size (default 4000)")
    parser.add_argument("--jobs", type=int, default=2, help="processes for rendering the world")
    parser.add_argument("--recall-every", type=int, default=5, metavar="N",
                        help="measure the projected search's recall on every N-th frame (default 5)")
    args = parser.parse_args(argv)

    from edge.cli.boundary import guarded

    return guarded(lambda: run(args), debug=os.environ.get("EDGE_DEBUG") == "1")


def run(args) -> int:
    from threadpoolctl import threadpool_limits

    from edge.graphs.runtime import load_encoder
    from edge.index import Matcher
    from edge.index.build import model_sha256
    from edge.index.fast import ProjectedMatcher
    from edge.index.store import open_index
    from edge.index.windowed import WindowedMatcher
    from edge.localize.pipeline import projection_cache_path

    start = time.perf_counter()
    work = args.work
    held, model, index = _build(args, work)

    with threadpool_limits(limits=1):
        t0 = step(f"loading the index {index}")
        encoder = load_encoder(model, threads=1)
        sha = model_sha256(model)
        with open_index(index) as ix:
            db = ix.load_encodings(sha)
        exact = Matcher(db)
        projected = ProjectedMatcher(db, cache=projection_cache_path(index, sha))
        windowed = WindowedMatcher.from_matcher(projected)
        done(t0, f"{len(db)} frames of {len(set(db.routes))} routes; projection "
                 f"{projected.cache_status} ")
        matchers = {"exact": exact, "projected": projected, "windowed": windowed}
        report = {"database_frames": int(len(db)), "routes": sorted(set(db.routes)),
                  "model": str(model), "passes": {}}
        for path in held:
            report["passes"][path.stem] = _replay_pass(path, encoder, matchers, args.recall_every)
    _print(report)
    write_text(work / "scale.json", json.dumps(report, indent=2) + "\n")
    _figures(report, work)
    print(f"\nresults: {work / 'scale.json'}, {work / 'scale_errors.png'}; "
          f"total {time.perf_counter() - start:.0f} s")
    return 0


def _build(args, work: Path) -> tuple[list[Path], Path, Path]:
    """World, vocabulary, cells, cells model and index of every pass but the held-out ones;
    returns ``(held-out pass directories, cells model, index)``."""
    from edge.graphs.build import save_model
    from edge.graphs.cells import build_cells_model
    from edge.index.build import index_passes
    from edge.synth import generate
    from edge.vocab import Vocabulary, train_vocabulary
    from edge.vocab.cells import WordCells, fast_params, make_cells

    work.mkdir(parents=True, exist_ok=True)
    world = work / "world"
    t0 = step(f"synthetic world (paper scale: 6 corridors x 10 passes, every frame) in {world}")
    paths = generate(world, corridors=6, passes=10, seed=0, scale="paper", jobs=args.jobs)
    held_ids = {h.strip() for h in args.held_out.split(",") if h.strip()}
    missing = held_ids - {p.stem for p in paths}
    if missing:
        from edge.errors import ConfigError

        raise ConfigError(f"--held-out {', '.join(sorted(missing))}: no such pass in {world}")
    database = [p for p in paths if p.stem not in held_ids]
    held = sorted(p for p in paths if p.stem in held_ids)
    train = [p for p in database if p.parent.name == "C1"]
    done(t0, f"{len(paths)} passes; database {len(database)} passes, vocabulary trained on "
             f"{len(train)} of C1 ")

    vocab_path = work / f"vocab_C1_sf_gabor_k{args.k}.npz"
    t0 = step(f"vocabulary: SF_GABOR, K={args.k}, {len(train)} passes of C1")
    vocab = Vocabulary.load(vocab_path) if vocab_path.exists() else None
    if vocab is None or sorted(vocab.trained_on or []) != sorted(p.stem for p in train) \
            or vocab.k != args.k:
        vocab = train_vocabulary(train, "sf_gabor", k=args.k, seed=0, frames_per_pass=200,
                                 descriptors_per_frame=100, engine="graph", threads=None)
        vocab.save(vocab_path)
        done(t0, f"trained on {vocab.sampling.get('n_samples')} descriptors ")
    else:
        done(t0, "reused ")

    cells_path, model = work / "cells.npz", work / "model_fast.onnx"
    index = work / "site.sqlite"
    t0 = step(f"fast path: word cells, cells model {model}")
    cells = WordCells.load(cells_path) if cells_path.exists() else None
    current = cells is not None and cells.vocabulary.words_sha256() == vocab.words_sha256() \
        and model.exists() and model.read_bytes() == build_cells_model(
            "sf_gabor", "ha", cells, params=fast_params("sf_gabor")).SerializeToString()
    if not current:
        report = make_cells(vocab, train, show_progress=False)
        report.cells.save(cells_path)
        save_model(build_cells_model("sf_gabor", "ha", report.cells,
                                     params=fast_params("sf_gabor")), model)
        for stale in work.glob("site.sqlite*"):
            stale.unlink()  # encodings (and projections) of an older model
        done(t0, f"{len(report.cells.spill)} spilled words, agreement {report.agreement:.3f} on "
                 "the training samples ")
    else:
        done(t0, "reused ")

    t0 = step(f"index: {len(database)} passes -> {index}")
    results = index_passes(index, database, model)
    done(t0, f"{sum(r.frames for r in results)} frames ")
    return held, model, index


def _replay_pass(path: Path, encoder, matchers: dict, recall_every: int) -> dict:
    """Replay one pass with every query; its figures."""
    import numpy as np

    from edge.localize.pipeline import Localizer
    from edge.passes import open_pass

    with open_pass(path) as reader:
        thumbs = reader.thumbnails()
        times = reader.times()
        truth = reader.positions()
        route = str(reader.meta["route"])
    out = {"frames": int(len(thumbs)), "length_m": float(truth[-1]), "queries": {}}
    codes = []
    for name in QUERIES:
        t0 = step(f"{path.stem}: {len(thumbs)} frames, query {name}")
        loc = Localizer(encoder, matchers[name], use_filter=True)
        full0 = getattr(matchers[name], "full_searches", 0)
        cpu, est = [], []
        for i, thumb in enumerate(thumbs):
            c = time.process_time()
            est += loc.push(thumb, float(times[i]))
            cpu.append(time.process_time() - c)
        est += loc.flush()
        est.sort(key=lambda e: e.frame)
        full = getattr(matchers[name], "full_searches", None)
        out["queries"][name] = _figures_of(est, truth, route, np.array(cpu),
                                           None if full is None else (full - full0) / len(thumbs))
        done(t0, f"median {np.median(cpu) * 1e3:.2f} ms a frame ")
        if name == "exact":  # the encodings of every recall_every-th frame (window 1)
            codes = [encoder.encode(thumbs[i:i + 1]) for i in range(0, len(thumbs), recall_every)]
    t0 = step(f"{path.stem}: projected against exhaustive search on {len(codes)} frames")
    exact, proj = matchers["exact"], matchers["projected"]
    hits, ratio = [], []
    for q in codes:
        s = exact.scores(q)
        best = int(np.argmax(s))
        cand, _ = proj.candidates(q)
        hits.append(best in set(cand.tolist()))
        ratio.append(float(s[proj.query(q).matches[0].row] / s[best]) if s[best] > 0 else 1.0)
    out["recall_at_rerank"] = float(np.mean(hits))
    out["score_ratio_median"] = float(np.median(ratio))
    out["score_ratio_min"] = float(np.min(ratio))
    out["same_best_row"] = float(np.mean(np.array(ratio) == 1.0))
    done(t0, f"recall {out['recall_at_rerank']:.3f} ")
    return out


def _figures_of(est, truth, route: str, cpu, full_share) -> dict:
    import numpy as np

    pos = np.array([e.position_m for e in est])
    ok = np.array([e.route == route for e in est])
    match = np.array([e.match_position_m for e in est])
    match_ok = np.array([e.match_route == route for e in est])
    err, merr = np.abs(pos - truth), np.abs(match - truth)
    return {
        "cpu_ms_median": float(np.median(cpu) * 1e3), "cpu_ms_mean": float(np.mean(cpu) * 1e3),
        "cpu_ms_p95": float(np.percentile(cpu, 95) * 1e3), "full_share": full_share,
        "filtered_mean_m": float(err[ok].mean()), "filtered_median_m": float(np.median(err[ok])),
        "filtered_route_accuracy": float(ok.mean()),
        "single_mean_m": float(merr[match_ok].mean()),
        "single_median_m": float(np.median(merr[match_ok])),
        "single_route_accuracy": float(match_ok.mean()),
        "estimate": pos.tolist(), "match": match.tolist(), "truth": truth.tolist(),
        "estimate_on_route": ok.tolist(), "match_on_route": match_ok.tolist(),
    }


def _print(report: dict) -> None:
    print(f"\nfast path against {report['database_frames']} indexed frames of "
          f"{len(report['routes'])} routes (SF_GABOR, 32 spilled cells of HA-4000, chi2, "
          "filter on, every route searched; CPU ms of Localizer.push, one thread)")
    head = (f"{'pass':<8} {'query':<10} {'median ms':>9} {'mean ms':>8} {'p95 ms':>7} "
            f"{'full':>5} {'single mean m':>13} {'median':>7} {'route':>6} "
            f"{'filtered mean m':>15} {'median':>7} {'route':>6}")
    print(head)
    print("-" * len(head))
    for pid, p in report["passes"].items():
        for name, q in p["queries"].items():
            share = "-" if q["full_share"] is None else f"{q['full_share']:.2f}"
            print(f"{pid:<8} {name:<10} {q['cpu_ms_median']:>9.2f} {q['cpu_ms_mean']:>8.2f} "
                  f"{q['cpu_ms_p95']:>7.2f} {share:>5} {q['single_mean_m']:>13.2f} "
                  f"{q['single_median_m']:>7.2f} {q['single_route_accuracy']:>6.1%} "
                  f"{q['filtered_mean_m']:>15.2f} {q['filtered_median_m']:>7.2f} "
                  f"{q['filtered_route_accuracy']:>6.1%}")
        print(f"{pid:<8} projected search against exhaustive: recall@100 "
              f"{p['recall_at_rerank']:.3f}, same best row {p['same_best_row']:.3f}, exact chi2 "
              f"of its answer / the best's: median {p['score_ratio_median']:.4f}, "
              f"min {p['score_ratio_min']:.3f}")


def _figures(report: dict, work: Path) -> None:
    """Error CDFs of every query (single-frame and filtered) and one trace per pass."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    colours = {"exact": "black", "projected": "tab:orange", "windowed": "tab:blue"}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, kind in zip(axes, ("match", "estimate"), strict=True):
        for name, colour in colours.items():
            # a frame placed on the wrong route is never within any distance of the truth
            err = np.concatenate([np.where(q[f"{kind}_on_route"],
                                           np.abs(np.array(q[kind]) - np.array(q["truth"])),
                                           np.inf)
                                  for q in (p["queries"][name] for p in report["passes"].values())])
            x = np.sort(err[np.isfinite(err)])
            ax.plot(x, np.arange(1, x.size + 1) / err.size, color=colour, label=name)
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlabel("error (m)")
        ax.set_title("single frame (best match)" if kind == "match" else "temporal filter")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("share of frames")
    axes[1].legend(loc="lower right")
    fig.suptitle(f"fast path against {report['database_frames']} frames: error CDF by query "
                 "(frames on a wrong route never count)")
    fig.tight_layout()
    with atomic_path(work / "scale_errors.png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    for pid, p in report["passes"].items():
        fig, ax = plt.subplots(figsize=(10, 4.5))
        truth = np.array(p["queries"]["exact"]["truth"])
        ax.plot(truth, color="grey", lw=2, label="ground truth (wheel)")
        for name, colour in colours.items():
            ax.plot(p["queries"][name]["estimate"], color=colour, lw=1, label=f"filtered, {name}")
        ax.set_xlabel("frame")
        ax.set_ylabel("position along route (m)")
        ax.set_title(f"{pid} against {report['database_frames']} frames")
        ax.legend(loc="upper left", fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        with atomic_path(work / f"scale_{pid}.png") as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
