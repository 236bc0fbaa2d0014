"""Pipelines per kind of dataset: passes (synthetic, existing, RSM) and image sequences.

Each function chains the stages, then the writer, and returns the path of
``report.md``; they are what ``edge evaluate`` calls.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from edge.errors import ConfigError
from edge.evaluate.config import PRESETS, Preset, add_fast_rows, select_rows

#: Routes evaluated by default on a synthetic world.  The mini world's 6
#: corridors x 10 passes (about 6,900 frames) with 10 leave-one-journey-out
#: vocabularies per route and method take about an hour on two cores, so
#: ``--synthetic mini`` evaluates its first two corridors unless ``--routes``
#: says otherwise (``--routes C1,C2,C3,C4,C5,C6`` for all).
#: Frame stride evaluated by default: the mini world's every other frame (its
#: frames are about 0.4 m apart; nine database passes at 0.8 m spacing still
#: leave a database frame within a few centimetres of any position).
DEFAULT_FRAME_STRIDE = {"mini": 2}
DEFAULT_SYNTHETIC_ROUTES = {"mini": ("C1", "C2"), "paper": tuple(f"C{i}" for i in range(1, 7))}


def _corridor_number(route: str) -> int:
    if not (route[:1] == "C" and route[1:].isdigit() and int(route[1:]) >= 1):
        raise ConfigError(f"route {route!r}: synthetic routes are named C1, C2, ...; give e.g. C1,C2")
    return int(route[1:])


def make_preset(name: str, k_ha: int | None = None, k_vlad: int | None = None) -> Preset:
    """The named preset with optional vocabulary-size overrides."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    preset = PRESETS[name]
    for what, value in (("k_ha", k_ha), ("k_vlad", k_vlad)):
        if value is not None:
            if value < 2:
                raise ConfigError(f"--{what.replace('_', '-')} {value}: give at least 2 words")
            preset = dataclasses.replace(preset, **{what: value})
    return preset


def run_passes(
    out: Path, synthetic: str | None = None, world: Path | None = None, rsm: Path | None = None,
    methods: str = "", routes: str = "", preset: str = "mini", k_ha: int | None = None,
    k_vlad: int | None = None, jobs: int = 1, seed: int = 0, route_id: bool = True,
    backend: str = "graph", frame_stride: int | None = None, fast_path: str = "",
    scheduler: str | None = None, cache_dir: Path | None = None, plan: str = "no",
) -> Path:
    """Evaluate on passes; writes ``out/results.json``, ``out/report.md``, ``out/figures``.

    ``fast_path``: comma-separated methods whose HA / chi2 row also gets the
    real-time fast path's rows (:func:`edge.evaluate.config.add_fast_rows`).
    ``scheduler``: a Dask scheduler's address (default ``$EDGE_DASK_SCHEDULER``;
    none: ``jobs`` local workers); ``cache_dir``: the stages' cache (default
    ``out/cache``; on a cluster, a folder every worker sees).  ``plan``:
    ``"no"``, ``"first"`` (print the cost projection, then run) or ``"only"``
    (print it and return the path of ``plan.json`` without running).
    """
    from edge.batch import open_engine
    from edge.evaluate.dataset import list_passes, prepare_world
    from edge.evaluate.pipeline import evaluate
    from edge.evaluate.report import write_report

    rows = add_fast_rows(select_rows(methods), fast_path)
    p = make_preset(preset, k_ha, k_vlad)
    out = Path(out)
    start = time.perf_counter()
    wanted = [r.strip() for r in routes.split(",") if r.strip()] or None
    if synthetic and wanted is None:
        wanted = list(DEFAULT_SYNTHETIC_ROUTES[synthetic])
    corridors = 6
    if synthetic:
        corridors = max(_corridor_number(r) for r in wanted)
    if frame_stride is None:
        frame_stride = DEFAULT_FRAME_STRIDE.get(synthetic, 1)
    if frame_stride < 1:
        raise ConfigError(f"--frame-stride {frame_stride}: give 1 (every frame) or more")
    from edge.evaluate.plan import plan_evaluation

    if plan == "only" and synthetic:
        # the synthetic world is planned, not rendered: one pass is made for the probe
        passes = planned_synthetic_passes(out, synthetic, corridors, wanted, seed)
        return plan_evaluation(out, passes, rows, p, jobs=jobs, seed=seed, route_id=route_id,
                               backend=backend, frame_stride=frame_stride)
    t0 = time.perf_counter()
    folder = prepare_world(out, synthetic=synthetic, world=world, rsm=rsm, seed=seed,
                           corridors=corridors, jobs=jobs)
    world_s = time.perf_counter() - t0
    passes = list_passes(folder, wanted)
    if plan != "no":
        written = plan_evaluation(out, passes, rows, p, jobs=jobs, seed=seed, route_id=route_id,
                                  backend=backend, frame_stride=frame_stride)
        if plan == "only":
            return written
    cache_dir = Path(cache_dir).resolve() if cache_dir is not None else out.resolve() / "cache"
    with open_engine(jobs, scheduler, shared=cache_dir, paths=[q.path for q in passes]) as engine:
        results = evaluate(out, passes, rows, p, jobs=jobs, seed=seed, route_id=route_id,
                           backend=backend, frame_stride=frame_stride, engine=engine,
                           cache_dir=cache_dir)
    source = (f"synthetic world ({synthetic}) in {folder}" if synthetic
              else f"RSM dataset {rsm}" if rsm else f"passes under {folder}")
    notes = setup_notes(synthetic, wanted, frame_stride, p, preset)
    return write_report(results, out, source=source, preset_name=preset,
                        extra_timings={"world": world_s, "total": time.perf_counter() - start},
                        notes=notes)


def planned_synthetic_passes(out: Path, synthetic: str, corridors: int, routes: list[str],
                             seed: int) -> list:
    """The synthetic world's passes as :class:`PassInfo` from its plan, without rendering it.

    Only the first pass is rendered (into ``out/plan-probe``), for the
    probe of :func:`edge.evaluate.plan.measure_rates`; the others' paths are
    where :func:`edge.evaluate.dataset.prepare_world` will write them.
    """
    from edge.evaluate.dataset import PassInfo, list_passes
    from edge.synth import generate
    from edge.synth.site import planned_passes

    probe = list_passes(generate(Path(out) / "plan-probe", corridors=1, passes=1, seed=seed,
                                 scale=synthetic, jobs=1, show_progress=False)[0].parent)[0]
    infos = []
    for q in planned_passes(corridors, 10, seed, synthetic):
        if q["route"] not in routes:
            continue
        path = (probe.path if not infos else
                str(Path(out) / "world" / "passes" / q["route"] / f"{q['pass_id']}.pass"))
        infos.append(PassInfo(route=q["route"], pass_id=q["pass_id"], device=q["device_profile"],
                              path=path, n_frames=q["n_frames"], length_m=q["length_m"],
                              fingerprint="planned"))
    return infos


def setup_notes(synthetic: str | None, routes: list[str] | None, frame_stride: int,
                preset: Preset, preset_name: str) -> list[str]:
    """How this run departs from the paper's setup, for the report."""
    notes = []
    if synthetic:
        notes.append(
            f"Data are edge's synthetic corridor world ({synthetic}), not the RSM dataset: "
            "the numbers compare methods with each other and with RANDOM, not with the paper's "
            "absolute values.")
        if synthetic == "mini":
            notes.append(
                "The mini world keeps every 10th camera frame, so the space-time descriptors' "
                "windows (ST_GABOR 19 frames, ST_GAUSS 21, HOG3D, LW_COLOR) span ten times the "
                "walking time they span in the paper, which used every frame.")
    if routes and synthetic and len(routes) < 6:
        notes.append(f"Only routes {', '.join(routes)} of the synthetic site are evaluated, to fit "
                     "the run on two cores (--routes chooses others).")
    if frame_stride > 1:
        notes.append(f"One frame in {frame_stride} of each pass is evaluated, as query and as "
                     "database frame (--frame-stride 1 for all).")
    if preset_name != "paper":
        notes.append(f"Vocabularies are HA-{preset.k_ha} and VLAD-{preset.k_vlad} trained on "
                     f"{preset.frames_per_pass} frames x {preset.descriptors_per_frame} descriptors "
                     "per training pass, not the paper's HA-4000 and VLAD-256 on 800 x 200: ten "
                     "leave-one-journey-out vocabularies per route and method make the k-means and "
                     "the assignment matmuls the cost (--preset paper for the paper's).")
    return notes


def run_sequences(
    dir_a: Path | None, dir_b: Path | None, out: Path, methods: str = "", preset: str = "mini",
    k_ha: int | None = None, k_vlad: int | None = None, jobs: int = 1, seed: int = 0,
    tolerance: int = 2, backend: str = "graph", scheduler: str | None = None,
    ground_truth: Path | None = None, vpr_bench: Path | None = None, seqslam_length: int = 10,
    fast_path: str = "", window_policy: str = "consecutive",
) -> Path:
    """Place recognition between a reference and a query sequence; returns ``out/report.md``.

    ``dir_a``: references, ``dir_b``: queries, with ``ground_truth`` (a file,
    :mod:`edge.evaluate.groundtruth`; ``None``: identity within
    ``+-tolerance`` frames); or ``vpr_bench``: a VPR-Bench dataset folder
    (``ref/``, ``query/``, ``ground_truth_new.npy``, unless ``ground_truth``
    names another file).  ``seqslam_length``: SeqSLAM's ``ds``.  ``fast_path``:
    methods whose HA / chi2 row also gets the real-time fast path's rows;
    ``window_policy``: ``consecutive`` or ``still`` space-time windows.
    """
    from edge.evaluate.sequences import evaluate_sequences, write_sequence_report

    if vpr_bench is not None:
        from edge.evaluate.groundtruth import vpr_bench_layout

        dir_a, dir_b, shipped = vpr_bench_layout(Path(vpr_bench))
        ground_truth = shipped if ground_truth is None else ground_truth
    if dir_a is None or dir_b is None:
        raise ConfigError("give the two sequence folders (--sequences A B) or --vpr-bench DIR")
    rows = add_fast_rows(select_rows(methods), fast_path)
    p = make_preset(preset, k_ha, k_vlad)
    results = evaluate_sequences(Path(dir_a), Path(dir_b), Path(out), rows, p, jobs=jobs,
                                 seed=seed, tolerance=tolerance, backend=backend,
                                 scheduler=scheduler, ground_truth=ground_truth,
                                 seqslam_length=seqslam_length, window_policy=window_policy)
    return write_sequence_report(results, Path(out))
