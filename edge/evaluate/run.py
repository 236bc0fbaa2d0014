"""Pipelines per kind of dataset: passes (synthetic, existing, RSM) and image sequences.

Each function chains the stages, then the writer, and returns the path of
``report.md``; they are what ``edge evaluate`` calls.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from edge.errors import ConfigError
from edge.evaluate.config import PRESETS, Preset, select_rows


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
) -> Path:
    """Evaluate on passes; writes ``out/results.json``, ``out/report.md``, ``out/figures``."""
    from edge.evaluate.dataset import list_passes, prepare_world
    from edge.evaluate.pipeline import evaluate
    from edge.evaluate.report import write_report

    rows = select_rows(methods)
    p = make_preset(preset, k_ha, k_vlad)
    out = Path(out)
    start = time.perf_counter()
    t0 = time.perf_counter()
    folder = prepare_world(out, synthetic=synthetic, world=world, rsm=rsm, seed=seed)
    world_s = time.perf_counter() - t0
    wanted = [r.strip() for r in routes.split(",") if r.strip()] or None
    passes = list_passes(folder, wanted)
    results = evaluate(out, passes, rows, p, jobs=jobs, seed=seed, route_id=route_id)
    source = (f"synthetic world ({synthetic}) in {folder}" if synthetic
              else f"RSM dataset {rsm}" if rsm else f"passes under {folder}")
    return write_report(results, out, source=source, preset_name=preset,
                        extra_timings={"world": world_s, "total": time.perf_counter() - start})


def run_sequences(
    dir_a: Path, dir_b: Path, out: Path, methods: str = "", preset: str = "mini",
    k_ha: int | None = None, k_vlad: int | None = None, jobs: int = 1, seed: int = 0,
    tolerance: int = 2,
) -> Path:
    """Place recognition between two corresponding sequences; returns ``out/report.md``."""
    from edge.evaluate.sequences import evaluate_sequences, write_sequence_report

    rows = select_rows(methods)
    p = make_preset(preset, k_ha, k_vlad)
    results = evaluate_sequences(Path(dir_a), Path(dir_b), Path(out), rows, p, jobs=jobs,
                                 seed=seed, tolerance=tolerance)
    return write_sequence_report(results, Path(out))
