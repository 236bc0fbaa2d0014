"""``edge localize --speak --http --config``: speech, the socket's ask and the helper's page, end to end."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys

import numpy as np
import pytest
from serve_fixtures import validate, wait_for
from toy_passes import strip, write_pass

EDGE = [sys.executable, "-m", "edge"]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    from edge.graphs.build import build_model, save_model
    from edge.index import index_passes
    from edge.vocab import Vocabulary

    root = tmp_path_factory.mktemp("voice")
    texture = strip(14.0, 2)
    passes = [write_pass(root / "passes", texture, k) for k in (1, 2, 3)]
    words = np.abs(np.random.default_rng(4).standard_normal((16, 136))).astype(np.float32)
    vocab = Vocabulary(words / np.linalg.norm(words, axis=1, keepdims=True), "sf_gabor",
                       ["C1_P01", "C1_P02"], "C1")
    model = root / "ha.onnx"
    save_model(build_model("sf_gabor", "ha", vocab), model)
    index = root / "site.sqlite"
    index_passes(index, passes[:2], model, show_progress=False)
    # a "speaker" that writes down what it is asked to say
    said = root / "said.txt"
    speaker = root / "say.sh"
    speaker.write_text(f'#!/bin/sh\nfor a; do last="$a"; done\necho "$last" >> {said}\n')
    speaker.chmod(0o755)
    config = root / "voice.toml"
    config.write_text(f'[speech]\nexecutable = "{speaker}"\n[earcons]\nenabled = false\n'
                      '[mute]\nsource = "off"\n')
    return {"root": root, "index": index, "model": model, "query": passes[2], "said": said,
            "config": config}


def test_the_page_and_the_socket_follow_a_localization(site, tmp_path):
    sock = tmp_path / "loc.sock"
    proc = subprocess.Popen(EDGE + ["localize", "--camera", str(site["query"]), "--index", str(site["index"]),
                                    "--model", str(site["model"]), "--speak", "--config", str(site["config"]),
                                    "--http", "127.0.0.1:0", "--socket", str(sock), "--realtime", "--quiet"],
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        url = re.search(r"live page at (http://127\.0\.0\.1:\d+/\?token=[\w-]+)", line).group(1)
        base, token = url.split("/?token=")
        from serve_fixtures import get_json

        schema = get_json(f"{base}/api/schema", token)[1]
        first = wait_for(lambda: (s := get_json(f"{base}/api/state", token)[1])["wearer"].get("frame") is not None and s)
        validate(first, schema["$defs"]["state"])
        assert first["mode"] == "localize" and first["wearer"]["route_length_m"] > 5
        wait_for(lambda: get_json(f"{base}/api/state", token)[1]["wearer"]["frame"] > first["wearer"]["frame"])
        wait_for(lambda: os.path.exists(sock))
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.connect(str(sock))
        c.settimeout(5)
        c.sendall(b'{"ask": "where"}\n')
        buf = b""
        while b'"answer"' not in buf:
            buf += c.recv(65536)
        answer = next(json.loads(x) for x in buf.decode().splitlines() if '"answer"' in x)
        assert answer["answer"] == "where" and answer["text"].startswith("corridor 1, ")
        c.close()
        state = wait_for(lambda: (s := get_json(f"{base}/api/state", token)[1])["wearer"]["last_spoken"] and s)
        validate(state, schema["$defs"]["state"])
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert proc.returncode == 0
    assert any(t.startswith("corridor 1, ") for t in site["said"].read_text().splitlines())


def test_a_damaged_index_is_said_as_such(site, tmp_path):
    damaged = tmp_path / "damaged.sqlite"
    damaged.write_bytes(b"SQLite format 3\x00" + os.urandom(4096))
    said_before = site["said"].read_text().splitlines() if site["said"].exists() else []
    p = subprocess.run(EDGE + ["localize", "--camera", str(site["query"]), "--index", str(damaged),
                               "--model", str(site["model"]), "--speak", "--config", str(site["config"])],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and p.stderr.startswith("edge: error:")
    new = site["said"].read_text().splitlines()[len(said_before):]
    assert new == ["index damaged"]


def test_bad_http_address_is_one_error_line(site):
    p = subprocess.run(EDGE + ["localize", "--camera", str(site["query"]), "--index", str(site["index"]),
                               "--model", str(site["model"]), "--http", "nowhere"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and p.stderr.strip().startswith("edge: error: --http 'nowhere'")
    assert "Traceback" not in p.stderr


def test_a_camera_that_never_gives_a_frame_is_said_as_no_camera(site, tmp_path):
    said_before = site["said"].read_text().splitlines() if site["said"].exists() else []
    p = subprocess.run(EDGE + ["localize", "--camera", "/dev/video63", "--index", str(site["index"]),
                               "--model", str(site["model"]), "--speak", "--config", str(site["config"])],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and p.stderr.startswith("edge: error:"), p.stderr
    new = site["said"].read_text().splitlines()[len(said_before):]
    assert new == ["no camera"]
