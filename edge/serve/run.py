"""Starting the page beside a command: the server, its panel, the address printed."""

from __future__ import annotations

import sys
from contextlib import contextmanager

from edge.serve.panels import RecordingPanel, WearerPanel
from edge.serve.server import PanelServer, parse_address
from edge.serve.state import LiveState


def announce(command: str, server: PanelServer, out=None) -> None:
    """Print the page's whole address (with its token) where the user reads it."""
    print(f"edge {command}: live page at {server.url}", file=out or sys.stderr, flush=True)


@contextmanager
def record_page(address: str, token: str | None = None, out=None):
    """Serve the surveyor's page at ``address`` ("ADDR:PORT") while the block records; yields the panel."""
    host, port = parse_address(address)
    state = LiveState("record")
    panel = RecordingPanel(state)
    server = PanelServer(state, host, port, token, controls=panel.controls()).start()
    panel.server = server
    announce("record", server, out)
    try:
        yield panel
    finally:
        server.close()


@contextmanager
def wearer_page(address: str, token: str | None = None, names=None, lengths=None, ask=None,
                out=None, command: str = "localize"):
    """Serve the wearer's helper page at ``address`` while the block runs; yields the panel."""
    host, port = parse_address(address)
    state = LiveState("localize")
    panel = WearerPanel(state, names, lengths)
    server = PanelServer(state, host, port, token, ask=ask).start()
    panel.server = server
    announce(command, server, out)
    try:
        yield panel
    finally:
        server.close()


class WaitsInRealTime:
    """A simulated clock whose ``sleep`` waits in real time instead of advancing it.

    While ``edge record --camera synthetic --http`` waits for the page's Start,
    the recorder sleeps on its clock; on the synthetic world's ManualClock that
    would walk the whole corridor before anyone pressed Start.  Everything
    else is the simulated clock's.
    """

    def __init__(self, clock) -> None:
        self.clock = clock

    def sleep(self, seconds: float) -> None:
        import time

        time.sleep(max(0.0, seconds))

    def __getattr__(self, name):
        return getattr(self.clock, name)


def waits_in_real_time(devices):
    """``devices`` with :class:`WaitsInRealTime` around a simulated clock (others unchanged)."""
    import dataclasses

    if devices is None or not hasattr(devices.clock, "advance"):
        return devices
    return dataclasses.replace(devices, clock=WaitsInRealTime(devices.clock))
