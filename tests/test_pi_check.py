"""``make pi-check`` (tools/pi_check): the pieces that need neither root nor emulation."""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tools"))

from pi_check import compare, rootfs, steps, suite  # noqa: E402
from pi_check.frames import RecordingMatcher  # noqa: E402
from pi_check.run import parse  # noqa: E402

#: What the device does not install (pyproject's extras), so a device test may not need it
#: at import.
NOT_ON_THE_DEVICE = {"onnx", "sklearn", "scipy", "dask", "distributed", "matplotlib", "tqdm",
                     "hypothesis", "bokeh", "pytest_xdist", "xdist"}


def _replay(folder: Path, best: list[tuple[str, int, float]], encodings: np.ndarray) -> Path:
    folder.mkdir(parents=True)
    rows = []
    for i, (pass_id, frame, pos) in enumerate(best):
        m = {"pass_id": pass_id, "frame_idx": frame, "route": "C1", "position_m": pos, "score": 1.0}
        rows.append({"frame": i, "truth_m": 0.0, "best": m, "top5": [m],
                     "filtered": {"route": "C1", "position_m": pos + 0.5}, "seconds": 0.1})
    (folder / "replay.json").write_text(json.dumps(
        {"pass": "C1_P03", "frames": len(rows), "rows": rows, "seconds_per_frame": 0.1,
         "versions": {"machine": "x"}}))
    np.save(folder / "encodings.npy", encodings.astype(np.float32))
    return folder


def test_identical_replays_compare_identical(tmp_path):
    enc = np.random.default_rng(0).random((3, 8))
    best = [("C1_P01", 4, 1.5), ("C1_P01", 5, 1.9), ("C1_P02", 7, 2.4)]
    r = compare.compare(_replay(tmp_path / "a", best, enc), _replay(tmp_path / "b", best, enc))
    assert r["identical_best_matches"] and r["same_best_match_frames"] == 3
    assert r["encodings_max_abs_diff"] == 0.0 and r["encodings_bitwise_identical_frames"] == 3


def test_a_different_match_and_encoding_are_counted(tmp_path):
    enc = np.random.default_rng(0).random((3, 8))
    other = enc.copy()
    other[1, 2] += 1e-3
    best = [("C1_P01", 4, 1.5), ("C1_P01", 5, 1.9), ("C1_P02", 7, 2.4)]
    moved = [best[0], ("C1_P02", 5, 1.9), best[2]]
    r = compare.compare(_replay(tmp_path / "a", best, enc), _replay(tmp_path / "b", moved, other))
    assert not r["identical_best_matches"] and r["same_best_match_frames"] == 2
    assert r["encodings_max_abs_diff"] == pytest.approx(1e-3, rel=1e-3)
    assert r["encodings_bitwise_identical_frames"] == 2


def test_device_tests_need_nothing_the_device_does_not_install():
    files = suite.device_test_files(REPO)
    assert {"test_index_store.py", "test_localize_filter.py", "test_capture_record.py"} <= set(files)
    for name in files:
        tree = ast.parse((REPO / "tests" / name).read_text())
        for node in tree.body:  # module-level imports only: a test may import lazily and skip
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            for module in names:
                assert module.split(".")[0] not in NOT_ON_THE_DEVICE, f"{name} imports {module}"


def test_a_root_is_reused_only_with_its_stamp(tmp_path):
    root = rootfs.Root(tmp_path, "bookworm")
    assert not root.cached()
    (root.path / "usr/bin").mkdir(parents=True)
    (root.path / "usr/bin/python3").touch()
    root.stamp.write_text(json.dumps(dict(root.wanted(), made="then")))
    assert root.cached()
    root.stamp.write_text(json.dumps(dict(root.wanted(), packages=["python3"])))
    assert not root.cached()


def test_steps_print_their_time_and_errors_are_one_line(capsys):
    timings = {}
    with steps.step("a step", timings) as out:
        out.append("it went well")
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].endswith("a step ...") and "it went well, done in" in printed[1]
    assert list(timings) == ["a step"]
    assert steps.fail("no debootstrap: apt-get install debootstrap") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["pi-check: error: no debootstrap: apt-get install debootstrap"]


def test_the_recording_matcher_keeps_queries_and_passes_the_rest_through():
    class Inner:
        db = "the db"

        def query(self, q, k=5, route=None):
            return ("result", k)

    m = RecordingMatcher(Inner())
    q = np.ones(3, dtype=np.float32)
    assert m.query(q, k=3) == ("result", 3) and m.db == "the db"
    q[0] = 7
    assert m.queries[0][0][0] == 1 and getattr(m, "plan", None) is None


def test_unknown_suites_are_refused(capsys):
    with pytest.raises(SystemExit):
        parse(["--suites", "buster"])
    assert "unknown suite 'buster'" in capsys.readouterr().err
    assert parse(["--suites", "trixie", "--frames", "5"]).suites == ["trixie"]


def test_without_root_it_says_to_use_sudo(monkeypatch):
    from pi_check import host

    monkeypatch.setattr(host.os, "geteuid", lambda: 1000)
    with pytest.raises(steps.PiCheckError, match="sudo make pi-check"):
        host.prepare()
