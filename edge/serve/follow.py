"""The helper's page of a localizer already running: follow its UNIX socket.

``edge serve --socket PATH`` reads the estimates ``edge localize --socket
PATH`` publishes (one JSON line each) into a :class:`~edge.serve.panels.WearerPanel`,
and sends the page's "where am I" to it as ``{"ask": "where"}``.  The socket's
own access rules apply (mode 0660, peer credentials): run it as the
localizer's user or group.
"""

from __future__ import annotations

import json
import queue
import socket
import threading
from types import SimpleNamespace

from edge.errors import HardwareError


class SocketFollower:
    """Reads estimates from ``path`` in a thread; :meth:`ask` sends a request and waits for its answer."""

    def __init__(self, path, panel=None, timeout_s: float = 5.0) -> None:
        self.path, self.panel, self.timeout_s = str(path), panel, timeout_s
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self.sock.connect(self.path)
        except OSError as exc:
            self.sock.close()
            raise HardwareError(f"cannot read the localizer's socket {self.path}: {exc.strerror}; "
                                "start 'edge localize --socket PATH' first, as this user or group") from None
        self.answers: queue.Queue = queue.Queue()
        self.lines = 0
        self.ended = threading.Event()
        self._thread = threading.Thread(target=self._read, name="edge-serve-follow", daemon=True)

    def start(self, panel=None) -> SocketFollower:
        """Begin reading into ``panel`` (default: the one given at construction)."""
        self.panel = panel if panel is not None else self.panel
        self._thread.start()
        return self

    def _read(self) -> None:
        buf = b""
        try:
            while True:
                chunk = self.sock.recv(65536)
                if not chunk:
                    break
                buf += chunk
                while b"\n" in buf:
                    raw, buf = buf.split(b"\n", 1)
                    self._line(raw)
        except OSError:
            pass
        self.ended.set()

    def _line(self, raw: bytes) -> None:
        try:
            obj = json.loads(raw)
        except ValueError:
            return
        if not isinstance(obj, dict):
            return
        if "answer" in obj or "error" in obj:
            self.answers.put(obj)
        elif "frame" in obj and "route" in obj:
            self.lines += 1
            self.panel.estimate(SimpleNamespace(
                frame=obj["frame"], route=obj["route"], position_m=float(obj["position_m"]),
                uncertainty_m=obj.get("uncertainty_m"), converged=obj.get("converged"),
                confidence=float(obj.get("confidence") or 0.0)))

    def ask(self, what: str = "where") -> dict:
        """Ask the localizer; its answer (``{"answer", "text", ...}``), or one saying none came."""
        self.sock.sendall(json.dumps({"ask": what}).encode() + b"\n")
        try:
            reply = self.answers.get(timeout=self.timeout_s)
        except queue.Empty:
            return {"answer": what, "text": None}
        if "error" in reply:
            return {"answer": what, "text": None}
        said = reply.get("text")
        if said:
            import time

            self.panel.state.update("wearer", last_spoken={"text": said, "kind": "answer", "t": time.monotonic()})
        return {"answer": what, "text": said, "route": reply.get("route"), "position_m": reply.get("position_m")}

    def close(self) -> None:
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        self._thread.join(timeout=2)
