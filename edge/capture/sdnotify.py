"""systemd's readiness and watchdog protocol (``sd_notify(3)``), without a dependency.

Under ``Type=notify`` systemd passes ``NOTIFY_SOCKET`` (a path, or ``@name``
for the abstract namespace); the service sends datagrams such as
``READY=1``, ``STATUS=...``, ``WATCHDOG=1`` and ``STOPPING=1``.  With
``WatchdogSec=`` systemd also passes ``WATCHDOG_USEC`` and restarts the
service when no ``WATCHDOG=1`` arrives in time; :class:`Notifier` feeds it
at most twice per period.  Outside systemd every call is a no-op.
"""

from __future__ import annotations

import os
import socket

from edge.hardware.clock import Clock, SystemClock


class Notifier:
    """Talks to systemd if ``NOTIFY_SOCKET`` is set (read from ``environ``, default ``os.environ``)."""

    def __init__(self, environ=None, clock: Clock | None = None) -> None:
        env = os.environ if environ is None else environ
        self.address = env.get("NOTIFY_SOCKET") or None
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        mine = pid is None or pid == str(os.getpid())
        self.watchdog_s = int(usec) / 1e6 if usec and usec.isdigit() and mine else None
        self.clock = clock if clock is not None else SystemClock()
        self._last_feed: float | None = None
        self._sock = None

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def notify(self, *fields: str) -> bool:
        """Send ``fields`` (``"READY=1"``, ``"STATUS=..."``) as one datagram; ``False`` outside systemd."""
        if self.address is None:
            return False
        addr = self.address
        if addr.startswith("@"):
            addr = "\0" + addr[1:]
        if self._sock is None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        try:
            self._sock.sendto("\n".join(fields).encode(), addr)
        except OSError:
            return False
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def feed(self) -> bool:
        """``WATCHDOG=1`` if half the watchdog period has passed since the last one."""
        if self.watchdog_s is None:
            return False
        now = self.clock.monotonic()
        if self._last_feed is not None and now - self._last_feed < self.watchdog_s / 2:
            return False
        self._last_feed = now
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
