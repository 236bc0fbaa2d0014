"""The HTTP server of the page: one page, a JSON + server-sent-events API, a token.

Access (``docs/SERVE.md``):

- off unless asked for (``--http ADDR:PORT``), bound to that address only;
- every request carries the token (``?token=...`` or ``Authorization: Bearer
  ...``): none is 401, a wrong one 403 (compared in constant time);
- control (``/api/control/start|stop|mark``, ``/api/ask``) only by ``POST``
  (``GET`` is 405), so a link or a prefetch cannot start or stop anything;
- exactly the paths of :data:`edge.serve.schema.SCHEMA`'s ``endpoints``:
  anything else is 404, and no path ever reaches the file system;
- answers are never cached, never sniffed, and send no referrer (the token is
  in the page's address); the page may load nothing from elsewhere.

:class:`PanelServer` runs ``ThreadingHTTPServer`` in a daemon thread.
"""

from __future__ import annotations

import hmac
import json
import secrets
import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

from edge.errors import ConfigError, HardwareError
from edge.serve.page import PAGE
from edge.serve.schema import SCHEMA
from edge.serve.state import LiveState

#: Seconds between keep-alive comments on an idle event stream (and between checks for closing).
HEARTBEAT_S = 1.0
SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": ("default-src 'none'; script-src 'unsafe-inline'; "
                                "style-src 'unsafe-inline'; img-src 'self'; connect-src 'self'; "
                                "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"),
}
GET_PATHS = ("/", "/api/state", "/api/events", "/api/thumbnail.jpg", "/api/schema")
CONTROLS = ("start", "stop", "mark")


def parse_address(text: str, option: str = "--http") -> tuple[str, int]:
    """``"ADDR:PORT"`` (``"[::1]:8080"`` for IPv6) as ``(host, port)``, or ConfigError."""
    host, sep, port = str(text).rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"{option} {text!r}: give ADDR:PORT, e.g. {option} 127.0.0.1:8080 or "
                          f"{option} 0.0.0.0:8080 for every interface (port 0: any free port)")
    return host, int(port)


def new_token() -> str:
    """A random token (128 bits, URL-safe)."""
    return secrets.token_urlsafe(16)


class PanelServer:
    """Serve ``state`` at ``host:port`` with ``token``.

    Parameters
    ----------
    state : the :class:`~edge.serve.state.LiveState` shown.
    host, port : where to listen (port 0: any free port; :attr:`url` tells which).
    token : required on every request (default: a new random one).
    controls : action (``start``, ``stop``, ``mark``) -> ``() -> (ok, detail)``.
    ask : ``(what) -> dict`` answering ``POST /api/ask`` (``None``: 404).
    """

    def __init__(self, state: LiveState, host: str, port: int, token: str | None = None,
                 controls: dict[str, Callable[[], tuple[bool, str]]] | None = None,
                 ask: Callable[[str], dict] | None = None) -> None:
        if token is not None and len(token) < 16:
            raise ConfigError(f"the page's token is {len(token)} characters; give at least 16 "
                              "(or leave it out for a random one)")
        self.state = state
        self.token = token or new_token()
        self.controls = dict(controls or {})
        self.ask = ask
        self.closing = threading.Event()
        handler = type("Handler", (_Handler,), {"panel": self})
        server = type("Server", (ThreadingHTTPServer,), {"address_family": _family(host),
                                                         "daemon_threads": True})
        try:
            self.httpd = server((host, port), handler)
        except OSError as exc:
            raise HardwareError(f"cannot serve the page on {host}:{port}: {exc.strerror}; choose "
                                "another --http ADDR:PORT") from None
        self.host, self.port = host, self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="edge-serve", daemon=True)

    @property
    def url(self) -> str:
        """The page's whole address, token included."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/?token={self.token}"

    def start(self) -> PanelServer:
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving (open event streams end within a second)."""
        self.closing.set()
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=5)

    def __enter__(self) -> PanelServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def _family(host: str):
    import socket

    return socket.AF_INET6 if ":" in host else socket.AF_INET


class _Handler(BaseHTTPRequestHandler):
    panel: PanelServer
    server_version = "edge"
    sys_version = ""
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args) -> None:  # noqa: A002 - quiet: the device logs elsewhere
        pass

    # -- answers ---------------------------------------------------------------
    def _send(self, status: int, body: bytes, ctype: str, extra: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        for k, v in {**SECURITY_HEADERS, **(extra or {})}.items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: int, obj: dict, extra: dict | None = None) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json", extra)

    def _error(self, status: int, text: str, extra: dict | None = None) -> None:
        self._json(status, {"error": text}, extra)

    # -- access ----------------------------------------------------------------
    def _path(self) -> tuple[str, dict]:
        parts = urlsplit(self.path)
        return parts.path, parse_qs(parts.query)

    def _authorised(self, query: dict) -> bool:
        given = None
        auth = self.headers.get("Authorization", "")
        if auth.startswith("Bearer "):
            given = auth[7:].strip()
        elif "token" in query:
            given = query["token"][0]
        if not given:
            self._error(401, "this page needs its token: open the address edge printed at start "
                        "(http://ADDR:PORT/?token=...)", {"WWW-Authenticate": 'Bearer realm="edge"'})
            return False
        if not hmac.compare_digest(given.encode(), self.panel.token.encode()):
            self._error(403, "wrong token")
            return False
        return True

    # -- methods ---------------------------------------------------------------
    def do_GET(self) -> None:  # noqa: N802 - http.server's names
        path, query = self._path()
        if not self._authorised(query):
            return
        if path.startswith("/api/control/") or path == "/api/ask":
            self._error(405, "control needs POST", {"Allow": "POST"})
        elif path == "/":
            self._send(200, PAGE.encode(), "text/html; charset=utf-8")
        elif path == "/api/state":
            self._json(200, self.panel.state.snapshot())
        elif path == "/api/schema":
            self._send(200, json.dumps(SCHEMA, indent=1).encode(), "application/schema+json")
        elif path == "/api/thumbnail.jpg":
            jpeg = self.panel.state.thumbnail_jpeg()
            if jpeg is None:
                self._error(404, "no frame yet")
            else:
                self._send(200, jpeg, "image/jpeg")
        elif path == "/api/events":
            self._events()
        else:
            self._error(404, "not found")

    def do_POST(self) -> None:  # noqa: N802
        path, query = self._path()
        length = int(self.headers.get("Content-Length") or 0)
        if 0 < length <= 65536:
            self.rfile.read(length)  # a body is neither needed nor used
        if not self._authorised(query):
            return
        action = path.removeprefix("/api/control/") if path.startswith("/api/control/") else None
        if action in CONTROLS and action in self.panel.controls:
            ok, detail = self.panel.controls[action]()
            self._json(200 if ok else 409, {"ok": bool(ok), "action": action, "detail": detail})
        elif path == "/api/ask" and self.panel.ask is not None:
            self._json(200, self.panel.ask("where"))
        elif path in GET_PATHS:
            self._error(405, "use GET", {"Allow": "GET"})
        else:
            self._error(404, "not found")

    def _events(self) -> None:
        """``text/event-stream``: a ``state`` event now and at every change."""
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        for k, v in SECURITY_HEADERS.items():
            self.send_header(k, v)
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        state, panel = self.panel.state, self.panel
        version = -1
        try:
            while not panel.closing.is_set():
                snap = state.snapshot()
                if snap["version"] != version:
                    version = snap["version"]
                    self.wfile.write(b"event: state\ndata: " + json.dumps(snap).encode() + b"\n\n")
                    self.wfile.flush()
                    # at most 10 events a second: a burst of frames is one event
                    panel.closing.wait(0.1)
                    continue
                if state.wait(version, timeout=HEARTBEAT_S) == version:
                    self.wfile.write(b": keep-alive\n\n")
                    self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            pass
