"""The Pico firmware's protocol and decoder, under real MicroPython where it can run.

MicroPython's WebAssembly port (npm ``@micropython/micropython-webassembly-pyscript``)
runs under Node; set ``EDGE_MICROPYTHON_MJS`` to its ``micropython.mjs`` or
install it under ``/opt/micropython-wasm`` (``.ci/run`` does).  The firmware's
glue (``main.py``) runs under CPython with a small ``machine`` stand-in.
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
import types
from pathlib import Path

import pytest

from edge.hardware.quadrature import QuadratureDecoder
from edge.hardware.serial_proto import EDGE, HEARTBEAT, HELLO, FrameDecoder, Message, encode

FIRMWARE = Path(__file__).resolve().parent.parent / "firmware" / "pico"
CANDIDATES = [
    os.environ.get("EDGE_MICROPYTHON_MJS", ""),
    "/opt/micropython-wasm/node_modules/@micropython/micropython-webassembly-pyscript/micropython.mjs",
]


@pytest.fixture(scope="module")
def micropython(tmp_path_factory):
    """Run a script under MicroPython; returns its stdout."""
    node = shutil.which("node")
    mjs = next((c for c in CANDIDATES if c and Path(c).is_file()), None)
    if node is None or mjs is None:
        pytest.skip("MicroPython WebAssembly port not found (npm install "
                    "@micropython/micropython-webassembly-pyscript; set EDGE_MICROPYTHON_MJS)")

    work = tmp_path_factory.mktemp("micropython")

    def run(*sources: str) -> str:
        script = work / "script.py"
        script.write_text("\n".join(sources) + "\n")
        r = subprocess.run(
            [node, mjs, str(script)], stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 0 and not r.stderr.strip(), r.stderr[-2000:]
        return r.stdout

    return run


MESSAGES = [
    Message(HELLO, 0, 1_234, 0, 0xDEADBEEF, 1),
    Message(EDGE, 1, 2_000_000, 1),
    Message(EDGE, 2, 2**40 + 17, -5),
    Message(HEARTBEAT, 3, 2**63 + 1, 2**31 - 1),
    Message(EDGE, 2**32 - 1, 0, -(2**31)),
]


def test_firmware_frames_equal_host_frames_under_micropython(micropython):
    calls = "\n".join(
        f"print(pack({m.kind}, {m.seq}, {m.t_us}, {m.ticks}, {m.boot_id or 0}).hex())" for m in MESSAGES
    )
    out = micropython((FIRMWARE / "edgeproto.py").read_text(), "import sys", "print(sys.implementation.name)", calls)
    lines = out.split()
    assert lines[0] == "micropython"
    assert lines[1:] == [encode(m).hex() for m in MESSAGES]
    stream = b"".join(bytes.fromhex(h) for h in lines[1:])
    assert FrameDecoder().feed(stream) == MESSAGES


def _walk(n, seed):
    rng = random.Random(seed)
    states, s = [], 0
    for _ in range(n):
        r = rng.random()
        if r < 0.45:
            s = [1, 3, 0, 2][s]  # forward: 00->01->11->10->00
        elif r < 0.85:
            s = [2, 0, 3, 1][s]  # backward
        elif r < 0.93:
            s ^= 3  # impossible
        states.append(s)
    return states


def test_firmware_decoder_equals_host_decoder_under_micropython(micropython):
    states = _walk(3000, seed=11)
    digits = "".join(map(str, states))
    driver = f"q = Quadrature(0)\nfor c in {digits!r}:\n    q.update(int(c))\nprint(q.ticks, q.errors)"
    ticks, errors = map(int, micropython((FIRMWARE / "quad.py").read_text(), driver).split())
    host = QuadratureDecoder(initial=0)
    for k, s in enumerate(states):
        host.sample(k * 1e-3, s)
    host.flush()
    assert (ticks, errors) == (host.ticks, host.errors)
    assert errors > 0


class _Pin:
    IN, PULL_UP, IRQ_RISING, IRQ_FALLING = 0, 1, 1, 2

    def __init__(self, n, mode=None, pull=None):
        self.n, self.level, self.handler = n, 1 if pull else 0, None

    def value(self):
        return self.level

    def irq(self, handler, trigger):
        self.handler = handler

    def set(self, level):
        if level != self.level:
            self.level = level
            self.handler(self)


class _Clock:
    """Stands in for main.Clock64: raw readings are already 64-bit here."""

    def __init__(self):
        self.t = 10_000

    def raw(self):
        return self.t

    def extend(self, raw):
        return raw

    def now(self):
        return self.t


@pytest.fixture
def firmware_main(monkeypatch):
    machine = types.SimpleNamespace(Pin=_Pin)
    micropython = types.SimpleNamespace(alloc_emergency_exception_buf=lambda n: None)
    monkeypatch.setitem(sys.modules, "machine", machine)
    monkeypatch.setitem(sys.modules, "micropython", micropython)
    monkeypatch.syspath_prepend(str(FIRMWARE))
    for name in ("main", "edgeproto", "quad"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    import main

    yield main
    for name in ("main", "edgeproto", "quad"):
        sys.modules.pop(name, None)


def test_firmware_bridge_output_decodes_on_host(firmware_main):
    import io

    a, b = _Pin(2, pull=1), _Pin(3, pull=1)
    out, clock = io.BytesIO(), _Clock()
    bridge = firmware_main.Bridge(a, b, out, clock)
    a.irq(bridge.on_edge, 3)
    b.irq(bridge.on_edge, 3)
    bridge.hello()
    cycle = [(b, 0), (a, 0), (b, 1), (a, 1)]  # from 11, forward is 11 -> 10 -> 00 -> 01 -> 11
    for k in range(40):
        clock.t += 1500
        pin, level = cycle[k % 4]
        pin.set(level)
        if k % 7 == 0:
            bridge.service()
    bridge.service()
    clock.t += 100_000
    bridge.heartbeat()
    msgs = FrameDecoder().feed(out.getvalue())
    assert msgs[0].kind == HELLO and msgs[-1].kind == HEARTBEAT
    edges = [m for m in msgs if m.kind == EDGE]
    assert [m.ticks for m in edges] == list(range(1, 41))
    assert [m.t_us for m in edges] == [10_000 + 1500 * k for k in range(1, 41)]
    assert [m.seq for m in msgs] == list(range(len(msgs)))


def test_every_firmware_file_compiles_under_micropython(micropython):
    for path in sorted(FIRMWARE.glob("*.py")):
        out = micropython(f"code = compile({path.read_text()!r}, {path.name!r}, 'exec')", "print('ok')")
        assert out.split() == ["ok"], path.name


def test_firmware_clock_extends_wrapping_ticks(firmware_main, monkeypatch):
    """Clock64 under a ticks_us that wraps at 2**30, as on the rp2 port."""
    period = 2**30
    now = {"t": period - 500}
    fake_time = types.SimpleNamespace(
        ticks_us=lambda: now["t"] % period,
        ticks_diff=lambda a, b: ((a - b + period // 2) % period) - period // 2,
    )
    monkeypatch.setattr(firmware_main, "time", fake_time)
    clock = firmware_main.Clock64()
    raws = []
    for _ in range(5):
        now["t"] += 300  # crosses the wrap
        raws.append(clock.raw())
    assert [clock.extend(r) for r in raws] == [300, 600, 900, 1200, 1500]
    now["t"] += 10
    assert clock.now() == 1510
