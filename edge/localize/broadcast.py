"""Estimates as JSON lines on a local UNIX socket, for other programs on the wearable.

:class:`EstimateServer` listens on a ``SOCK_STREAM`` UNIX socket and writes
every published line to every connected client.  Access control, twice:

1. the socket file is created with mode ``0660`` (``umask`` around ``bind``,
   then ``chmod``; optionally ``chown`` to a group), so only its owner and
   group can connect at all;
2. each new connection's peer credentials (``SO_PEERCRED``: pid, uid, gid of
   the connecting process, filled in by the kernel) go through
   :func:`peer_allowed`; other users are disconnected at once.

The server never blocks the localization loop: sockets are non-blocking, a
client's unsent bytes wait in a bounded buffer, and a client that stops
reading (buffer full) or goes away mid-line is dropped.

Clients may also ask, one JSON object a line: ``{"ask": "where"}`` (where am
I, said aloud and answered on the socket) or ``{"ask": "repeat"}`` (the last
message again).  Requests are read each time a line is published (so they
are answered within one frame) or on :meth:`EstimateServer.poll_requests`;
the reply goes to the asking client only, as one JSON line
(``{"answer": "where", ...}``, or ``{"error": "..."}`` for a request it does not know).
"""

from __future__ import annotations

import errno
import grp
import json
import os
import pwd
import socket
import stat
import struct
from pathlib import Path

from edge.errors import ConfigError, HardwareError

#: Unsent bytes kept per client before it is dropped as too slow.
MAX_BACKLOG = 256 * 1024
#: Longest request line a client may send (bytes); longer ones drop the client.
MAX_REQUEST = 4096
#: What clients may ask.
ASKS = ("where", "repeat")


def peer_credentials(conn: socket.socket) -> tuple[int, int, int]:
    """``(pid, uid, gid)`` of the process at the other end of a UNIX socket (Linux ``SO_PEERCRED``)."""
    raw = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    pid, uid, gid = struct.unpack("3i", raw)
    return pid, uid, gid


def group_member_uids(gid: int) -> frozenset[int]:
    """uids of the users listed as members of group ``gid`` (``/etc/group``, NSS)."""
    try:
        names = grp.getgrgid(gid).gr_mem
    except KeyError:
        return frozenset()
    uids = set()
    for name in names:
        try:
            uids.add(pwd.getpwnam(name).pw_uid)
        except KeyError:
            continue
    return frozenset(uids)


def peer_allowed(uid: int, gid: int, own_uid: int, socket_gid: int,
                 member_uids: frozenset[int] = frozenset()) -> bool:
    """Whether a peer with ``uid``/``gid`` may read estimates.

    Allowed: root, the server's own user, a process whose primary group is the
    socket's group, or a listed member of that group.  Everyone else is refused.
    """
    return uid == 0 or uid == own_uid or gid == socket_gid or uid in member_uids


class EstimateServer:
    """Publish lines to the clients of a UNIX socket at ``path``.

    Parameters
    ----------
    path : socket file to create (its directory must exist).
    mode : permission bits of the socket file (default ``0o660``).
    group : group name or gid to own the socket file (default: the process's group).
    on_request : ``(ask) -> dict`` answering a client's ``{"ask": ask}`` (``ask`` in
        :data:`ASKS`); ``None``: every request is answered with an error.
    """

    def __init__(self, path: str | Path, mode: int = 0o660, group: str | int | None = None,
                 on_request=None) -> None:
        self.path = Path(path)
        self.on_request = on_request
        if not self.path.parent.is_dir():
            raise ConfigError(
                f"socket directory {self.path.parent} does not exist; create it or choose "
                f"another --socket path"
            )
        self._remove_stale()
        self.own_uid = os.getuid()
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o777 & ~mode)
        try:
            self.sock.bind(str(self.path))
        except OSError as exc:
            self.sock.close()
            raise HardwareError(f"cannot create socket {self.path}: {exc.strerror}") from None
        finally:
            os.umask(old)
        os.chmod(self.path, mode)
        if group is not None:
            gid = group if isinstance(group, int) else _gid_of(group)
            os.chown(self.path, -1, gid)
        self.socket_gid = os.stat(self.path).st_gid
        self.sock.listen(8)
        self.sock.setblocking(False)
        self.clients: dict[socket.socket, bytearray] = {}
        self.inbox: dict[socket.socket, bytearray] = {}
        self.requests = 0
        self.refused = 0
        self.dropped = 0

    def _remove_stale(self) -> None:
        try:
            st = os.lstat(self.path)
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(st.st_mode):
            raise ConfigError(f"{self.path} exists and is not a socket; choose another --socket path")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(self.path))
        except OSError:
            os.unlink(self.path)  # nobody listens: left over from a crash
            return
        finally:
            probe.close()
        raise HardwareError(f"socket {self.path} is in use by another process; stop it first")

    def accept_pending(self) -> None:
        """Accept waiting connections, refusing peers :func:`peer_allowed` rejects."""
        members = None
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            _, uid, gid = peer_credentials(conn)
            if members is None:
                members = group_member_uids(self.socket_gid)
            if not peer_allowed(uid, gid, self.own_uid, self.socket_gid, members):
                self.refused += 1
                conn.close()
                continue
            conn.setblocking(False)
            self.clients[conn] = bytearray()
            self.inbox[conn] = bytearray()

    def poll_requests(self) -> int:
        """Read and answer the clients' request lines; returns how many were answered."""
        self.accept_pending()
        answered = 0
        for conn in list(self.inbox):
            answered += self._read_requests(conn)
        self.requests += answered
        return answered

    def _read_requests(self, conn: socket.socket) -> int:
        """Read what ``conn`` sent and answer its complete lines; returns how many."""
        inbox, answered = self.inbox[conn], 0
        while True:
            try:
                chunk = conn.recv(MAX_REQUEST)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop(conn)
                return answered
            if not chunk:               # the client will send no more; it may still read
                del self.inbox[conn]
                break
            inbox += chunk
            while b"\n" in inbox:
                raw, _, rest = bytes(inbox).partition(b"\n")
                inbox[:] = rest
                self._send(conn, json.dumps(self._answer(raw), separators=(",", ":")))
                answered += 1
            if len(inbox) > MAX_REQUEST:
                self._drop(conn)
                break
        return answered

    def _answer(self, raw: bytes) -> dict:
        try:
            request = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            return {"error": "not a JSON line; send {\"ask\": \"where\"}"}
        ask = request.get("ask") if isinstance(request, dict) else None
        if ask not in ASKS:
            return {"error": f"unknown request {request!r}; ask one of {', '.join(ASKS)}"}
        if self.on_request is None:
            return {"error": "this localizer does not answer requests (run it with --speak)"}
        return {"answer": ask, **self.on_request(ask)}

    def publish(self, line: str) -> int:
        """Send ``line`` (a newline is added) to every client, after answering pending
        requests; returns how many clients are connected."""
        self.poll_requests()
        data = line.encode("utf-8") + b"\n"
        for conn in list(self.clients):
            self._send(conn, data)
        return len(self.clients)

    def _send(self, conn: socket.socket, data: bytes | str) -> None:
        """Queue ``data`` (a ``str`` gets a newline) for ``conn`` and send what the socket takes."""
        if isinstance(data, str):
            data = data.encode("utf-8") + b"\n"
        buf = self.clients.get(conn)
        if buf is None:
            return
        buf += data
        try:
            sent = conn.send(buf)
            del buf[:sent]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            if exc.errno not in (errno.EPIPE, errno.ECONNRESET, errno.ENOTCONN):
                raise
            self._drop(conn)
            return
        if len(buf) > MAX_BACKLOG:
            self._drop(conn)

    def _drop(self, conn: socket.socket) -> None:
        self.clients.pop(conn, None)
        self.inbox.pop(conn, None)
        self.dropped += 1
        conn.close()

    def close(self) -> None:
        """Disconnect every client and remove the socket file; safe to call twice."""
        for conn in list(self.clients):
            conn.close()
        self.clients.clear()
        self.inbox.clear()
        if self.sock.fileno() >= 0:
            self.sock.close()
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass

    def __enter__(self) -> EstimateServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _gid_of(name: str) -> int:
    try:
        return grp.getgrnam(name).gr_gid
    except KeyError:
        raise ConfigError(f"socket group {name!r} does not exist; create it or drop --socket-group") from None
