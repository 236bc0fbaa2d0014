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


def test_identity_of_sequences_of_different_lengths_is_refused(tmp_path):
    a, b = _sequences(tmp_path, n=6, shift=1)
    with pytest.raises(EvaluationError, match="query folder has 5 images and the reference "
                       "folder 6.*--ground-truth"):
        evaluate_sequences(a, b, tmp_path / "out", select_rows("random"), TINY)
    assert not (tmp_path / "out" / "sequences").exists()  # refused before any import


def _rows():
    """LW_COLOR (no vocabulary, the fastest real row) where it runs, and RANDOM."""
    return select_rows("lw_color,random" if method_status("lw_color") is None else "random")


def test_unequal_lengths_with_a_correspondence_csv(tmp_path):
    """7 queries re-photographed at places 5..11 of a 16-frame reference."""
    a, _ = _sequences(tmp_path, n=16)
    b = tmp_path / "queries"
    b.mkdir()
    lines = ["query,reference"]
    for k, place in enumerate(range(5, 12)):
        img = cv2.imread(str(a / f"images-{place:05d}.png"))
        cv2.imwrite(str(b / f"q{k}.png"), np.clip(img * 0.9 + 10, 0, 255).astype(np.uint8))
        lines.append(f"q{k}.png,{f'images-{place:05d}.png' if k % 2 else place}")
    (tmp_path / "pairs.csv").write_text("\n".join(lines) + "\n")
    res_path = evaluate_sequences(a, b, tmp_path / "out", _rows(), TINY, tolerance=0,
                                  ground_truth=tmp_path / "pairs.csv", seqslam_length=3)
    res = json.loads(res_path.read_text())
    assert res["meta"]["ground_truth"]["queries"] == 7
    assert res["meta"]["ground_truth"]["references"] == 16
    for r in res["rows"]:
        assert (r["queries"], r["database"]) == (7, 16)
        for variant in ("single", "filter", "seqslam"):
            v = r[variant]
            assert 0 <= v["pr_auc"] <= v["recall@1"] <= v["recall@5"] <= 1, (r["label"], variant)
            assert len(v["recall_curve"]) == 25 and v["recall_curve"][-1] == 1.0
        if r["label"] == "LW_COLOR Euclidean":
            assert r["single"]["recall@1"] >= 6 / 7  # the exact frame, tolerance 0
    text = write_sequence_report(res_path, tmp_path / "out").read_text()
    assert "correspondences pairs.csv" in text and "SeqSLAM recall@1" in text
    for png in ("pr_curves.png", "recall_at_n.png", "similarity.png"):
        assert f"]({png})" in text
        assert cv2.imread(str(tmp_path / "out" / png)) is not None, png


def _vpr_bench(root, n=12):
    """A VPR-Bench folder: references 0..n-1, queries of places n-1, n-2, ... (reversed order)."""
    rng = np.random.default_rng(5)
    (root / "ref").mkdir(parents=True)
    (root / "query").mkdir()
    places = [cv2.resize(rng.integers(0, 256, (6, 8, 3)).astype(np.uint8), (48, 24),
                         interpolation=cv2.INTER_LINEAR) for _ in range(n)]
    rows = np.empty((n - 2, 2), dtype=object)
    for i, img in enumerate(places):
        cv2.imwrite(str(root / "ref" / f"{i:07d}.jpg"), img)
    for q in range(n - 2):
        place = n - 1 - q
        cv2.imwrite(str(root / "query" / f"{q:07d}.jpg"),
                    np.clip(places[place] * 0.85 + 15, 0, 255).astype(np.uint8))
        rows[q] = [q, [place - 1, place] if place else [place]]
    np.save(root / "ground_truth_new.npy", rows)
    return root


def test_cli_end_to_end_on_a_tiny_vpr_bench_folder(tmp_path, capsys):
    from edge.cli import main

    root = _vpr_bench(tmp_path / "tiny")
    methods = "sf_gabor:ha,random" if method_status("sf_gabor") is None else "random"
    code = main(["evaluate", "--vpr-bench", str(root), "--out", str(tmp_path / "out"),
                 "--methods", methods, "--k-ha", "4", "--seqslam-length", "3"])
    assert code == 0
    report = (tmp_path / "out" / "report.md").read_text()
    assert capsys.readouterr().out.strip().endswith("report.md")
    assert "VPR-Bench ground_truth_new.npy" in report and "(12 frames); queries" in report
    res = json.loads((tmp_path / "out" / "sequence_results.json").read_text())
    assert res["meta"]["queries"]["pass_id"] == "B_tiny-query"
    assert {r["label"] for r in res["rows"]} >= {"RANDOM"}
    assert all(r["status"] == "ok" for r in res["rows"])
    assert (tmp_path / "out" / "similarity.png").is_file()


def test_cli_refuses_malformed_ground_truth_in_one_line(tmp_path, capsys):
    from edge.cli import main

    a, b = _sequences(tmp_path, n=6)
    bad = tmp_path / "gt.npy"
    np.save(bad, np.zeros((6, 5)))
    code = main(["evaluate", "--sequences", str(a), str(b), "--out", str(tmp_path / "out"),
                 "--methods", "random", "--ground-truth", str(bad)])
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith("edge: error: ") and str(bad) in err and "(6, 6)" in err
    assert "Traceback" not in err
    root = _vpr_bench(tmp_path / "broken")
    (root / "ground_truth_new.npy").unlink()
    code = main(["evaluate", "--vpr-bench", str(root), "--out", str(tmp_path / "out2")])
    assert code == 1 and "lacks ground_truth_new.npy" in capsys.readouterr().err
    code = main(["evaluate", "--world", str(tmp_path), "--out", str(tmp_path / "out3"),
                 "--ground-truth", str(bad)])
    assert code == 1 and "--ground-truth belongs to --sequences" in capsys.readouterr().err


def test_fast_path_rows_beside_their_exact_row(tmp_path):
    """--fast-path: the HA / chi2 row through the word cells, and with the projected query."""
    from edge.evaluate.config import add_fast_rows

    assert method_status("sf_gabor") is None, "SF_GABOR ships with its graph in every build"
    a, b = _sequences(tmp_path, n=20)
    rows = add_fast_rows(select_rows("sf_gabor:ha"), "sf_gabor")
    assert [r.label for r in rows] == ["SF_GABOR chi2", "SF_GABOR chi2 fast",
                                       "SF_GABOR chi2 fast+projected"]
    res_path = evaluate_sequences(a, b, tmp_path / "out", rows, TINY, jobs=1)
    res = {r["label"]: r for r in json.loads(res_path.read_text())["rows"]}
    assert set(res) == {r.label for r in rows}
    exact, fast = res["SF_GABOR chi2"], res["SF_GABOR chi2 fast"]
    assert all(r["status"] == "ok" for r in res.values())
    for r in res.values():
        assert 0 <= r["recall@1"] <= r["recall@5"] <= 1
    # the same words searched in cells: the same places found, give or take a few
    assert abs(fast["recall@1"] - exact["recall@1"]) <= 0.25
    enc = sorted(p.name for p in (tmp_path / "out" / "cache" / "encodings").rglob("*.npy"))
    assert any("-cells" in n for n in enc), enc
    text = write_sequence_report(res_path, tmp_path / "out").read_text()
    assert "| SF_GABOR chi2 fast |" in text and "| SF_GABOR chi2 fast+projected |" in text


def test_window_policy_still_describes_each_frame_by_itself(tmp_path):
    """--window-policy still: a space-time method sees only the frame; its cache is its own."""
    from edge.descriptors.temporal import window_indices
    from edge.evaluate.features import frame_windows

    assert window_indices(10, 3, 5, "still").tolist() == [3, 3, 3, 3, 3]
    assert (frame_windows(6, 3, "st_gauss", "still") == np.arange(6)[:, None]).all()
    assert method_status("st_gauss") is None, "ST_GAUSS ships with its graph in every build"
    a, b = _sequences(tmp_path, n=12)
    rows = select_rows("st_gauss:ha")
    out = tmp_path / "out"
    both = {}
    for policy in ("consecutive", "still"):
        res = json.loads(evaluate_sequences(a, b, out, rows, TINY, window_policy=policy)
                         .read_text())
        both[policy] = res
        assert res["meta"]["window_policy"] == policy and res["meta"]["windows"] == {"st_gauss": 21}
        text = write_sequence_report(out / "sequence_results.json", out).read_text()
        assert ("--window-policy still describes" in text) == (policy == "consecutive")
        assert ("each window is the encoded frame repeated" in text) == (policy == "still")
    encodings = list((out / "cache" / "encodings" / "st_gauss").rglob("*.npy"))
    assert len(encodings) == 4, "each policy keeps its own encodings of both sequences"
    with pytest.raises(Exception, match="--window-policy 'sideways'"):
        evaluate_sequences(a, b, out, rows, TINY, window_policy="sideways")


def test_window_policy_is_refused_for_passes(tmp_path, capsys):
    from edge.cli import main

    code = main(["evaluate", "--synthetic", "mini", "--out", str(tmp_path / "o"),
                 "--window-policy", "still"])
    assert code == 1 and "--window-policy belongs to --sequences" in capsys.readouterr().err


def test_ground_truth_given_with_a_vpr_bench_folder_replaces_its_own(tmp_path, capsys):
    """--ground-truth beside --vpr-bench: the given matrix is the one judged, not the shipped file."""
    from edge.cli import main

    root = _vpr_bench(tmp_path / "tiny")
    matrix = np.zeros((10, 12), dtype=np.uint8)
    matrix[np.arange(10), np.arange(10)] = 1          # another truth: query q at reference q
    np.save(tmp_path / "other.npy", matrix)
    code = main(["evaluate", "--vpr-bench", str(root), "--out", str(tmp_path / "out"),
                 "--methods", "random", "--ground-truth", str(tmp_path / "other.npy"),
                 "--seqslam-length", "3", "--fast-path", "none"])
    assert code == 0, capsys.readouterr().err
    res = json.loads((tmp_path / "out" / "sequence_results.json").read_text())
    gt = res["meta"]["ground_truth"]
    assert "other.npy" in gt["source"] and "ground_truth_new" not in gt["source"]
    pairs = np.load(gt["pairs"])
    assert pairs["queries"].tolist() == list(range(10))
    assert pairs["references"].tolist() == list(range(10))
