"""The live loop of ``edge localize``: frames in, JSON lines out (stdout, socket, voice).

:func:`run_live` pulls ``(t_mono, thumbnail)`` pairs from a source
(:func:`edge.localize.sources.open_source`), pushes them through a
:class:`~edge.localize.pipeline.Localizer`, and hands every estimate to its
sinks: a text stream (one JSON line per frame), an
:class:`~edge.localize.broadcast.EstimateServer`, a
:class:`~edge.localize.speech.LiveVoice` (speech and the helper's page).
Under systemd (``Type=notify``) it tells the service manager when it is
ready and when it stops.
"""

from __future__ import annotations

import os
import signal
import socket
from collections.abc import Callable, Iterable

from edge.localize.pipeline import Estimate, Localizer


def sd_notify(state: str) -> bool:
    """Send ``state`` (e.g. ``"READY=1"``) to systemd's ``$NOTIFY_SOCKET``; False when absent."""
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr:
        return False
    if addr.startswith("@"):
        addr = "\0" + addr[1:]
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        try:
            s.connect(addr)
            s.sendall(state.encode())
        except OSError:
            return False
    return True


class StopFlag:
    """Set by SIGTERM/SIGINT (while installed) so the loop ends cleanly between frames."""

    def __init__(self) -> None:
        self.stop = False
        self._old: dict = {}

    def _handle(self, signum, frame) -> None:
        self.stop = True

    def install(self) -> StopFlag:
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


def run_live(source: Iterable, localizer: Localizer, out=None, server=None, announcer=None,
             max_frames: int | None = None, should_stop: Callable[[], bool] = lambda: False,
             on_estimate: Callable[[Estimate], None] | None = None, log=None,
             on_frame: Callable[[float, object], None] | None = None) -> int:
    """Localize every frame of ``source`` until it ends, ``max_frames`` or ``should_stop()``.

    ``out`` (a text stream) gets one JSON line per estimate, flushed; ``server``
    and ``announcer`` are optional sinks; ``log`` (a text stream) is told what
    was announced; ``on_frame(t_mono, thumbnail)`` sees every frame before it is
    localized (``edge localize --record``).  Returns the number of estimates.
    """
    count = 0

    def emit(estimates: list[Estimate]) -> None:
        nonlocal count
        for est in estimates:
            line = est.to_json()
            if out is not None:
                out.write(line + "\n")
                out.flush()
            if server is not None:
                server.publish(line)
            if announcer is not None:
                said = announcer.offer(est)
                if said and log is not None:
                    print(f"edge localize: said {said!r} (frame {est.frame})", file=log, flush=True)
            if on_estimate is not None:
                on_estimate(est)
            count += 1

    sd_notify("READY=1")
    frames = 0
    for t_mono, thumb in source:
        if on_frame is not None:
            on_frame(t_mono, thumb)
        emit(localizer.push(thumb, t_mono))
        frames += 1
        if should_stop() or (max_frames is not None and frames >= max_frames):
            break
    emit(localizer.flush())
    sd_notify("STOPPING=1")
    return count
