"""A real Dask cluster on the loopback address for tests: ``dask scheduler`` and ``dask worker``.

Each process is started in its own session (so killing a worker kills its
nanny and the worker process under it) and stopped when the test ends.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

DASK = str(Path(sys.executable).with_name("dask"))


class LoopbackCluster:
    """``dask scheduler`` on 127.0.0.1 (a free port) and ``dask worker`` processes."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.scheduler_file = self.folder / "scheduler.json"
        self.procs: dict[str, subprocess.Popen] = {}
        self.address = ""

    def _start(self, name: str, args: list[str], env: dict | None = None) -> subprocess.Popen:
        log = open(self.folder / f"{name}.log", "wb")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen([DASK, *args], stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True, env={**os.environ, **(env or {})},
                                cwd=self.folder)
        self.procs[name] = proc
        return proc

    def start_scheduler(self) -> str:
        self._start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--dashboard-address", "127.0.0.1:0", "--scheduler-file",
                                  str(self.scheduler_file)])
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.scheduler_file.is_file():
                try:
                    self.address = json.loads(self.scheduler_file.read_text())["address"]
                    return self.address
                except (ValueError, KeyError):
                    pass
            if self.procs["scheduler"].poll() is not None:
                break
            time.sleep(0.2)
        raise RuntimeError("dask scheduler did not start: "
                           + (self.folder / "scheduler.log").read_text()[-2000:])

    def start_worker(self, name: str, env: dict | None = None) -> subprocess.Popen:
        return self._start(name, ["worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                                  "--nworkers", "1", "--no-dashboard", "--name", name,
                                  "--local-directory", str(self.folder / name)], env)

    def wait_for_workers(self, n: int, timeout: float = 90.0) -> None:
        from distributed import Client

        with Client(self.address, timeout="20s") as client:
            client.wait_for_workers(n, timeout=timeout)

    def kill(self, name: str) -> None:
        """SIGKILL a process and everything in its session (a worker's nanny and worker)."""
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=30)

    def stop(self) -> None:
        for name in [n for n in self.procs if n != "scheduler"] + ["scheduler"]:
            self.kill(name)

    def __enter__(self) -> LoopbackCluster:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
