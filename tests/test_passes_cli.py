"""``edge pass info|validate|recover|export``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.cli import main
from edge.passes import PassWriter, open_pass

pytestmark = pytest.mark.device


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")


def _record(path, n=5, finish=True, route="C2", pass_id="C2_P05", size=(117, 208)):
    rng = np.random.default_rng(0)
    w = PassWriter(path, {"route": route, "pass_id": pass_id, "metres_per_tick": 0.1})
    for k in range(n):
        w.add_wheel(k * 0.1, 3 * k)
        w.add_frame(rng.integers(0, 256, (*size, 3), dtype=np.uint8), k * 0.1, 1e9 + k * 0.1)
    if finish:
        w.close()
    else:
        w.abandon()
    return path


def test_info_text_and_json(tmp_path, capsys):
    path = _record(tmp_path / "a.pass")
    assert main(["pass", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "frames    5" in out and "complete  yes" in out and "length    1.20 m" in out
    assert "fps       10.00 measured" in out and '"C2_P05"' in out
    assert main(["pass", "info", "--json", str(path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["summary"]["frames"] == 5 and doc["meta"]["route"] == "C2"
    assert doc["summary"]["duration_s"] == pytest.approx(0.4)


def test_validate_recover_cycle(tmp_path, capsys):
    path = _record(tmp_path / "b.pass", finish=False)
    assert main(["pass", "validate", str(path)]) == 1
    err = capsys.readouterr().err
    assert "incomplete" in err and "edge: error:" in err
    assert main(["pass", "recover", str(path)]) == 0
    assert "recovered: 5 frames, ground truth from wheel" in capsys.readouterr().out
    assert main(["pass", "recover", str(path)]) == 0
    assert "already complete" in capsys.readouterr().out
    assert main(["pass", "validate", str(path)]) == 0
    assert capsys.readouterr().out.strip().endswith(": ok")


def test_export_rsm_layout(tmp_path, capsys):
    path = _record(tmp_path / "c.pass")
    out = tmp_path / "rsm"
    assert main(["pass", "export", str(path), "--out", str(out)]) == 0
    frames = sorted((out / "C2" / "videos" / "5" / "frames_resized_w208p").iterdir())
    assert [f.name for f in frames] == [f"{i:05d}.jpg" for i in range(1, 6)]
    lines = (out / "ground_truth_C2_P5.csv").read_text().splitlines()
    assert lines[0] == "Filename,position"
    assert lines[1:3] == ["00001.jpg,0.00", "00002.jpg,30.00"]
    with open_pass(path) as p:  # 208 x 117 frames are copied byte for byte
        assert frames[1].read_bytes() == p.jpeg(1)
    assert main(["pass", "export", str(path), "--out", str(out)]) == 1
    assert "already holds files" in capsys.readouterr().err


def test_export_resizes_larger_frames_and_takes_numbers(tmp_path):
    import cv2

    path = _record(tmp_path / "d.pass", n=2, route="hall", pass_id="x", size=(240, 416))
    out = tmp_path / "rsm"
    assert main(["pass", "export", str(path), "--out", str(out), "--corridor", "7",
                 "--pass", "3"]) == 0
    img = cv2.imread(str(out / "C7" / "videos" / "3" / "frames_resized_w208p" / "00002.jpg"))
    assert img.shape == (117, 208, 3)
    assert (out / "ground_truth_C7_P3.csv").is_file()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["pass", "info", "{tmp}/missing.pass"], "no pass at"),
        (["pass", "validate", "{tmp}/missing.pass"], "no pass at"),
        (["pass", "recover", "{tmp}/missing.pass"], "no pass at"),
        (["pass", "export", "{tmp}/e.pass", "--out", "{tmp}/o"], "give --corridor and --pass"),
    ],
)
def test_bad_input_exits_1_with_one_line(tmp_path, capsys, argv, message):
    _record(tmp_path / "e.pass", n=2, route="hall", pass_id="x")
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge: error:") and message in err and "Traceback" not in err


@pytest.mark.parametrize("sub", ["info", "validate", "recover", "export"])
def test_every_command_has_help(sub, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["pass", sub, "--help"])
    assert exc.value.code == 0
    assert "PASS" in capsys.readouterr().out


def test_export_refuses_frame_positions_and_missing_ground_truth(tmp_path, capsys):
    w = PassWriter(tmp_path / "seq.pass", {"route": "C1", "pass_id": "C1_P01",
                                           "position_unit": "frame"})
    w.add_frame(np.zeros((8, 8, 3), np.uint8), 0, 0)
    w.set_positions([0])
    w.close()
    assert main(["pass", "export", str(tmp_path / "seq.pass"), "--out", str(tmp_path / "o")]) == 1
    assert "not metres" in capsys.readouterr().err
    _record(tmp_path / "open.pass", finish=False)
    assert main(["pass", "export", str(tmp_path / "open.pass"), "--out", str(tmp_path / "o")]) == 1
    assert "no ground truth: it is incomplete" in capsys.readouterr().err
