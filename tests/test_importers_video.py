"""Video importer: a small MJPG video made here, with position or timestamp CSVs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.errors import ConfigError, InputDataError
from edge.importers import import_video
from edge.passes import open_pass

N = 12


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")


@pytest.fixture
def video(tmp_path):
    path = tmp_path / "walk.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened()
    for k in range(N):
        img = np.full((48, 64, 3), 20 * k, np.uint8)
        cv2.putText(img, str(k), (10, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (255, 255, 255), 2)
        writer.write(img)
    writer.release()
    return path


def _csv(tmp_path, header, rows, name="frames.csv"):
    path = tmp_path / name
    path.write_text(header + "\n" + "".join(r + "\n" for r in rows))
    return path


def test_positions_csv(video, tmp_path):
    csv = _csv(tmp_path, "frame,position", [f"{k},{0.25 * k}" for k in range(N)])
    path = import_video(video, csv, tmp_path / "out", route="hall")
    with open_pass(path) as p:
        assert path.name == "walk.pass" and len(p) == N and p.complete
        assert np.allclose(p.positions(), 0.25 * np.arange(N))
        assert np.allclose(p.times(), np.arange(N) / 10.0)  # from the video's 10 fps
        assert (p.meta["width"], p.meta["height"]) == (64, 48)
        brightness = p.thumbnails().reshape(N, -1).mean(axis=1)
        assert np.all(np.diff(brightness) > 0)  # frames kept in order


def test_timestamps_and_wheel_log(video, tmp_path):
    times = 100.0 + 0.1 * np.arange(N) ** 1.1
    csv = _csv(tmp_path, "t", [f"{t:.6f}" for t in times])
    wheel = _csv(tmp_path, "t,ticks", ["100.0,0", "100.5,10", "102.0,40"], name="wheel.csv")
    path = import_video(video, csv, tmp_path / "out", wheel=wheel, metres_per_tick=0.02)
    with open_pass(path) as p:
        assert np.allclose(p.times(), np.round(times, 6))
        expected = np.interp(np.round(times, 6), [100.0, 100.5, 102.0], [0, 10, 40]) * 0.02
        assert np.allclose(p.positions(), expected)
        assert p.meta["gt_source"] == "wheel" and p.wheel()[1].tolist() == [0, 10, 40]


@pytest.mark.parametrize(
    "header, rows, message",
    [
        ("t,position", [f"{k * 0.1},{k}" for k in range(N - 1)], r"frames.csv: 11 rows, but .*walk.avi has more"),
        ("t,position", [f"{k * 0.1},{k}" for k in range(N + 2)], r"frames.csv: 14 rows, but .*walk.avi has 12 frames"),
        ("t,position", ["0,0", "0.2,1", "0.1,2"], r"frames.csv:4: t 0.1 is not after the previous row's 0.2"),
        ("frame,position", ["0,0", "2,1"], r"frames.csv:3: frame '2', expected 1"),
        ("t,position", ["0,0", "0.1,oops"], r"frames.csv:3: position 'oops' is not a finite"),
        ("frame", ["0"], r"frames.csv:1: header 'frame' has neither"),
        ("t,speed", ["0,1"], r"frames.csv:1: header 't,speed'"),
    ],
)
def test_malformed_csv(video, tmp_path, header, rows, message):
    csv = _csv(tmp_path, header, rows)
    with pytest.raises(InputDataError, match=message):
        import_video(video, csv, tmp_path / "out")
    assert not (tmp_path / "out" / "walk.pass").exists()


def test_missing_inputs(video, tmp_path):
    csv = _csv(tmp_path, "t", [str(k) for k in range(N)])
    with pytest.raises(InputDataError, match="has no 'position' column"):
        import_video(video, csv, tmp_path / "out")
    with pytest.raises(ConfigError, match="--metres-per-tick"):
        import_video(video, csv, tmp_path / "out", wheel=tmp_path / "w.csv")
    with pytest.raises(InputDataError, match=r"w.csv: file not found"):
        import_video(video, csv, tmp_path / "out", wheel=tmp_path / "w.csv", metres_per_tick=0.1)
    with pytest.raises(InputDataError, match="nope.avi: video file not found"):
        import_video(tmp_path / "nope.avi", csv, tmp_path / "out")
    (tmp_path / "junk.avi").write_bytes(b"junk" * 100)
    with pytest.raises(InputDataError, match="junk.avi: cannot open it as a video"):
        import_video(tmp_path / "junk.avi", _csv(tmp_path, "position", ["0"]), tmp_path / "out")
