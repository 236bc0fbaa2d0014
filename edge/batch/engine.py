"""The batch engine: ``Engine.map`` over tasks, in this process or on Dask distributed.

:func:`open_engine` gives an :class:`Engine` (see :mod:`edge.batch`): in
process for one job, a ``LocalCluster`` of ``jobs`` single-thread worker
processes, or an existing cluster's workers (``scheduler=`` or
``EDGE_DASK_SCHEDULER``) once :func:`edge.batch.facts.check_workers` has
accepted them.

``engine.map(kind, func, items, keys=...)`` returns ``[func(item) ...]`` in
the order of ``items``.  ``func`` must be a module-level function (workers
import it by name) and the items picklable.  Each task is keyed
``edge-<kind>-<key>``: the content hash of what it makes, so identical work
submitted by two clients of one scheduler runs once.  A worker that dies
mid-task has its tasks rescheduled by Dask on the others; a task that raises
stops the map with that error (an ``edge`` error as it is, a missing module
as :class:`~edge.errors.BatchError` naming the module and the worker).

Every task's CPU and wall time is kept in :attr:`Engine.costs`
(:class:`TaskCost`), so a run reports what each kind of task cost.

Waits for tasks poll (:data:`POLL_S`) instead of blocking on a lock: the
client runs Dask's event loop in other threads, and a Ctrl-C that lands in
one of them would otherwise never reach the waiting main thread.  A stopped
map cancels its unfinished tasks.
"""

from __future__ import annotations

import logging
import os
import sys
import time
import uuid
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

from edge.errors import BatchError, EdgeError
from edge.progress import progress

#: Environment variable naming the scheduler of ``--scheduler``'s default.
SCHEDULER_VARIABLE = "EDGE_DASK_SCHEDULER"
#: Seconds between looks at unfinished tasks (how soon Ctrl-C stops a wait).
POLL_S = 0.1
#: Seconds to wait for a scheduler to answer, and for its first worker.
CONNECT_TIMEOUT_S = 10.0
WORKER_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class TaskCost:
    """What one task cost: ``cpu_s`` (its process's CPU time), ``wall_s``, and its ``units``.

    ``units`` is the task's size in its kind's unit (frames, point-word
    distances, ...; the caller's choice), so costs compare across task sizes.
    """

    kind: str
    key: str
    cpu_s: float
    wall_s: float
    units: float
    worker: str


def run_task(func: Callable, item) -> tuple[object, float, float, str]:
    """Worker side: ``(func(item), CPU s, wall s, worker)`` with one native thread."""
    from edge.batch.threads import one_thread

    one_thread()
    c0, w0 = time.process_time(), time.perf_counter()
    result = func(item)
    return result, time.process_time() - c0, time.perf_counter() - w0, _worker_name()


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


class Engine:
    """Maps tasks over this process or a Dask client's workers (see the module docstring)."""

    def __init__(self, client=None, cluster=None, log: Callable[[str], None] | None = None) -> None:
        self.client = client
        self.cluster = cluster
        self.log = log or _stderr
        self.costs: list[TaskCost] = []
        self.ledger: Path | None = None

    def keep_ledger(self, path: str | Path) -> None:
        """Append every finished task's :class:`TaskCost` to ``path`` as one JSON line.

        The ledger outlives an interrupted run: :func:`read_ledger` gives what
        each task cost even when the run never finished.
        """
        self.ledger = Path(path)
        self.ledger.parent.mkdir(parents=True, exist_ok=True)

    def _keep(self, cost: TaskCost) -> None:
        self.costs.append(cost)
        if self.ledger is not None:
            import json

            line = json.dumps({**asdict(cost), "at": time.time()}) + "\n"
            try:
                with open(self.ledger, "a", encoding="utf-8") as f:
                    f.write(line)      # one short line per write: whole, or cut and skipped
            except OSError as exc:
                self.log(f"edge: warning: cannot append to the cost ledger {self.ledger}: {exc}")
                self.ledger = None

    @property
    def workers(self) -> int:
        """Worker processes the tasks run on (1 in process)."""
        if self.client is None:
            return 1
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    @property
    def where(self) -> str:
        """``"this process"``, ``"local cluster"`` or the scheduler's address."""
        if self.client is None:
            return "this process"
        return "local cluster" if self.cluster is not None else str(self.client.scheduler.address)

    def map(self, kind: str, func: Callable, items: Sequence, keys: Sequence[str] | None = None,
            units: Sequence[float] | None = None, desc: str = "", unit: str = "task") -> list:
        """``[func(item) for item in items]`` as tasks of ``kind``; results in the order of ``items``.

        ``keys``: content hash of each task's result (default: its position,
        which only shares work within one map); ``units``: each task's size
        for :attr:`costs`.
        """
        items = list(items)
        if not items:
            return []
        keys = [str(k) for k in keys] if keys is not None else [f"{i}" for i in range(len(items))]
        units = list(units) if units is not None else [1.0] * len(items)
        if not (len(keys) == len(units) == len(items)):
            raise ValueError("keys and units must have one entry per item")
        if self.client is None:
            out = []
            for item, key, size in progress(list(zip(items, keys, units, strict=True)),
                                            total=len(items), desc=desc, unit=unit):
                value, cpu, wall, worker = run_task(func, item)
                self._keep(TaskCost(kind, key, cpu, wall, float(size), worker))
                out.append(value)
            return out
        return self._map_dask(kind, func, items, keys, units, desc, unit)

    def imap(self, kind: str, func: Callable, items: Sequence, keys: Sequence[str],
             window: int | None = None, desc: str = "", unit: str = "task") -> Iterator:
        """``func(item)`` for each item, yielded in the order of ``items`` as they finish.

        At most ``window`` tasks (default: twice the workers) are submitted
        ahead of the one the caller waits for, so large results (a pass's
        encodings) do not pile up in memory.  Costs are kept as by :meth:`map`.
        """
        items, keys = list(items), [str(k) for k in keys]
        if len(keys) != len(items):
            raise ValueError("keys must have one entry per item")
        shown = progress(range(len(items)), total=len(items), desc=desc, unit=unit)
        if self.client is None:
            for item, key, _ in zip(items, keys, shown, strict=True):
                value, cpu, wall, worker = run_task(func, item)
                self._keep(TaskCost(kind, key, cpu, wall, 1.0, worker))
                yield value
            return
        window = window or 2 * self.workers
        futures: dict[int, object] = {}
        try:
            for i, _ in zip(range(len(items)), shown, strict=True):
                for j in range(i, min(i + window, len(items))):
                    if j not in futures:
                        futures[j] = self.client.submit(run_task, func, items[j], pure=False,
                                                        key=f"edge-{kind}-{keys[j]}")
                fut = futures.pop(i)
                while not fut.done():          # polled: Ctrl-C stops the wait (module docstring)
                    time.sleep(POLL_S)
                try:
                    value, cpu, wall, worker = fut.result()
                except Exception:  # noqa: BLE001 - translated below, with the worker's view
                    raise _task_error(kind, fut) from None
                fut.release()
                self._keep(TaskCost(kind, keys[i], cpu, wall, 1.0, worker))
                yield value
        finally:
            if futures:
                self.client.cancel(list(futures.values()))

    def _map_dask(self, kind, func, items, keys, units, desc, unit) -> list:
        futures = {}
        size_of = {}
        for item, key, size in zip(items, keys, units, strict=True):
            name = f"edge-{kind}-{key}"
            if name not in futures:
                futures[name] = self.client.submit(run_task, func, item, key=name, pure=False)
                size_of[name] = float(size)
        values = {}
        try:
            for fut in progress(_as_completed(list(futures.values())), total=len(futures),
                                desc=desc, unit=unit):
                try:
                    value, cpu, wall, worker = fut.result()
                except Exception:  # noqa: BLE001 - translated, with the worker's view
                    raise _task_error(kind, fut) from None
                values[fut.key] = value
                self._keep(TaskCost(kind, str(fut.key).removeprefix(f"edge-{kind}-"),
                                           cpu, wall, size_of[fut.key], worker))
        finally:
            pending = [f for f in futures.values() if not f.done()]
            if pending:
                self.client.cancel(pending)
            for f in futures.values():
                f.release()
        return [values[f"edge-{kind}-{k}"] for k in keys]

    def cost_summary(self) -> dict[str, dict]:
        """Per task kind: tasks, CPU and wall seconds (total, mean, max), units and CPU s per unit."""
        by_kind: dict[str, list[TaskCost]] = defaultdict(list)
        for c in self.costs:
            by_kind[c.kind].append(c)
        out = {}
        for kind, cs in by_kind.items():
            cpu = sum(c.cpu_s for c in cs)
            units = sum(c.units for c in cs)
            out[kind] = {"tasks": len(cs), "cpu_s": cpu, "cpu_s_mean": cpu / len(cs),
                         "cpu_s_max": max(c.cpu_s for c in cs),
                         "wall_s": sum(c.wall_s for c in cs),
                         "units": units, "cpu_s_per_unit": cpu / units if units else None,
                         "workers": sorted({c.worker for c in cs})}
        return out

    def cost_rows(self) -> list[dict]:
        """Every task's :class:`TaskCost` as a dict (for a JSON ledger)."""
        return [asdict(c) for c in self.costs]


def _as_completed(futures: list) -> Iterator:
    """Yield ``futures`` as they finish, polling every :data:`POLL_S` seconds.

    Not ``distributed.as_completed``: it waits on a lock without a timeout,
    and a Ctrl-C delivered to another of the client's threads then never
    wakes the main thread; a short sleep lets the ``KeyboardInterrupt`` in.
    """
    pending = list(futures)
    while pending:
        still = []
        for fut in pending:
            if fut.done():
                yield fut
            else:
                still.append(fut)
        pending = still
        if pending:
            time.sleep(POLL_S)


def read_ledger(path: str | Path) -> list[TaskCost]:
    """The :class:`TaskCost` lines of a ledger (a line cut by a crash is skipped)."""
    import json

    out = []
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return []
    for line in text.splitlines():
        try:
            row = json.loads(line)
            out.append(TaskCost(str(row["kind"]), str(row["key"]), float(row["cpu_s"]),
                                float(row["wall_s"]), float(row["units"]), str(row["worker"])))
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _task_error(kind: str, fut) -> Exception:
    """The error a failed (or cancelled) task stands for, in ``edge``'s family where it is not."""
    if fut.status == "cancelled":
        return BatchError(f"{kind} task {fut.key} was cancelled by the Dask scheduler (it lost "
                          "its workers, or was shut down); run again: finished tasks are kept")
    try:
        exc = fut.exception()
    except Exception as other:  # noqa: BLE001 - the scheduler is gone
        return BatchError(f"{kind} task {fut.key}: its result cannot be fetched ({other})")
    if isinstance(exc, EdgeError):
        return exc
    if isinstance(exc, ImportError):
        name = getattr(exc, "name", None) or str(exc)
        return BatchError(f"a Dask worker lacks the module {name} a {kind} task needs ({exc}): "
                          "install 'edge[build,batch]' on every worker")
    killed = type(exc).__name__ == "KilledWorker"
    if killed:
        return BatchError(f"{kind} task {fut.key} took down several Dask workers in turn (out "
                          f"of memory?): {exc}; give the workers more memory or fewer jobs")
    return BatchError(f"{kind} task {fut.key} failed on its Dask worker: "
                      f"{type(exc).__name__}: {exc}")


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise BatchError("more than one job, or a scheduler, needs Dask distributed, which is "
                         "not installed: pip install 'edge[batch]' (or run with --jobs 1)") from exc
    return distributed


def _dashboard() -> str | None:
    """``":0"`` (any free port) when the dashboard's dependency is there, else ``None``."""
    import importlib.util

    if os.environ.get("EDGE_DASK_DASHBOARD", "1") == "0":
        return None
    return ":0" if importlib.util.find_spec("bokeh") is not None else None


@contextmanager
def open_engine(jobs: int = 1, scheduler: str | None = None, shared: str | Path | None = None,
                files: Sequence[str | Path] = (), paths: Sequence[str | Path] = (),
                log: Callable[[str], None] | None = None) -> Iterator[Engine]:
    """The :class:`Engine` of ``jobs`` local workers or of ``scheduler``'s cluster.

    ``scheduler``: ``tcp://HOST:PORT`` (default ``$EDGE_DASK_SCHEDULER``);
    ``shared``: a folder every worker must see (the cache), probed;
    ``files``: files every worker must have with the client's bytes (models,
    vocabularies); ``paths``: inputs every worker must see (pass folders).  Prints where the work runs and the dashboard's address.
    Raises :class:`BatchError` when the scheduler cannot be reached or a
    worker is refused (:func:`edge.batch.facts.check_workers`).
    """
    log = log or _stderr
    scheduler = scheduler or os.environ.get(SCHEDULER_VARIABLE) or None
    if jobs < 1:
        raise BatchError(f"jobs {jobs}: give at least 1 worker process")
    if scheduler is None and jobs == 1:
        yield Engine(log=log)
        return
    _import_distributed()
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        import dask

        with dask.config.set({"distributed.worker.multiprocessing-method": "spawn"}):
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                   dashboard_address=_dashboard(), silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        client = _connect(Client, scheduler)
    try:
        _check(client, shared, files, paths, log, local=cluster is not None)
        engine = Engine(client, cluster, log)
        link = client.dashboard_link if _has_dashboard(client) else None
        log(f"edge: Dask {engine.where}: {engine.workers} worker(s) x 1 thread"
            + (f"; dashboard {link}" if link else "; no dashboard (pip install bokeh for one)"))
        yield engine
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _connect(client_type, address: str):
    if "://" not in address:
        raise BatchError(f"scheduler {address!r}: give an address such as tcp://HOST:8786")
    try:
        client = client_type(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError) as exc:
        raise BatchError(f"cannot reach the Dask scheduler at {address} ({exc}); start one "
                         f"with 'dask scheduler' there, or unset --scheduler / "
                         f"{SCHEDULER_VARIABLE} to run locally") from exc
    try:
        client.wait_for_workers(1, timeout=WORKER_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        client.close()
        raise BatchError(f"the Dask scheduler at {address} has no workers after "
                         f"{WORKER_TIMEOUT_S:.0f} s; start some with 'dask worker {address}'") from exc
    return client


def _has_dashboard(client) -> bool:
    try:
        return "dashboard" in (client.scheduler_info().get("services") or {})
    except Exception:  # noqa: BLE001 - an old scheduler without services info
        return False


def _check(client, shared, files, paths, log, local: bool) -> None:
    """Compare every worker's facts with this client's (see :mod:`edge.batch.facts`)."""
    from edge.atomic import write_text
    from edge.batch.facts import check_workers, worker_facts

    files = tuple(str(Path(f).resolve()) for f in files)
    probe = probe_text = None
    if shared is not None and not local:
        folder = Path(shared).resolve()
        folder.mkdir(parents=True, exist_ok=True)
        probe_text = uuid.uuid4().hex
        probe = folder / f".edge-probe-{probe_text[:12]}"
        write_text(probe, probe_text)
    try:
        seen = tuple(str(Path(p).resolve()) for p in paths)
        mine = worker_facts(files, paths=seen)
        theirs = client.run(worker_facts, files, str(probe) if probe else None, paths=seen)
        for warning in check_workers(mine, theirs, probe_text):
            log(f"edge: warning: {warning}")
    finally:
        if probe is not None:
            probe.unlink(missing_ok=True)
