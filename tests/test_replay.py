"""End to end on a small corridor world: index add, replay, live localize, CLI errors.

The world: two corridors, each a long strip of texture the camera slides
along (24 px per metre), walked several times with different exposure,
noise and speed; real passes (PassWriter), a real SF_GABOR vocabulary and
ONNX graph, a real SQLite index and onnxruntime sessions.
"""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.errors import ModelError

PPM = 24


def corridor_strip(length_m: float, seed: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    w = int(length_m * PPM) + 216
    base = rng.uniform(0, 255, size=(40, w // 5 + 1, 3)).astype(np.float32)
    img = cv2.resize(base, (w, 117), interpolation=cv2.INTER_CUBIC)
    for _ in range(int(length_m * 6)):
        x0, y0 = int(rng.uniform(0, w - 20)), int(rng.uniform(5, 100))
        img[y0:y0 + int(rng.uniform(3, 15)), x0:x0 + int(rng.uniform(3, 20))] = rng.uniform(0, 255, 3)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_pass(root: Path, strip, route: str, k: int, length_m: float, fps=8.0, speed=1.2):
    from edge.passes import PassWriter

    rng = np.random.default_rng(100 * k + len(route))
    n = int(length_m / speed * fps)
    path = root / route / f"{route}_P{k:02d}.pass"
    gain = rng.uniform(0.8, 1.2)
    pos = np.minimum(np.arange(n) * speed / fps * rng.uniform(0.95, 1.05), length_m)
    meta = {"route": route, "site": "toy", "device_profile": "handheld", "fps": fps}
    with PassWriter(path, meta, durable=False, thumb_codec="raw") as w:
        for i in range(n):
            x = int(pos[i] * PPM)
            crop = strip[:, x:x + 208].astype(np.float32) * gain + rng.normal(0, 6, (117, 208, 3))
            w.add_frame(np.clip(crop, 0, 255).astype(np.uint8), 100.0 + i / fps, 1.7e9 + i / fps)
        for t in 100.0 + np.arange(0, n / fps, 0.02):      # a 50 Hz IMU, 1.7 steps/s
            bump = 1.5 * np.sin(2 * np.pi * 1.7 * t)
            w.add_imu(float(t), [0.1, 0.0, 9.81 + bump], [0.0, 0.0, 0.0])
        w.set_positions(pos)
    return path


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    from edge.graphs.build import build_model, save_model
    from edge.vocab import train_vocabulary

    root = tmp_path_factory.mktemp("world")
    passes = {}
    for route, length, seed in (("C1", 20.0, 1), ("C2", 16.0, 2)):
        strip = corridor_strip(length, seed)
        n = 4 if route == "C1" else 2
        passes[route] = [write_pass(root / "passes", strip, route, k, length) for k in range(1, n + 1)]
    vocab = train_vocabulary(passes["C1"][:3], "sf_gabor", k=64, frames_per_pass=30,
                             descriptors_per_frame=60, engine="graph", show_progress=False)
    model = root / "sf_gabor_ha64.onnx"
    save_model(build_model("sf_gabor", "ha", vocab), model)
    index = root / "site.sqlite"
    return {"root": root, "passes": passes, "model": model, "index": index}


@pytest.fixture(scope="module")
def indexed(world):
    c2_folder = world["passes"]["C2"][0].parent           # a folder of passes is expanded
    argv = ["index", "add", *map(str, world["passes"]["C1"][:3]), str(c2_folder),
            "--index", str(world["index"]), "--model", str(world["model"])]
    assert main(argv) == 0
    return world


def test_index_add_is_resumable(indexed, capsys):
    w = indexed
    argv = ["index", "add", str(w["passes"]["C1"][0]), "--index", str(w["index"]),
            "--model", str(w["model"])]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "C1_P01" in out and "already indexed" in out and "0 pass(es) indexed, 1 skipped" in out
    assert main(["index", "info", "--index", str(w["index"])]) == 0
    out = capsys.readouterr().out
    assert "route C1 ('corridor 1'" in out and "3 passes" in out and "sf_gabor/ha" in out


def test_index_encodings_equal_the_live_stream(indexed):
    from edge.graphs.runtime import load_encoder
    from edge.graphs.stream import StreamEncoder
    from edge.index import open_index
    from edge.index.build import model_sha256
    from edge.passes import open_pass

    w = indexed
    sha = model_sha256(w["model"])
    with open_index(w["index"]) as ix:
        db = ix.load_encodings(sha, routes=["C2"])
    stream = StreamEncoder(load_encoder(w["model"]))
    with open_pass(w["passes"]["C2"][1]) as p:
        live = [e for t in p.thumbnails() for _, e in stream.push(t)] + [e for _, e in stream.flush()]
    rows = db.to_dense()[db.pass_ids == "C2_P02"]
    np.testing.assert_allclose(np.array(live), rows, rtol=1e-6)


def test_replay_with_and_without_filter(indexed, tmp_path):
    from edge.replay import format_table, plot_replays, replay

    w = indexed
    held_out = w["passes"]["C1"][3]
    single = replay(held_out, w["index"], w["model"], use_filter=False)
    filtered = replay(held_out, w["index"], w["model"], use_filter=True)
    for r in (single, filtered):
        assert r.summary["frames"] == len(r.truth) > 100
        assert not r.excluded_self
    assert single.summary["median_m"] < 1.0
    assert filtered.summary["route_accuracy"] > 0.95
    assert filtered.summary["median_m"] < 1.0
    assert filtered.summary["p90_m"] <= single.summary["p90_m"] + 0.25
    assert filtered.converged[-20:].all()
    assert filtered.summary["imu_cadence"] > 0.8        # cadence from the IMU after 2 s
    table = format_table([single, filtered])
    assert "median_m" in table and "off" in table and "on" in table
    png = plot_replays([single, filtered], tmp_path / "replay.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_refuses_a_pass_the_vocabulary_was_trained_on(indexed):
    from edge.replay import replay

    w = indexed
    with pytest.raises(ModelError, match="C1_P02.*was used to train"):
        replay(w["passes"]["C1"][1], w["index"], w["model"])


def test_replay_cli_writes_plot_and_json(indexed, tmp_path, capsys):
    w = indexed
    png = tmp_path / "r.png"
    assert main(["replay", str(w["passes"]["C1"][3]), "--index", str(w["index"]),
                 "--model", str(w["model"]), "--no-filter", "--json", "--plot", str(png)]) == 0
    lines = capsys.readouterr().out.splitlines()
    summary = json.loads(lines[0])
    assert summary["pass"] == "C1_P04" and summary["filter"] is False
    assert png.stat().st_size > 10_000


def test_localize_cli_json_lines_and_socket(indexed, tmp_path, capsys):
    w = indexed
    sock = tmp_path / "loc.sock"
    got: list[str] = []

    def client():
        import time

        for _ in range(200):
            if sock.exists():
                break
            time.sleep(0.02)
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.connect(str(sock))
        c.settimeout(10)
        buf = b""
        while True:
            chunk = c.recv(65536)
            if not chunk:
                break
            buf += chunk
        got.extend(buf.decode().splitlines())

    t = threading.Thread(target=client)
    t.start()
    assert main(["localize", "--camera", str(w["passes"]["C2"][0]), "--index", str(w["index"]),
                 "--model", str(w["model"]), "--socket", str(sock), "--max-frames", "40"]) == 0
    t.join(10)
    out = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(out) == 40 and [o["frame"] for o in out] == list(range(40))
    assert {"route", "position_m", "uncertainty_m", "converged", "latency_s", "t_mono"} <= set(out[0])
    assert sum(o["route"] == "C2" for o in out[10:]) >= 27
    assert got and json.loads(got[-1])["frame"] == 39
    assert not sock.exists()


def test_cli_errors_are_one_line(indexed, tmp_path, capsys):
    w = indexed
    assert main(["replay", str(w["passes"]["C1"][3]), "--index", str(tmp_path / "none.sqlite"),
                 "--model", str(w["model"])]) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge: error: index file") and "none.sqlite" in err and "does not exist" in err
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"\0garbage" * 1000)
    assert main(["localize", "--camera", str(w["passes"]["C1"][3]), "--index", str(bad),
                 "--model", str(w["model"])]) == 1
    assert "bad.sqlite" in capsys.readouterr().err
    assert main(["localize", "--camera", "/no/such/video.mp4", "--index", str(w["index"]),
                 "--model", str(w["model"])]) == 1
    assert "/no/such/video.mp4" in capsys.readouterr().err
    assert main(["index", "add", str(tmp_path / "nothing.pass"), "--index", str(tmp_path / "x.sqlite"),
                 "--model", str(w["model"])]) == 1
    assert "nothing.pass does not exist" in capsys.readouterr().err
    assert main(["localize", "--camera", str(w["passes"]["C1"][3]), "--index", str(w["index"]),
                 "--model", str(w["model"]), "--route", "C7"]) == 1
    assert "C7" in capsys.readouterr().err


def test_index_refuses_another_model(indexed, tmp_path, capsys):
    from edge.graphs.build import build_model, save_model
    from edge.vocab import Vocabulary

    w = indexed
    rng = np.random.default_rng(0)
    words = rng.normal(size=(32, 136)).astype(np.float32)
    other = tmp_path / "other.onnx"
    vocab = Vocabulary(words / np.linalg.norm(words, axis=1, keepdims=True), "sf_gabor",
                       trained_on=["C1_P01"], route="C1")
    save_model(build_model("sf_gabor", "ha", vocab), other)
    assert main(["replay", str(w["passes"]["C1"][3]), "--index", str(w["index"]),
                 "--model", str(other)]) == 1
    err = capsys.readouterr().err
    assert "holds no encodings made by model" in err and "other.onnx" in err


def test_localize_from_a_synthetic_camera(indexed, capsys):
    w = indexed
    assert main(["localize", "--camera", "synthetic:C1:P02", "--fps", "3", "--max-frames", "3",
                 "--index", str(w["index"]), "--model", str(w["model"])]) == 0
    out = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [o["frame"] for o in out] == [0, 1, 2]
    assert all(o["t_mono"] >= 1000.0 for o in out)
    assert out[1]["t_mono"] - out[0]["t_mono"] == pytest.approx(1 / 3, abs=0.15)


def test_realtime_replay_keeps_the_recordings_pace(indexed):
    from edge.hardware.clock import ManualClock
    from edge.localize.pipeline import Localizer
    from edge.passes import open_pass
    from edge.replay import replay_reader

    w = indexed
    loc = Localizer.from_index(w["index"], w["model"], route="C2", use_filter=False,
                               exclude_passes=["C2_P02"])
    clock = ManualClock(500.0)
    with open_pass(w["passes"]["C2"][1]) as reader:
        t = reader.times()
        r = replay_reader(reader, loc, realtime=True, clock=clock)
    assert r.seconds == pytest.approx(t[-1] - t[0], abs=1e-6)   # waited for every frame
    assert r.summary["fps"] == pytest.approx(len(t) / (t[-1] - t[0]))
    assert r.summary["route_accuracy"] == 1.0


def test_localize_process_stops_cleanly_on_sigterm(indexed, tmp_path):
    import signal
    import subprocess
    import sys

    w = indexed
    sock = tmp_path / "loc.sock"
    proc = subprocess.Popen(
        [sys.executable, "-m", "edge", "localize", "--camera", "synthetic:C1:P01", "--fps", "3",
         "--index", str(w["index"]), "--model", str(w["model"]), "--socket", str(sock)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()                 # running: one estimate is out
        assert json.loads(first)["frame"] == 0
        assert sock.exists()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "frames localized" in err
    assert not sock.exists()                           # the socket file is cleaned up
