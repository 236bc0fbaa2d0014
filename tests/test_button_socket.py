"""Asking on the estimates socket: {"ask": "where"} answered within one frame, to the asker only."""

from __future__ import annotations

import json
import os
import socket
import tempfile
from pathlib import Path

import pytest

from edge.localize.broadcast import EstimateServer


@pytest.fixture
def sock_path():
    d = Path(tempfile.mkdtemp(prefix="edge-ask-"))
    yield d / "loc.sock"
    for p in d.iterdir():
        p.unlink()
    d.rmdir()


def connect(path):
    c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    c.connect(str(path))
    c.settimeout(2.0)
    return c


def lines(c, n):
    buf = b""
    while buf.count(b"\n") < n:
        chunk = c.recv(65536)
        if not chunk:
            break
        buf += chunk
    return [json.loads(x) for x in buf.decode().splitlines()]


def test_where_is_answered_before_the_next_frame_and_only_to_the_asker(sock_path):
    asked = []

    def answer(ask):
        asked.append(ask)
        return {"text": "corridor 1, 4 metres, within 1 metre", "route": "C1", "position_m": 4.0}

    with EstimateServer(sock_path, on_request=answer) as server:
        asker, other = connect(sock_path), connect(sock_path)
        server.publish('{"frame":0}')
        asker.sendall(b'{"ask": "where"}\n')
        server.publish('{"frame":1}')                    # the next frame answers it first
        got = lines(asker, 3)
        assert got[0] == {"frame": 0}
        assert got[1] == {"answer": "where", "text": "corridor 1, 4 metres, within 1 metre",
                          "route": "C1", "position_m": 4.0}
        assert got[2] == {"frame": 1}
        assert lines(other, 2) == [{"frame": 0}, {"frame": 1}]
        assert asked == ["where"]
        asker.sendall(b'{"ask": "sing"}\nnot json\n')
        server.poll_requests()
        errors = lines(asker, 2)
        assert "unknown request" in errors[0]["error"] and "not a JSON line" in errors[1]["error"]


def test_a_client_flooding_requests_is_dropped(sock_path):
    with EstimateServer(sock_path, on_request=lambda ask: {}) as server:
        c = connect(sock_path)
        server.publish("{}")
        c.sendall(b"x" * 5000)
        server.poll_requests()
        assert len(server.clients) == 0 and server.dropped == 1
        c.close()


def test_without_speech_requests_get_an_error(sock_path):
    with EstimateServer(sock_path) as server:
        c = connect(sock_path)
        server.publish("{}")
        c.sendall(b'{"ask":"where"}\n')
        server.poll_requests()
        assert "--speak" in lines(c, 2)[1]["error"]
        assert os.path.exists(sock_path)
