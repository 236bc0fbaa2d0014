"""Kernels agree with edge.scoring; the report writer turns a results file into the table."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge import scoring
from edge.errors import ConfigError, EvaluationError
from edge.evaluate.config import PAPER_TABLE4, ROWS, select_rows
from edge.evaluate.kernels import best_zscore, kernel
from edge.evaluate.protocol import summarise
from edge.evaluate.report import expected_random_auc, render_markdown


@pytest.mark.parametrize("name", ["chi2", "hellinger", "euclidean"])
def test_kernel_rows_equal_edge_scoring(name):
    rng = np.random.default_rng(4)
    q = rng.poisson(0.7, (5, 30)).astype(np.float32)
    db = rng.poisson(0.7, (40, 30)).astype(np.float32)
    if name != "chi2":
        q -= 0.5
        db -= 0.5
    K = kernel(name, q, db)
    assert K.shape == (5, 40)
    for i in range(5):
        np.testing.assert_allclose(K[i], scoring.score(name, q[i], db), rtol=1e-4, atol=1e-5)


def test_kernel_refuses_mismatched_encodings():
    with pytest.raises(EvaluationError, match="same vocabulary"):
        kernel("chi2", np.ones((2, 3)), np.ones((4, 5)))


def test_best_zscore_picks_the_peaked_row():
    # one clear peak among ten: (0.9 - 0.18) / 0.24 = 3 standard deviations
    peaked = np.r_[0.9, np.full(9, 0.1)][None, :]
    assert best_zscore(peaked)[0] == pytest.approx(3.0)
    # the same best score among many near-best ones stands out less
    crowded = np.linspace(0.9, 0.45, 10)[None, :]
    assert best_zscore(crowded)[0] < 2.0
    assert best_zscore(np.zeros((1, 4)))[0] == 0.0


def test_rows_are_the_papers_table_plus_random():
    labels = [r.label for r in ROWS]
    assert labels[:-1] == list(PAPER_TABLE4)
    assert labels[-1] == "RANDOM"
    assert [r.label for r in select_rows("sift:vlad,random")] == ["SIFT Hellinger", "RANDOM"]
    with pytest.raises(ConfigError, match="unknown method 'surf'"):
        select_rows("surf")
    with pytest.raises(ConfigError, match="no encoding 'vlad'"):
        select_rows("lw_color:vlad")


def _results():
    rng = np.random.default_rng(0)
    good = summarise(rng.exponential(120.0, 500), runs=50, draws=2000).to_dict()
    rand = summarise(rng.uniform(0, 1000, 500), runs=50, draws=2000).to_dict()
    row = {"label": "SF_GABOR chi2", "method": "sf_gabor", "encoding": "ha", "scoring": "chi2",
           "status": "ok", "settings": {"all": good, "same": good, "all+filter": good},
           "per_route_mean_cm": {"C1": 118.0}, "pass_mean_std_cm": 12.5, "n_query_passes": 2,
           "route_id": {"frame_accuracy": 0.9, "frames": 500, "pass_accuracy": 1.0, "passes": 2},
           "matches": []}
    rnd = {**row, "label": "RANDOM", "method": "random", "encoding": "random", "scoring": "random",
           "settings": {"all": rand}}
    missing = {"label": "HOG3D chi2", "method": "hog3d", "encoding": "ha", "scoring": "chi2",
               "status": "descriptor hog3d is not available in this build (edge.descriptors.hog3d)"}
    meta = {"passes": [{"route": "C1", "pass_id": f"C1_P0{i}", "device": "handheld", "path": "x",
                        "n_frames": 250, "length_m": 30.0} for i in (1, 2)],
            "routes": ["C1"], "preset": {"k_ha": 400, "k_vlad": 32, "frames_per_pass": 40,
                                         "descriptors_per_frame": 100, "kmeans_iterations": 20},
            "seed": 0, "timings_s": {"encodings": 12.0}, "kernel_query": "C1_P01"}
    return {"meta": meta, "rows": [row, missing, rnd]}, good


def test_report_table_comes_from_the_results_file(tmp_path):
    results, good = _results()
    (tmp_path / "results.json").write_text(json.dumps(results))
    text = render_markdown(json.loads((tmp_path / "results.json").read_text()), source="test")
    line = next(x for x in text.splitlines() if x.startswith("| SF_GABOR | chi2 |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2] == f"{good['mean_cm']:.1f}" and cells[3] == f"{good['std_cm']:.1f}"
    assert cells[4] == f"{good['auc_min']:.2f}" and cells[5] == f"{good['auc_max']:.2f}"
    assert cells[8:] == ["130.6", "38.8", "96.40-96.75"]
    hog = next(x for x in text.splitlines() if x.startswith("| HOG3D | chi2 |"))
    assert "not run: descriptor hog3d is not available" in hog and "419.6" in hog
    assert "90.0 % of 500" in text  # route identification
    assert "RANDOM's AUC" in text


def test_expected_random_auc_weights_routes_by_frames():
    results, _ = _results()
    from edge.evaluate.protocol import expected_auc, random_error_cdf

    assert expected_random_auc(results) == pytest.approx(expected_auc(random_error_cdf(30.0)))


def test_evaluation_encoders_are_the_device_encoders(tmp_path):
    from edge.encodings import ha_encode, vlad_encode
    from edge.evaluate.features import encoder_session
    from edge.evaluate.vocabularies import VocabRef
    from edge.vocab.model import Vocabulary

    rng = np.random.default_rng(8)
    d = np.abs(rng.standard_normal((300, 136))).astype(np.float32)
    d[:5] = 0.0  # zero-norm descriptors are not counted, as on the device
    enc = []
    for i, (kind, k) in enumerate((("ha", 20), ("vlad", 6), ("ha", 9))):
        words = rng.standard_normal((k, 136)).astype(np.float32)
        path = Vocabulary(words, "sf_gabor", ["C1_P02"], "C1").save(tmp_path / f"v{i}.npz")
        ref = VocabRef(name=f"v{i}", encoding=kind, path=str(path), key=f"k{i}")
        enc.append((encoder_session("sf_gabor", ref).run(None, {"descriptors": d})[0], words))
    np.testing.assert_array_equal(enc[0][0], ha_encode(d, enc[0][1]))
    np.testing.assert_allclose(enc[1][0], vlad_encode(d, enc[1][1]), atol=1e-6)
    np.testing.assert_array_equal(enc[2][0], ha_encode(d, enc[2][1]))
    assert enc[0][0].sum() == 295
