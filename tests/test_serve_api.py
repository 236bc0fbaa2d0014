"""The page's HTTP API: the token on every request, nothing else reachable, the schema kept."""

from __future__ import annotations

import json
import re

import pytest
from serve_fixtures import TOKEN, LiveRecording, get_json, http, schema_has, validate, wait_for

from edge.errors import ConfigError
from edge.passes import open_pass
from edge.serve.page import PAGE
from edge.serve.schema import SCHEMA
from edge.serve.server import PanelServer, parse_address
from edge.serve.state import LiveState


@pytest.fixture
def server():
    state = LiveState("localize")
    with PanelServer(state, "127.0.0.1", 0, TOKEN, ask=lambda what: {"answer": what, "text": "x"}) as s:
        yield s


def test_every_request_needs_the_token(server):
    base = f"http://127.0.0.1:{server.port}"
    for path in ("/", "/api/state", "/api/schema", "/api/events", "/api/thumbnail.jpg", "/nothing"):
        status, headers, body = http("GET", base + path, token=None)
        assert status == 401 and "token" in json.loads(body)["error"]
        assert http("GET", base + path, token="wrong-token-wrong-token")[0] == 403
    assert http("POST", base + "/api/ask", token=None)[0] == 401


def test_nothing_but_the_api(server):
    base = f"http://127.0.0.1:{server.port}"
    for path in ("/index.html", "/../etc/passwd", "/api/", "/api/state/", "/static/", "//etc/passwd",
                 "/api/control/shutdown"):
        assert http("GET", base + path)[0] in (404, 405), path
    assert http("GET", base + "/api/ask")[0] == 405             # control needs POST
    assert http("POST", base + "/api/state")[0] == 405
    status, headers, body = http("GET", base + "/")
    assert status == 200 and headers["Cache-Control"] == "no-store"
    assert headers["Referrer-Policy"] == "no-referrer" and "default-src 'none'" in headers["Content-Security-Policy"]
    assert http("GET", base + "/api/thumbnail.jpg")[0] == 404     # no frame yet


def test_the_url_holds_the_token_and_tokens_are_random():
    state = LiveState("record")
    with PanelServer(state, "127.0.0.1", 0) as a, PanelServer(state, "127.0.0.1", 0) as b:
        assert a.token != b.token and len(a.token) >= 16
        assert re.fullmatch(rf"http://127\.0\.0\.1:{a.port}/\?token={re.escape(a.token)}", a.url)
        assert http("GET", a.url.split("?")[0] + "api/state", token=a.token)[0] == 200
    with pytest.raises(ConfigError, match="at least 16"):
        PanelServer(state, "127.0.0.1", 0, token="short")


def test_addresses():
    assert parse_address("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_address("[::1]:0") == ("::1", 0)
    for bad in ("8080", "host:", ":80", "h:99999", "h:x"):
        with pytest.raises(ConfigError, match="ADDR:PORT"):
            parse_address(bad)


def test_the_page_reads_only_what_the_schema_publishes(server):
    schema = get_json(f"http://127.0.0.1:{server.port}/api/schema")[1]
    assert schema == json.loads(json.dumps(SCHEMA))
    fields = re.findall(r'data-field="([^"]+)"', PAGE)
    uses = re.search(r'data-uses="([^"]+)"', PAGE).group(1).split()
    assert len(fields) > 15
    missing = [f for f in fields + uses if not schema_has(schema, f)]
    assert not missing, f"the page reads fields the API does not publish: {missing}"


def test_a_recording_from_the_api_start_mark_stop(tmp_path):
    with LiveRecording(tmp_path) as rec:
        schema = get_json(rec.base + "/api/schema")[1]
        state = get_json(rec.base + "/api/state")[1]
        validate(state, schema["$defs"]["state"])
        assert state["surveyor"]["state"] == "waiting"
        assert http("POST", rec.base + "/api/control/stop")[0] == 409          # not recording
        status, _, body = http("POST", rec.base + "/api/control/start")
        assert status == 200
        validate(json.loads(body), schema["$defs"]["control"])
        first = wait_for(lambda: (s := get_json(rec.base + "/api/state")[1])["surveyor"].get("frames")
                         and s["surveyor"]["frames"] > 5 and s)
        assert http("POST", rec.base + "/api/control/mark")[0] == 200
        later = wait_for(lambda: (s := get_json(rec.base + "/api/state")[1])["surveyor"]["frames"]
                         > first["surveyor"]["frames"] + 5 and (s["surveyor"]["distance_m"] or 0) > 0 and s)
        validate(later, schema["$defs"]["state"])
        assert later["thumbnail"] and later["surveyor"]["elapsed_s"] > first["surveyor"]["elapsed_s"]
        status, headers, jpeg = http("GET", rec.base + "/api/thumbnail.jpg")
        assert status == 200 and jpeg[:2] == b"\xff\xd8"
        assert http("POST", rec.base + "/api/control/stop")[0] == 200
        wait_for(lambda: get_json(rec.base + "/api/state")[1]["surveyor"]["passes"] == 1)
    assert rec.error is None and len(rec.passes) == 1
    with open_pass(rec.passes[0]) as p:
        assert p.meta["ended_by"] == "button"
        assert [e for e in p.events() if e[1] == "mark"]


def test_edge_record_http_prints_the_address_and_records_from_the_page(tmp_path):
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "edge", "record", "--camera", "synthetic", "--route", "C1",
                             "--out", str(tmp_path / "passes"), "--http", "127.0.0.1:0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**__import__("os").environ, "EDGE_CONFIG": ""})
    try:
        line = proc.stderr.readline()
        url = re.search(r"edge record: live page at (http://127\.0\.0\.1:\d+/\?token=[\w-]+)", line).group(1)
        base, token = url.split("/?token=")
        wait_for(lambda: get_json(f"{base}/api/state", token)[1]["surveyor"]["state"] == "waiting")
        assert http("GET", f"{base}/api/state", token=None)[0] == 401
        assert http("POST", f"{base}/api/control/start", token)[0] == 200
        wait_for(lambda: (get_json(f"{base}/api/state", token)[1]["surveyor"].get("frames") or 0) > 0)
        http("POST", f"{base}/api/control/stop", token)   # 409 if the short walk already ended
        wait_for(lambda: get_json(f"{base}/api/state", token)[1]["surveyor"]["passes"] == 1, timeout=60)
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert out.strip().endswith(".pass")
