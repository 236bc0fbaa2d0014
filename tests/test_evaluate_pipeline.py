"""The whole evaluation on a tiny hand-built world of passes: stages, cache, report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.evaluate.config import Preset, Row, select_rows
from edge.evaluate.dataset import list_passes
from edge.evaluate.pipeline import evaluate, method_status
from edge.evaluate.report import write_report

TINY = Preset(k_ha=64, k_vlad=4, frames_per_pass=4, descriptors_per_frame=40, kmeans_iterations=5)


def _world(root, routes=("C1", "C2"), passes=4, frames=14):
    """Corridors as panoramas; a frame is the crop at its position, with noise and lighting."""
    import cv2

    from edge.passes import PassWriter

    rng = np.random.default_rng(0)
    for route in routes:
        base = rng.integers(0, 256, size=(117, 60, 3)).astype(np.float32)
        pano = cv2.resize(base, (208 * 6, 117), interpolation=cv2.INTER_CUBIC)
        for k in range(passes):
            pid = f"{route}_P{k + 1:02d}"
            meta = {"route": route, "pass_id": pid, "site": "tiny",
                    "device_profile": "handheld" if k % 2 == 0 else "headworn"}
            with PassWriter(root / route / f"{pid}.pass", meta, thumb_codec="raw",
                            durable=False) as w:
                pos = np.linspace(0.0, 10.0, frames) + rng.uniform(-0.1, 0.1, frames)
                pos = np.clip(pos, 0, 10)
                for i, x in enumerate(pos):
                    col = int(x / 10.0 * (pano.shape[1] - 208))
                    img = pano[:, col:col + 208] * (0.8 + 0.1 * k) + rng.normal(0, 6, (117, 208, 3))
                    w.add_frame(np.clip(img, 0, 255).astype(np.uint8), 10.0 + i * 0.5,
                                1.7e9 + i * 0.5)
                w.set_positions(pos)
    return root


@pytest.fixture(scope="module")
def tiny_world(tmp_path_factory):
    return _world(tmp_path_factory.mktemp("world"))


def _rows():
    rows = [Row("random", "random", "random")]
    if method_status("dsift") is None:
        rows += select_rows("dsift")
    return rows


def test_list_passes_reads_routes_devices_and_lengths(tiny_world):
    passes = list_passes(tiny_world)
    assert [p.pass_id for p in passes][:2] == ["C1_P01", "C1_P02"]
    assert {p.device for p in passes} == {"handheld", "headworn"}
    assert all(p.n_frames == 14 and 9.5 < p.length_m <= 10 for p in passes)
    assert len(list_passes(tiny_world, ["C2"])) == 4


def test_evaluate_end_to_end_and_cached(tiny_world, tmp_path):
    assert method_status("dsift") is None
    passes = list_passes(tiny_world)
    from edge.descriptors import METHOD_NAMES

    missing = [m for m in METHOD_NAMES if method_status(m) is not None][:1]
    rows = _rows() + [Row(m, "ha", "chi2") for m in missing]
    res_path = evaluate(tmp_path, passes, rows, TINY, jobs=2, seed=0)
    res = json.loads(res_path.read_text())
    by = {r["label"]: r for r in res["rows"]}
    sift = by["SIFT chi2"]
    assert sift["status"] == "ok" and sift["n_query_passes"] == 8
    s = sift["settings"]["all"]
    assert s["n"] == 8 * 14
    # panoramas are distinct and crops repeat across passes: SIFT must beat RANDOM clearly
    assert s["mean_cm"] < 0.5 * by["RANDOM"]["settings"]["all"]["mean_cm"]
    vlad = by["SIFT Hellinger"]
    assert vlad["settings"]["all"]["mean_cm"] < 0.2 * by["RANDOM"]["settings"]["all"]["mean_cm"]
    assert vlad["route_id"]["frame_accuracy"] > 0.75
    # one filter over both routes, route not given: finds the route and the position
    assert vlad["route_id"]["filter_frame_accuracy"] > 0.75
    assert vlad["route_id"]["filter_mean_cm_when_right"] < 200
    assert by["RANDOM"]["route_id"]["frame_accuracy"] < 0.75
    rnd = by["RANDOM"]["settings"]["all"]
    assert rnd["auc_min"] - 2 < by["RANDOM"]["expected_auc"] < rnd["auc_max"] + 2
    assert set(sift["settings"]) >= {"all", "same", "cross"}
    for m in missing:  # a descriptor not in this build is reported, never given numbers
        row = by[Row(m, "ha", "chi2").label]
        assert row["status"].startswith(f"descriptor {m}") and "settings" not in row
    # leave-one-journey-out holds in every vocabulary used
    from edge.vocab.model import Vocabulary

    vocabs = list((tmp_path / "cache" / "vocabularies").rglob("*.npz"))
    assert len(vocabs) == 2 * 4 * 2  # routes x held-out passes x (ha, vlad)
    for v in vocabs:
        voc = Vocabulary.load(v)
        held = v.name.split("-minus-")[1].split("-")[0]
        assert held not in voc.trained_on and len(voc.trained_on) == 3
    # a rerun reuses every cached stage
    stamp = {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").rglob("*.np*")}
    evaluate(tmp_path, passes, rows, TINY, jobs=1, seed=0)
    assert stamp == {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").rglob("*.np*")}
    # cache keys do not depend on where the output folder is: a copy is reused as it is
    import shutil

    moved = tmp_path / "moved"
    shutil.copytree(tmp_path / "cache", moved / "cache")
    before = sorted(p.relative_to(moved) for p in (moved / "cache").rglob("*.np*"))
    evaluate(moved, passes, rows, TINY, jobs=1, seed=0)
    assert sorted(p.relative_to(moved) for p in (moved / "cache").rglob("*.np*")) == before
    report = write_report(res_path, tmp_path, source="tiny world", preset_name="tiny")
    text = report.read_text()
    assert "| SIFT | chi2 |" in text
    assert all(f"not run: descriptor {m}" in text for m in missing)
    for name in ("cdf.png", "kernel.png", "trajectories.png", "settings.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 5000


def test_frame_stride_evaluates_every_other_frame(tiny_world, tmp_path):
    passes = list_passes(tiny_world)
    res = json.loads(evaluate(tmp_path, passes, [Row("random", "random", "random")], TINY,
                              frame_stride=2, route_id=False).read_text())
    row = res["rows"][0]
    assert res["meta"]["frame_stride"] == 2
    assert row["settings"]["all"]["n"] == 8 * 7 and row["route_id"] is None
    z = np.load(row["matches"][0]["path"])
    assert len(z["q_pos"]) == 7 and len(z["db_pos"]) == 3 * 7


def test_unknown_route_names_the_routes_present(tiny_world):
    from edge.errors import EvaluationError

    with pytest.raises(EvaluationError, match="C9 have no complete pass.*present: C1, C2"):
        list_passes(tiny_world, ["C9"])
