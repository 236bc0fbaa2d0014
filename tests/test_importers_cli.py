"""``edge import rsm|sequence|video``: happy paths print the passes; bad input is one line, exit 1."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.cli import main
from edge.passes import open_pass


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")


def _images(folder, n, suffix=".jpg"):
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for k in range(n):
        cv2.imwrite(str(folder / f"{k + 1:05d}{suffix}"),
                    rng.integers(0, 256, (117, 208, 3), dtype=np.uint8))


def test_import_rsm_command(tmp_path, capsys):
    root = tmp_path / "rsm"
    _images(root / "C4" / "videos" / "2" / "frames_resized_w208p", 3)
    (root / "C4").mkdir(exist_ok=True)
    (root / "C4" / "ground_truth_C4_P2.csv").write_text(
        "Filename,position\n00001.jpg,0.00\n00002.jpg,10.00\n00003.jpg,10.00\n")
    assert main(["import", "rsm", str(root), "--out", str(tmp_path / "out"),
                 "--device-profile", "handheld"]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(tmp_path / "out" / "C4" / "C4_P02.pass")]
    with open_pass(printed[0]) as p:
        assert p.positions().tolist() == [0.0, 0.1, 0.1] and p.meta["device_profile"] == "handheld"


def test_import_sequence_command(tmp_path, capsys):
    _images(tmp_path / "seq" / "a", 4, ".png")
    assert main(["import", "sequence", str(tmp_path / "seq" / "a"), "--out", str(tmp_path / "o"),
                 "--pass-id", "run1"]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "o" / "run1.pass")


def test_import_video_command(tmp_path, capsys):
    video = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5.0, (32, 32))
    for k in range(3):
        w.write(np.full((32, 32, 3), 50 * k, np.uint8))
    w.release()
    (tmp_path / "v.csv").write_text("position\n0\n1\n2\n")
    assert main(["import", "video", str(video), "--csv", str(tmp_path / "v.csv"),
                 "--out", str(tmp_path / "o")]) == 0
    with open_pass(capsys.readouterr().out.strip()) as p:
        assert p.positions().tolist() == [0.0, 1.0, 2.0]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["import", "rsm", "{tmp}/none", "--out", "{tmp}/o"], "RSM dataset folder not found"),
        (["import", "sequence", "{tmp}/none", "--out", "{tmp}/o"], "image folder not found"),
        (["import", "video", "{tmp}/none.avi", "--csv", "{tmp}/c.csv", "--out", "{tmp}/o"],
         "none.avi: video file not found"),
        (["import", "sequence", "{tmp}", "--fps", "-1", "--out", "{tmp}/o"], "fps=-1.0"),
    ],
)
def test_bad_input_exits_1(tmp_path, capsys, argv, message):
    assert main([a.format(tmp=tmp_path) for a in argv]) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge: error:") and message in err and "Traceback" not in err


@pytest.mark.parametrize("fmt", ["rsm", "sequence", "video"])
def test_every_import_has_help(fmt, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["import", fmt, "--help"])
    assert exc.value.code == 0 and "--out" in capsys.readouterr().out
