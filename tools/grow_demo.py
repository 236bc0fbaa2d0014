"""``make grow``: a synthetic site surveyed by day grows from its wearers' walks in another light.

The site (``--work``, default ``work/grow``) is the synthetic world with
three corridors of twelve passes each: passes 1-6 by day (lights on),
7-12 under ``--condition`` (default ``night``: no daylight, only the
ceiling lights; ``night_lights_off`` and ``day_lights_off`` are harder).

- surveyed: day passes 1-5 of C1 (with their wheels) make the index
  ``surveyed.sqlite``; the SF_GABOR HA vocabulary is trained on them;
- wearers: passes 7-9 of C1 are walked through ``edge localize --record``
  (so they keep no wheel: only thumbnails, times and estimates);
- foreign walks, which must all be refused: passes 7 and 8 of C2 and of C3
  (corridors the site does not have), a corridor of another building
  (another seed), and a walk with the lens covered;
- held out: passes 10-12 of C1 (the unsurveyed condition) and its day pass
  6 (the surveyed condition).

``edge site grow`` then adds the wearers' walks to a copy of the index
(``grown.sqlite``), and every held-out pass is replayed through the live
pipeline against both indexes, with the temporal filter and frame by frame.
Errors are against the simulated truth; a frame on the wrong corridor
counts as far off as its corridor is long.  Written: ``summary.json``
(``before_mean_m``, ``after_mean_m``, the single-frame ones, the surveyed
condition's, ``grown_position_median_err_m``, ``foreign_passes_refused`` of
``foreign_passes_offered``), ``error_cdf.png`` and each walk's decision in
``reports/``.  A second run reuses the world, vocabulary, model, surveyed
index and walks.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from edge.atomic import write_text
from edge.progress import done, step

PASSES = 12
DAY = range(0, 6)         # 0-based pass indices recorded by day
SURVEYED = range(0, 5)    # ... of which these are surveyed; pass 6 is the day test
WEARERS = range(6, 9)
TESTS = range(9, 12)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("work/grow"))
    parser.add_argument("--condition", default="night",
                        help="lighting of the wearers' and test passes (default night)")
    parser.add_argument("--k", type=int, default=1000, help="vocabulary size (default 1000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2, help="processes for generating the world")
    args = parser.parse_args(argv)

    from edge.cli.boundary import guarded

    return guarded(lambda: run(args), debug=os.environ.get("EDGE_DEBUG") == "1")


def _world(args) -> tuple[dict, list[Path]]:
    from edge.synth import generate

    lighting = ["day"] * len(DAY) + [args.condition] * (PASSES - len(DAY))
    paths = generate(args.work / "world", corridors=3, passes=PASSES, seed=args.seed,
                     scale="mini", jobs=args.jobs, overwrite=True, lighting=lighting)
    by_route = {r: sorted(p for p in paths if p.parent.name == r) for r in ("C1", "C2", "C3")}
    elsewhere = generate(args.work / "elsewhere", corridors=1, passes=1, seed=args.seed + 1,
                         scale="mini", jobs=1, overwrite=True, lighting=[args.condition],
                         show_progress=False)
    return by_route, elsewhere


def _dark_source(path: Path, frames: int = 120, fps: float = 15.0) -> Path:
    """A recording with the lens covered: sensor noise on black."""
    from edge.passes import PassWriter

    if (path / "pass.sqlite").exists():
        return path
    rng = np.random.default_rng(11)
    tmp = path.with_name(path.stem + ".partial.pass")
    shutil.rmtree(tmp, ignore_errors=True)
    meta = {"route": "unknown", "device_profile": "headworn", "fps": fps, "site": "pocket"}
    with PassWriter(tmp, meta, durable=False) as w:
        for i in range(frames):
            img = np.clip(rng.normal(6, 3, (117, 208, 3)), 0, 255).astype(np.uint8)
            w.add_frame(img, 100.0 + i / fps, 1.8e9 + i / fps)
    tmp.rename(path)
    return path


def _vocab_and_model(args, train: list[Path]):
    from demo_models import current_model, current_vocabulary

    from edge.descriptors import WEARABLE_METHOD

    vocab, _ = current_vocabulary(args.work / f"vocab_{WEARABLE_METHOD}_k{args.k}.npz", train,
                                  args.k, args.seed)
    model = args.work / "model.onnx"
    if current_model(model, vocab):   # what the old model encoded goes
        (args.work / "surveyed.sqlite").unlink(missing_ok=True)
        shutil.rmtree(args.work / "walks", ignore_errors=True)
    return vocab, model


def _record_walk(source: Path, walks: Path, index: Path, model: Path, name: str) -> Path:
    """Walk ``source`` through ``edge localize --record`` into ``walks/W_<name>.pass``."""
    from edge.cli import main as edge_main
    from edge.passes import open_pass

    walk = walks / f"W_{name}.pass"
    if walk.exists():
        try:
            with open_pass(walk) as r:
                if r.complete:
                    return walk
        except Exception:
            pass
        shutil.rmtree(walk)
    code = edge_main(["localize", "--camera", str(source), "--index", str(index), "--model",
                      str(model), "--record", str(walk), "--quiet"])
    if code != 0:
        raise SystemExit(f"edge localize --record of {source} failed")
    return walk


def _wheel(path: Path) -> np.ndarray:
    """A pass's wheel ground truth, metres."""
    from edge.passes import open_pass

    with open_pass(path) as reader:
        return reader.positions()


def _errors(result, source: Path, length_m: float) -> np.ndarray:
    from edge.site.measure import frame_errors
    from edge.synth import true_positions

    return frame_errors(result.estimate, result.est_route, result.route, true_positions(source),
                        length_m)


def run(args) -> int:
    from edge.cli import main as edge_main
    from edge.index.build import index_passes
    from edge.index.provenance import grown_passes
    from edge.index.store import open_index
    from edge.passes import open_pass
    from edge.replay import replay
    from edge.site.measure import plot_error_cdfs
    from edge.synth import true_positions

    start = time.perf_counter()
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    t0 = step(f"synthetic world: 3 corridors x {PASSES} passes, 1-6 by day, 7-12 "
              f"'{args.condition}', in {work / 'world'}")
    by_route, elsewhere = _world(args)
    done(t0)
    site_routes = ("C1",)
    surveyed = [by_route[r][i] for r in site_routes for i in SURVEYED]
    day_tests = [by_route[r][len(DAY) - 1] for r in site_routes]
    wearers = [by_route[r][i] for r in site_routes for i in WEARERS]
    tests = [by_route[r][i] for r in site_routes for i in TESTS]
    foreign = [by_route[r][i] for r in ("C2", "C3") for i in WEARERS[:2]] + list(elsewhere) + \
        [_dark_source(work / "pocket" / "lens_covered.pass")]
    lengths = {r: max(float(true_positions(p).max()) for p in surveyed if p.parent.name == r)
               for r in site_routes}

    from edge.descriptors import WEARABLE_METHOD

    t0 = step(f"vocabulary {WEARABLE_METHOD.upper()} K={args.k} on the {len(SURVEYED)} surveyed "
              "passes, HA graph")
    _, model = _vocab_and_model(args, [p for p in surveyed if p.parent.name == "C1"])
    done(t0)
    index = work / "surveyed.sqlite"
    listed = work / "surveyed.json"
    if not listed.exists() or json.loads(listed.read_text()) != [p.stem for p in surveyed]:
        index.unlink(missing_ok=True)   # another site than this one: index and walks again
        shutil.rmtree(work / "walks", ignore_errors=True)
        write_text(listed, json.dumps([p.stem for p in surveyed]) + "\n")
    t0 = step(f"surveyed index: {len(surveyed)} day passes of {', '.join(site_routes)} -> {index}")
    index_passes(index, surveyed, model, show_progress=False)
    done(t0)

    walks = work / "walks"
    t0 = step(f"wearers' walks through 'edge localize --record': {len(wearers)} of the site in "
              f"'{args.condition}', {len(foreign)} foreign -> {walks}")
    walk_of = {}
    for source in wearers + foreign:
        name = f"elsewhere_{source.stem}" if source in elsewhere else source.stem
        walk_of[_record_walk(source, walks, index, model, name)] = source
    done(t0)

    grown_index = work / "grown.sqlite"
    grown_index.unlink(missing_ok=True)
    shutil.copy(index, grown_index)
    reports = work / "reports"
    shutil.rmtree(reports, ignore_errors=True)
    t0 = step(f"edge site grow: {len(walk_of)} walks -> {grown_index}")
    code = edge_main(["site", "grow", *map(str, walk_of), "--index", str(grown_index),
                      "--model", str(model), "--report", str(reports)])
    if code != 0:
        return code
    done(t0)

    decisions = {d["pass_id"]: d for d in (json.loads(f.read_text()) for f in reports.glob("*.json"))}
    source_of = {w.stem: source for w, source in walk_of.items()}
    foreign_ids = [w.stem for w, source in walk_of.items() if source in foreign]
    refused = sum(decisions[w]["status"] == "refused" for w in foreign_ids)
    with open_index(grown_index) as ix:
        grown = grown_passes(ix)
        placed_err, wheel_err = [], []
        for pid, entry in grown.items():
            source = source_of[entry["from_pass"]]
            first, last = entry["frames"]
            pos = np.array([r[0] for r in ix.conn.execute(
                "SELECT position_m FROM frames WHERE pass_id = ? ORDER BY idx", (pid,))])
            truth = true_positions(source)[first:last + 1]
            with open_pass(source) as reader:   # the wheel the walk did not keep
                wheel = reader.positions()[first:last + 1]
            if ix.pass_row(pid)["route"] == source.parent.name:
                placed_err.append(np.abs(pos - truth))
                wheel_err.append(np.abs(pos - wheel))
            else:  # placed on the wrong corridor
                placed_err.append(np.full(pos.size, lengths.get(source.parent.name, 100.0)))
                wheel_err.append(placed_err[-1])
    placed_err = np.concatenate(placed_err) if placed_err else np.empty(0)
    wheel_err = np.concatenate(wheel_err) if wheel_err else np.empty(0)
    survey_err = np.concatenate([np.abs(_wheel(p) - true_positions(p)) for p in surveyed])
    grown_frames = int(placed_err.size)

    t0 = step(f"replays of {len(tests)} held-out '{args.condition}' passes and "
              f"{len(day_tests)} day passes, before and after growing")
    curves: dict[str, list] = {}
    rows = []
    for label, passes in (("unsurveyed", tests), ("surveyed", day_tests)):
        for when, idx in (("before", index), ("after", grown_index)):
            for filt in (True, False):
                errs = []
                for p in passes:
                    r = replay(p, idx, model, use_filter=filt)
                    e = _errors(r, p, lengths[p.parent.name])
                    errs.append(e)
                    rows.append({"pass": p.stem, "condition": label, "index": when,
                                 "filter": filt, "mean_m": float(e.mean()),
                                 "median_m": float(np.median(e)),
                                 "route_accuracy": float(np.mean(r.est_route == r.route))})
                curves[f"{label} {when} {'filtered' if filt else 'single-frame'}"] = \
                    np.concatenate(errs)
    done(t0)

    def mean(key: str) -> float:
        return float(np.mean(curves[key]))

    summary = {
        "condition": args.condition,
        "before_mean_m": mean("unsurveyed before filtered"),
        "after_mean_m": mean("unsurveyed after filtered"),
        "before_single_mean_m": mean("unsurveyed before single-frame"),
        "after_single_mean_m": mean("unsurveyed after single-frame"),
        "surveyed_before_mean_m": mean("surveyed before filtered"),
        "surveyed_after_mean_m": mean("surveyed after filtered"),
        "surveyed_before_single_mean_m": mean("surveyed before single-frame"),
        "surveyed_after_single_mean_m": mean("surveyed after single-frame"),
        "grown_position_median_err_m": float(np.median(placed_err)) if grown_frames else None,
        "grown_position_p90_err_m": float(np.percentile(placed_err, 90)) if grown_frames else None,
        "grown_position_median_err_vs_wheel_m":
            float(np.median(wheel_err)) if grown_frames else None,
        "surveyed_wheel_median_err_m": float(np.median(survey_err)),
        "grown_passes": len(grown), "grown_frames": grown_frames,
        "wearer_walks_offered": len(wearers),
        "wearer_walks_grown": sum(decisions[w.stem]["status"] == "grown"
                                  for w, source in walk_of.items() if source in wearers),
        "foreign_passes_offered": len(foreign_ids), "foreign_passes_refused": int(refused),
        "replays": rows,
        "seconds": round(time.perf_counter() - start, 1),
    }
    summary["cut_filtered"] = 1 - summary["after_mean_m"] / summary["before_mean_m"]
    summary["cut_single"] = 1 - summary["after_single_mean_m"] / summary["before_single_mean_m"]
    summary["surveyed_change"] = summary["surveyed_after_mean_m"] / \
        summary["surveyed_before_mean_m"] - 1
    write_text(work / "summary.json", json.dumps(summary, indent=2) + "\n")
    png = plot_error_cdfs(
        {k.replace("unsurveyed ", ""): v for k, v in curves.items() if k.startswith("unsurveyed")},
        work / "error_cdf.png",
        f"held-out '{args.condition}' passes of a site surveyed by day: before and after "
        f"growing from {summary['wearer_walks_grown']} wearers' walks")
    _print(summary, png, work)
    return 0


def _print(s: dict, png: Path, work: Path) -> None:
    print()
    print(f"{'held-out passes':<34}{'before':>10}{'after':>10}{'change':>9}")
    for label, b, a in (
            (f"'{s['condition']}', filtered", "before_mean_m", "after_mean_m"),
            (f"'{s['condition']}', single frame", "before_single_mean_m", "after_single_mean_m"),
            ("day (surveyed), filtered", "surveyed_before_mean_m", "surveyed_after_mean_m"),
            ("day (surveyed), single frame", "surveyed_before_single_mean_m",
             "surveyed_after_single_mean_m")):
        print(f"{label:<34}{s[b]:>9.2f}m{s[a]:>9.2f}m{s[a] / s[b] - 1:>+9.0%}")
    med = s["grown_position_median_err_m"]
    print(f"\ngrown: {s['wearer_walks_grown']} of {s['wearer_walks_offered']} wearers' walks, "
          f"{s['grown_passes']} passes, {s['grown_frames']} frames; their positions against the "
          f"simulated truth: median {med if med is None else round(med, 2)} m")
    if med is not None:
        print(f"  (against the wheel those walks did not keep: median "
              f"{s['grown_position_median_err_vs_wheel_m']:.2f} m; the surveyed passes' own wheels "
              f"are off the simulated truth by median {s['surveyed_wheel_median_err_m']:.2f} m)")
    print(f"foreign walks refused: {s['foreign_passes_refused']} of {s['foreign_passes_offered']}")
    goals = [("held-out error cut >= 20 %", s["cut_filtered"] >= 0.2),
             ("grown positions median < 1 m", med is not None and med < 1.0),
             ("every foreign walk refused",
              s["foreign_passes_refused"] == s["foreign_passes_offered"]),
             ("surveyed condition at most 5 % worse", s["surveyed_change"] <= 0.05)]
    for name, ok in goals:
        print(f"  {'met    ' if ok else 'NOT met'}  {name}")
    print(f"\nfigure: {png}\nsummary: {work / 'summary.json'}\ntotal {s['seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
