"""The estimates socket: file mode, peer credentials, clients that misbehave."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from edge.errors import ConfigError, HardwareError
from edge.localize.broadcast import EstimateServer, peer_allowed, peer_credentials

pytestmark = pytest.mark.device


@pytest.fixture
def sock_dir():
    d = Path(tempfile.mkdtemp(prefix="edge-sock-"))
    os.chmod(d, 0o755)  # so another user can reach the socket file
    yield d
    for p in d.iterdir():
        p.unlink()
    d.rmdir()


def connect(path) -> socket.socket:
    c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    c.connect(str(path))
    c.settimeout(2.0)
    return c


def read_lines(c: socket.socket, n: int) -> list[str]:
    buf = b""
    while buf.count(b"\n") < n:
        chunk = c.recv(65536)
        if not chunk:
            break
        buf += chunk
    return buf.decode().splitlines()


def test_socket_file_mode_is_0660(sock_dir):
    with EstimateServer(sock_dir / "loc.sock") as server:
        st = os.stat(server.path)
        assert stat.S_ISSOCK(st.st_mode)
        assert stat.S_IMODE(st.st_mode) == 0o660
    assert not (sock_dir / "loc.sock").exists()


def test_peer_credentials_are_the_kernels(sock_dir):
    with EstimateServer(sock_dir / "loc.sock") as server:
        c = connect(server.path)
        conn, _ = server.sock.accept()
        pid, uid, gid = peer_credentials(conn)
        assert (pid, uid, gid) == (os.getpid(), os.getuid(), os.getgid())
        conn.close()
        c.close()


def test_credential_policy():
    own, group = 1000, 1500
    assert peer_allowed(own, 100, own, group)
    assert peer_allowed(0, 0, own, group)
    assert peer_allowed(2000, group, own, group)          # primary group is the socket's
    assert peer_allowed(2000, 100, own, group, frozenset({2000}))  # listed member
    assert not peer_allowed(2000, 100, own, group)        # another user
    assert not peer_allowed(65534, 65534, own, group, frozenset({2000}))


def test_lines_reach_clients_and_other_users_are_refused(sock_dir, monkeypatch):
    import edge.localize.broadcast as broadcast

    with EstimateServer(sock_dir / "loc.sock") as server:
        good = connect(server.path)
        server.publish('{"frame":0}')
        assert read_lines(good, 1) == ['{"frame":0}']
        # the same connection path, judged as if by a stranger: refused and closed
        monkeypatch.setattr(broadcast, "peer_allowed", lambda *a, **k: False)
        stranger = connect(server.path)
        server.publish('{"frame":1}')
        assert stranger.recv(100) == b""
        assert server.refused == 1
        assert read_lines(good, 1) == ['{"frame":1}']


def _python_for_nobody() -> str | None:
    """A Python interpreter another user can run (the venv's may live in /root)."""
    for exe in ("/usr/bin/python3", "/usr/local/bin/python3"):
        if os.path.exists(exe) and os.stat(exe).st_mode & 0o001:
            return exe
    return None


@pytest.mark.skipif(os.getuid() != 0 or _python_for_nobody() is None,
                    reason="needs root and a system python3 to run a client as another user")
def test_a_real_other_user_is_refused(sock_dir):
    code = (
        "import socket,sys\n"
        "s=socket.socket(socket.AF_UNIX,socket.SOCK_STREAM)\n"
        "try:\n s.connect(sys.argv[1])\n"
        "except PermissionError:\n print('EACCES'); sys.exit(0)\n"
        "s.settimeout(3); print('EOF' if s.recv(100)==b'' else 'DATA')\n"
    )
    with EstimateServer(sock_dir / "loc.sock") as server:
        def as_nobody():
            proc = subprocess.Popen([_python_for_nobody(), "-I", "-c", code, str(server.path)],
                                    user=65534, group=65534, extra_groups=[], cwd="/",
                                    stdout=subprocess.PIPE, text=True)
            deadline = time.monotonic() + 5
            while proc.poll() is None and time.monotonic() < deadline:
                server.publish('{"secret":1}')
                time.sleep(0.02)
            return proc.communicate(timeout=5)[0].strip()

        assert as_nobody() == "EACCES"          # mode 0660 keeps "other" out
        os.chmod(server.path, 0o666)            # even with the file opened up...
        assert as_nobody() == "EOF"             # ...SO_PEERCRED refuses the stranger
        assert server.refused >= 1


def test_survives_client_that_disconnects_mid_line(sock_dir):
    with EstimateServer(sock_dir / "loc.sock") as server:
        quitter = connect(server.path)
        stays = connect(server.path)
        long_line = '{"pad":"' + "x" * 2000 + '"}'
        server.publish(long_line)
        quitter.recv(10)                    # read a few bytes of the line, then vanish
        quitter.close()
        for _ in range(20):
            server.publish(long_line)       # EPIPE / ECONNRESET must not escape
        assert len(server.clients) == 1
        assert server.dropped == 1
        assert read_lines(stays, 21) == [long_line] * 21


def test_drops_a_client_that_stops_reading(sock_dir):
    with EstimateServer(sock_dir / "loc.sock") as server:
        stuck = connect(server.path)
        line = "y" * 10000
        for _ in range(200):                # 2 MB, far past kernel buffers and the backlog
            server.publish(line)
        assert len(server.clients) == 0 and server.dropped == 1
        stuck.close()


def test_stale_socket_is_replaced_and_live_one_refused(sock_dir):
    path = sock_dir / "loc.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(path))
    s.close()                                # a crash left the file behind
    with EstimateServer(path):
        with pytest.raises(HardwareError, match="in use"):
            EstimateServer(path)
    path.write_text("not a socket")
    with pytest.raises(ConfigError, match="not a socket"):
        EstimateServer(path)
    with pytest.raises(ConfigError, match="does not exist"):
        EstimateServer(sock_dir / "missing" / "loc.sock")


def test_sd_notify_tells_systemd(sock_dir, monkeypatch):
    from edge.localize.live import sd_notify

    path = sock_dir / "notify"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(2)
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    assert sd_notify("READY=1")
    assert s.recv(100) == b"READY=1"
    s.close()
    monkeypatch.delenv("NOTIFY_SOCKET")
    assert not sd_notify("READY=1")
