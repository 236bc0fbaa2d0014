"""The batch engine: one small evaluation on 1 and on 2 local Dask workers, wall time and speed-up.

The world is one corridor of the mini synthetic site (10 passes), the rows
SF_GABOR chi2 and SIFT Hellinger with the mini preset, every other frame.
Each run starts from an empty cache, so both do the same work; the world is
made once and shared.  Printed per run: wall seconds of the evaluation
(world excluded), CPU seconds of its tasks (the sum over workers), their
sgemm-GFLOP (CPU s x this core's sgemm GFLOPS, measured in the same run),
and the speed-up of 2 workers over 1.  On a machine with two cores the
speed-up is bounded by 2 and by the longest task of each stage.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

ROWS = "sf_gabor:ha,dsift:vlad"


def _evaluate(out: Path, world: Path, jobs: int) -> tuple[float, dict]:
    from edge.batch import open_engine
    from edge.evaluate.config import PRESETS, select_rows
    from edge.evaluate.dataset import list_passes
    from edge.evaluate.pipeline import evaluate

    shutil.rmtree(out, ignore_errors=True)
    passes = list_passes(world)
    t0 = time.perf_counter()
    with open_engine(jobs) as engine:
        res = evaluate(out, passes, select_rows(ROWS), PRESETS["mini"], jobs=jobs, seed=0,
                       frame_stride=2, engine=engine, log=lambda *_: None)
    wall = time.perf_counter() - t0
    return wall, json.loads(Path(res).read_text())


def run(work: Path) -> None:
    import os

    from edge.evaluate.dataset import prepare_world
    from edge.evaluate.plan import sgemm_gflops

    os.environ.setdefault("EDGE_PROGRESS", "0")
    work.mkdir(parents=True, exist_ok=True)
    world = prepare_world(work / "site", synthetic="mini", corridors=1, seed=0, jobs=2)
    gflops = sgemm_gflops()
    print(f"core: sgemm {gflops:.1f} GFLOPS (float32 512^3, 1 thread, CPU time)")
    print(f"evaluation: 1 corridor x 10 passes of the mini world, rows {ROWS}, preset mini, "
          "stride 2, empty cache each run")
    print(f"{'workers':>8}{'wall s':>10}{'task CPU s':>12}{'sgemm-GFLOP':>13}{'speed-up':>10}")
    walls = {}
    results = {}
    for jobs in (1, 2):
        wall, res = _evaluate(work / f"jobs{jobs}", world, jobs)
        cpu = sum(k["cpu_s"] for k in res["meta"]["task_costs"].values())
        walls[jobs] = wall
        results[jobs] = json.dumps(res["rows"], sort_keys=True).replace(str(work / f"jobs{jobs}"), "")
        speed = walls[1] / wall
        print(f"{jobs:>8}{wall:>10.1f}{cpu:>12.1f}{cpu * gflops:>13.0f}{speed:>10.2f}")
    same = results[1] == results[2]
    print(f"tables of 1 and 2 workers identical: {same}")
