"""No hangs: batch workers never fork a process with native thread pools, and no test runs forever."""

from __future__ import annotations

import os
import threading
import tomllib
from pathlib import Path

import numpy as np
import pytest

from edge.batch import open_engine
from edge.batch.threads import START_METHOD

REPO = Path(__file__).resolve().parent.parent

#: Changed by the test in this process only; a forked worker would inherit the change,
#: a spawned one imports this module afresh and sees the original value.
MARK = "as imported"


def _mark(_item):
    return MARK


def _worker_facts(item):
    import cv2

    cv2.setNumThreads(1)  # where forked workers of a threaded parent used to wait forever
    img = np.full((64, 64), item, np.uint8)
    return item, os.getpid(), float(cv2.GaussianBlur(img, (5, 5), 1.0).mean()), \
        os.environ.get("OMP_NUM_THREADS")


@pytest.mark.timeout(90)
def test_engine_workers_are_fresh_interpreters_not_forks(monkeypatch):
    assert START_METHOD == "spawn"
    monkeypatch.setattr(f"{__name__}.MARK", "changed in the parent")
    with open_engine(jobs=2) as engine:
        assert engine.workers == 2
        assert engine.map("mark", _mark, [1, 2], ["a", "b"]) == ["as imported", "as imported"]
    # jobs=1 runs in this process
    with open_engine(jobs=1) as engine:
        assert engine.where == "this process"
        assert engine.map("mark", _mark, [1]) == ["changed in the parent"]


@pytest.mark.timeout(90)
def test_engine_after_native_thread_pools_started_does_not_hang():
    import cv2
    import onnxruntime as ort  # noqa: F401 - its thread pools are created on import of sessions

    cv2.setNumThreads(2)
    done = []

    def busy():  # OpenCV's pool busy in another thread while the workers start
        img = np.random.default_rng(0).integers(0, 255, (480, 640), dtype=np.uint8)
        for _ in range(30):
            cv2.GaussianBlur(img, (9, 9), 2.0)
        done.append(True)

    t = threading.Thread(target=busy)
    t.start()
    try:
        with open_engine(jobs=2) as engine:
            out = engine.map("facts", _worker_facts, [3, 5, 7, 9], ["3", "5", "7", "9"])
    finally:
        t.join()
    assert [o[0] for o in out] == [3, 5, 7, 9]
    assert [o[2] for o in out] == [3.0, 5.0, 7.0, 9.0]
    assert {o[1] for o in out} - {os.getpid()}, "the jobs ran in worker processes"
    assert os.getpid() not in {o[1] for o in out}
    assert {o[3] for o in out} == {"1"}, "each worker runs its libraries on one thread"
    assert done == [True]


@pytest.mark.timeout(90)
def test_engine_keeps_order_shares_equal_keys_and_handles_empty():
    with open_engine(jobs=2) as engine:
        assert engine.map("facts", _worker_facts, []) == []
        out = engine.map("facts", _worker_facts, [1, 2, 3, 1], ["1", "2", "3", "1"])
        assert [o[0] for o in out] == [1, 2, 3, 1]
        assert out[0] == out[3], "two items of one key are one task"
        costs = engine.cost_summary()["facts"]
        assert costs["tasks"] == 3 and costs["cpu_s"] >= 0


def test_no_pool_in_edge_forks():
    """Every multiprocessing pool in edge and its tools names a start method that is not fork."""
    offenders = []
    for root in (REPO / "edge", REPO / "tools"):
        for path in root.rglob("*.py"):
            text = path.read_text()
            for n, line in enumerate(text.splitlines(), 1):
                code = line.split("#", 1)[0]
                if ('get_context("fork")' in code or "get_context('fork')" in code
                        or "os.fork(" in code or "set_start_method(\"fork\"" in code
                        or ("Pool(" in code and "get_context" not in code and "mp." in code)):
                    offenders.append(f"{path.relative_to(REPO)}:{n}: {line.strip()}")
    assert not offenders, offenders


def test_each_test_has_a_timeout_with_a_stack_dump(pytestconfig):
    """pytest-timeout is active (from the test extra) with the suite's limit and method."""
    with open(REPO / "pyproject.toml", "rb") as f:
        project = tomllib.load(f)
    opts = project["tool"]["pytest"]["ini_options"]
    assert opts["timeout"] == 300
    assert opts["timeout_method"] == "signal"
    assert 0 < opts["faulthandler_timeout"] < opts["timeout"]
    assert any(d.startswith("pytest-timeout") for d in project["project"]["optional-dependencies"]["test"])
    assert pytestconfig.pluginmanager.hasplugin("timeout")
    assert float(pytestconfig.getini("timeout")) == 300.0


@pytest.mark.timeout(120)
def test_ctrl_c_stops_a_map_on_local_workers_and_leaves_no_worker_behind():
    """SIGINT while the client waits for Dask tasks: it stops within seconds, workers and all."""
    import signal
    import subprocess
    import sys
    import time

    # a shell that starts a job in the background (as CI may) leaves SIGINT ignored in it;
    # the script restores what an interactive terminal gives
    script = ("import signal, time\n"
              "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
              "from edge.batch import open_engine\n"
              "with open_engine(2) as engine:\n"
              "    print('ready', flush=True)\n"
              "    engine.map('sleep', time.sleep, [60, 60], ['a', 'b'])\n"
              "print('not stopped', flush=True)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(2)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        stopped_in = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode != 0 and "not stopped" not in out
    assert "KeyboardInterrupt" in err
    assert stopped_in < 30, stopped_in
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.5)
    else:
        pytest.fail("worker processes were left running after the client stopped")
