"""Synthetic world: frames rendered per second (208x117, 1280x720) and the time of ``generate(scale="mini")``."""

from __future__ import annotations

import os
import resource
import shutil
import time
from pathlib import Path

import numpy as np


def _render_rate(width: int, height: int, frames: int) -> tuple[float, float, float]:
    """(scene build s, ray-cast frames/s, ray-cast + camera response frames/s) on one core.

    Rates are per CPU second of this process, so other load on the machine
    does not change them much.
    """
    import cv2

    from edge.synth.motion import walk
    from edge.synth.profiles import HANDHELD, Response
    from edge.synth.render import Intrinsics, Renderer
    from edge.synth.scene import build_scene
    from edge.synth.world import RSM_LENGTHS, build_corridor, pass_conditions

    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    spec = build_corridor(0, RSM_LENGTHS[0], seed=0)
    traj = walk(spec.length, HANDHELD, rng)
    start = time.process_time()
    scene = build_scene(spec, pass_conditions(spec, 0, 0, traj.duration, traj.position))
    build = time.process_time() - start
    renderer = Renderer(scene, Intrinsics(width, height, HANDHELD.hfov_deg))
    response = Response(HANDHELD, width, height, rng)
    times = np.linspace(1.0, traj.duration - 1.0, frames)
    renderer.render(traj.pose(times[0]), times[0])
    start = time.process_time()
    for t in times:
        renderer.render(traj.pose(t), t)
    cast = frames / (time.process_time() - start)
    start = time.process_time()
    for t in times:
        response(renderer.render(traj.pose(t), t), t, (0.5, 0.0))
    full = frames / (time.process_time() - start)
    return build, cast, full


def run(work: Path) -> None:
    from edge.synth import generate

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    print(f"{'figure':<44} {'value':>12}")
    for (w, h), n in (((208, 117), 200), ((1280, 720), 20)):
        build, cast, full = _render_rate(w, h, n)
        print(f"{'scene build (C1, 57.9 m), CPU s':<44} {build:>12.2f}")
        print(f"{f'ray cast {w}x{h}, frames/CPU-s':<44} {cast:>12.1f}")
        print(f"{f'ray cast + camera {w}x{h}, frames/CPU-s':<44} {full:>12.1f}")
    out = work / "mini"
    shutil.rmtree(out, ignore_errors=True)
    os.environ.setdefault("EDGE_PROGRESS", "0")
    jobs = os.cpu_count() or 1
    load = os.getloadavg()[0]
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    paths = generate(out, scale="mini", jobs=jobs)
    took = time.perf_counter() - start
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    frames = 0
    from edge.passes import open_pass

    for p in paths:
        with open_pass(p) as r:
            frames += len(r)
    print(f"{f'generate(scale=mini), {len(paths)} passes, jobs={jobs}, s':<44} {took:>12.1f}")
    print(f"{'  CPU seconds in the workers':<44} {cpu:>12.1f}")
    print(f"{'  ... over the cores, s (an idle machine)':<44} {cpu / jobs:>12.1f}")
    print(f"{'  load average before the run':<44} {load:>12.2f}")
    print(f"{'  frames written':<44} {frames:>12d}")
    print(f"{'  frames/s overall (render + JPEG + PNG + db)':<44} {frames / took:>12.1f}")
    shutil.rmtree(out, ignore_errors=True)
