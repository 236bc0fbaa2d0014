"""``edge serve --socket``: the helper's page of a localizer that is already running."""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from serve_fixtures import get_json, http, wait_for

from edge.localize.broadcast import EstimateServer
from edge.localize.pipeline import Estimate


@pytest.fixture
def localizer_socket():
    d = Path(tempfile.mkdtemp(prefix="edge-follow-"))
    answer = {"text": "corridor 2, 7 metres, within 1 metre", "route": "C2", "position_m": 7.0}
    with EstimateServer(d / "loc.sock", on_request=lambda ask: answer) as server:
        yield server
    d.rmdir()


def test_edge_serve_shows_a_running_localizer_and_asks_it(localizer_socket):
    server = localizer_socket
    proc = subprocess.Popen([sys.executable, "-m", "edge", "serve", "--http", "127.0.0.1:0",
                             "--socket", str(server.path), "--seconds", "20"],
                            stderr=subprocess.PIPE, text=True)
    try:
        url = re.search(r"live page at (http://\S+)", proc.stderr.readline()).group(1)
        base, token = url.split("/?token=")
        frame = 0

        def published(n):
            nonlocal frame
            for _ in range(n):
                server.publish(Estimate(frame, 1.0 + frame, "C2", 0.5 * frame, 0.7, True, 0.9,
                                        "C2", 0.5 * frame, 1.0, 0.01).to_json())
                frame += 1

        def seen(at_least):
            published(1)
            state = get_json(f"{base}/api/state", token)[1]
            return (state["wearer"].get("frame") or -1) >= at_least and state

        state = wait_for(lambda: seen(3), timeout=15)
        assert state["mode"] == "localize" and state["wearer"]["route"] == "C2"
        assert state["wearer"]["certainty"] == "within 1 metre"


        import threading

        result = {}
        t = threading.Thread(target=lambda: result.update(r=http("POST", f"{base}/api/ask", token)))
        t.start()
        wait_for(lambda: server.poll_requests() or not t.is_alive(), timeout=10)
        t.join(timeout=10)
        status, _, body = result["r"]
        assert status == 200 and b"corridor 2, 7 metres" in body
        assert wait_for(lambda: get_json(f"{base}/api/state", token)[1]["wearer"]["last_spoken"])
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_no_localizer_is_one_error_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "edge", "serve", "--http", "127.0.0.1:0",
                        "--socket", str(tmp_path / "none.sock")], capture_output=True, text=True, timeout=30)
    assert p.returncode == 1 and p.stderr.startswith("edge: error: cannot read the localizer's socket")
