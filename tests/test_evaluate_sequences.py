"""Place recognition between two small image sequences with identity correspondence."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from edge.errors import EvaluationError
from edge.evaluate.config import Preset, select_rows
from edge.evaluate.pipeline import method_status
from edge.evaluate.sequences import evaluate_sequences, write_sequence_report

TINY = Preset(k_ha=16, k_vlad=4, frames_per_pass=3, descriptors_per_frame=50, kmeans_iterations=5)


def _sequences(tmp_path, n=16, shift=0):
    """B is A re-photographed: the same places with noise and a lighting change."""
    rng = np.random.default_rng(1)
    a, b = tmp_path / "summer", tmp_path / "winter"
    a.mkdir()
    b.mkdir()
    for i in range(n):
        img = cv2.resize(rng.integers(0, 256, (8, 16, 3)).astype(np.uint8), (64, 32),
                         interpolation=cv2.INTER_LINEAR)
        other = np.clip(img * 0.8 + 20 + rng.normal(0, 5, img.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(a / f"images-{i:05d}.png"), img)
        if i < n - shift:
            cv2.imwrite(str(b / f"images-{i:05d}.png"), other)
    return a, b


def test_recall_and_pr_auc_of_a_recognisable_pair(tmp_path):
    a, b = _sequences(tmp_path)
    rows = select_rows("random")
    if method_status("lw_color") is None:
        rows = select_rows("lw_color,random")
    res_path = evaluate_sequences(a, b, tmp_path / "out", rows, TINY, jobs=1)
    res = {r["label"]: r for r in json.loads(res_path.read_text())["rows"]}
    assert res["RANDOM"]["queries"] == 16 and res["RANDOM"]["database"] == 16
    for label, r in res.items():
        assert 0 <= r["recall@1"] <= r["recall@5"] <= 1
        if label == "LW_COLOR Euclidean":
            # distinct places, mild appearance change: the right frame is found
            assert r["recall@1"] >= 0.8 and r["pr_auc"] >= 0.7, label
    text = write_sequence_report(res_path, tmp_path / "out").read_text()
    assert "| RANDOM |" in text and "+-2 frames" in text


def test_sequences_of_different_lengths_are_refused(tmp_path):
    a, b = _sequences(tmp_path, n=6, shift=1)
    with pytest.raises(EvaluationError, match="6 and 5 frames"):
        evaluate_sequences(a, b, tmp_path / "out", select_rows("random"), TINY)
