"""Shared by the page's tests: a synthetic recording behind the page, and a small schema check."""

from __future__ import annotations

import json
import threading
import time
import urllib.error
import urllib.request

from edge.capture.config import from_dict
from edge.capture.recorder import Recorder
from edge.hardware.base import Camera
from edge.serve.panels import RecordingPanel
from edge.serve.server import PanelServer
from edge.serve.state import LiveState

TOKEN = "t0ken-for-the-page-tests"


class PacedCamera(Camera):
    """A camera whose frames come no faster than ``fps`` of real time (a live page has time to look)."""

    def __init__(self, camera: Camera, fps: float) -> None:
        self.camera, self.period = camera, 1.0 / fps

    def open(self):
        return self.camera.open()

    def read(self):
        time.sleep(self.period)
        return self.camera.read()

    def close(self):
        self.camera.close()

    @property
    def dropped(self):
        return self.camera.dropped

    @property
    def true_positions(self):
        return getattr(self.camera, "true_positions", None)


class LiveRecording:
    """``edge record --camera synthetic --http`` in this process: the page and a synthetic walk."""

    def __init__(self, tmp_path, fps: float = 40.0, length_m: float = 12.0) -> None:
        from edge.serve.run import waits_in_real_time
        from edge.synth.devices import synthetic_devices

        self.cfg = from_dict({
            "output": {"dir": str(tmp_path / "passes"), "route": "C1", "durable": False},
            "camera": {"backend": "synthetic"},
            "wheel": {"backend": "gpio", "pin_factory": "mock"},
            "checks": {"fps": "off", "ntp": "off", "disk": "off"},
            "control": {"status_interval_s": 0.1},
            "synthetic": {"length_m": length_m, "stride": 2},
        })
        devices = waits_in_real_time(synthetic_devices(self.cfg))
        devices.camera = PacedCamera(devices.camera, fps)
        self.state = LiveState("record")
        self.panel = RecordingPanel(self.state)
        self.server = PanelServer(self.state, "127.0.0.1", 0, TOKEN, controls=self.panel.controls())
        self.recorder = Recorder(self.cfg, devices=devices, panel=self.panel,
                                 out=open(tmp_path / "record.log", "w"))
        self.passes = None
        self.error = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        try:
            self.passes = self.recorder.run()
        except BaseException as exc:  # reported by the test
            self.error = exc

    def __enter__(self):
        self.server.start()
        self.thread.start()
        deadline = time.monotonic() + 10
        while self.panel.control is None and time.monotonic() < deadline:
            time.sleep(0.01)
        return self

    def __exit__(self, *exc):
        if self.panel.control is not None:
            self.panel.control.exit.set()
        self.thread.join(timeout=30)
        self.server.close()

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.server.port}"


def http(method: str, url: str, token: str | None = TOKEN, timeout: float = 5.0):
    """``(status, headers, body bytes)`` of one request (errors included)."""
    if token is not None:
        url += ("&" if "?" in url else "?") + "token=" + token
    req = urllib.request.Request(url, method=method, data=b"" if method == "POST" else None)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def get_json(url: str, token: str | None = TOKEN):
    status, _, body = http("GET", url, token)
    return status, json.loads(body)


_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def validate(value, schema: dict, where: str = "$") -> None:
    """A small JSON Schema check (type, enum, properties, required, additionalProperties,
    items): AssertionError naming the path where ``value`` breaks ``schema``."""
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        ok = False
        for t in types:
            if t == "integer":
                ok |= isinstance(value, int) and not isinstance(value, bool)
            elif t == "number":
                ok |= isinstance(value, (int, float)) and not isinstance(value, bool)
            else:
                ok |= isinstance(value, _TYPES[t])
        assert ok, f"{where}: {value!r} is not of type {types}"
    if "enum" in schema:
        assert value in schema["enum"], f"{where}: {value!r} not in {schema['enum']}"
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for key in schema.get("required", ()):
            assert key in value, f"{where}: missing {key!r}"
        for key, v in value.items():
            if key in props:
                validate(v, props[key], f"{where}.{key}")
            else:
                assert schema.get("additionalProperties", True) is not False, f"{where}: unexpected {key!r}"
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            validate(v, schema["items"], f"{where}[{i}]")


def schema_has(schema: dict, path: str) -> bool:
    """Whether ``path`` (``"surveyor.fps"``, ``"wearer.last_spoken.text"``) is a field of the state."""
    node = schema["$defs"]["state"]
    for part in path.split("."):
        props = node.get("properties", {})
        if part not in props:
            return False
        node = props[part]
    return True


def wait_for(predicate, timeout: float = 15.0, step: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"not within {timeout} s")
