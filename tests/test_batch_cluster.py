"""The batch engine on a real Dask cluster: a scheduler and two workers on the loopback address.

A small evaluation run on the cluster gives, number for number, what it
gives in this process; killing a worker mid-run still finishes with the same
numbers (Dask reschedules its tasks); a worker running another ``edge`` is
refused before any work; an unreachable scheduler is a clear error.
"""

from __future__ import annotations

import json
import shutil
import threading
import time
from pathlib import Path

import pytest
from dask_cluster import LoopbackCluster
from test_evaluate_pipeline import TINY, _world

from edge.batch import open_engine
from edge.errors import BatchError
from edge.evaluate.config import Row
from edge.evaluate.dataset import list_passes
from edge.evaluate.pipeline import evaluate, method_status

pytestmark = pytest.mark.timeout(280)


def _rows():
    rows = [Row("random", "random", "random")]
    if method_status("dsift") is None:
        rows += [Row("dsift", "ha", "chi2"), Row("dsift", "vlad", "hellinger")]
    return rows


def _numbers(obj, out: Path):
    """``obj`` without what depends on where or how fast it ran (paths, timings)."""
    if isinstance(obj, dict):
        return {k: _numbers(v, out) for k, v in obj.items() if k not in ("path", "timings_s")}
    if isinstance(obj, list):
        return [_numbers(v, out) for v in obj]
    if isinstance(obj, str):
        return obj.replace(str(out), "OUT")
    return obj


def _results(path: Path) -> list:
    return _numbers(json.loads(path.read_text())["rows"], path.parent)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return _world(tmp_path_factory.mktemp("world"), routes=("C1",), passes=4, frames=12)


@pytest.fixture(scope="module")
def local_results(world, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    return _results(evaluate(out, list_passes(world), _rows(), TINY, jobs=1, seed=0))


@pytest.fixture
def cluster(tmp_path):
    with LoopbackCluster(tmp_path / "cluster") as c:
        c.start_scheduler()
        c.start_worker("w1")
        c.start_worker("w2")
        c.wait_for_workers(2)
        yield c


def test_cluster_evaluation_is_identical_to_the_local_one(world, local_results, cluster, tmp_path):
    out = tmp_path / "on-cluster"
    with open_engine(scheduler=cluster.address, shared=out / "cache") as engine:
        assert engine.workers == 2 and engine.where == cluster.address
        res = evaluate(out, list_passes(world), _rows(), TINY, seed=0, engine=engine)
        used = {w for c in engine.costs for w in [c.worker]}
    assert _results(res) == local_results
    assert len(used) == 2, f"the tasks ran on both workers, not {used}"
    meta = json.loads(res.read_text())["meta"]
    assert meta["engine"] == {"where": cluster.address, "workers": 2}
    assert meta["task_costs"]["encodings"]["tasks"] == 4 * len({r.method for r in _rows()} - {"random"})


def test_a_worker_killed_mid_run_changes_nothing(world, local_results, cluster, tmp_path):
    out = tmp_path / "killed"
    killed = threading.Event()

    def kill_when_encoding_starts():
        deadline = time.monotonic() + 200
        while time.monotonic() < deadline:
            if any((out / "cache" / "encodings").rglob("*.npy")) if (out / "cache").exists() else False:
                cluster.kill("w1")
                killed.set()
                return
            time.sleep(0.05)

    watcher = threading.Thread(target=kill_when_encoding_starts, daemon=True)
    watcher.start()
    with open_engine(scheduler=cluster.address, shared=out / "cache") as engine:
        res = evaluate(out, list_passes(world), _rows(), TINY, seed=0, engine=engine)
        workers_after = engine.workers
    watcher.join(timeout=5)
    assert killed.is_set(), "the worker was killed during the run"
    assert workers_after == 1
    assert _results(res) == local_results


def test_a_worker_of_another_edge_is_refused_before_any_work(world, tmp_path):
    import edge

    other = tmp_path / "other-edge"
    shutil.copytree(Path(edge.__file__).parent, other / "edge",
                    ignore=shutil.ignore_patterns("__pycache__"))
    init = other / "edge" / "__init__.py"
    init.write_text(init.read_text().replace(f'__version__ = "{edge.__version__}"',
                                             '__version__ = "0.0.0-other"'))
    out = tmp_path / "refused"
    with LoopbackCluster(tmp_path / "cluster") as c:
        c.start_scheduler()
        c.start_worker("good")
        c.start_worker("other", env={"PYTHONPATH": str(other)})
        c.wait_for_workers(2)
        with pytest.raises(BatchError) as err:
            with open_engine(scheduler=c.address, shared=out / "cache") as engine:
                evaluate(out, list_passes(world), _rows(), TINY, seed=0, engine=engine)
    message = str(err.value)
    assert "before any work" in message and "0.0.0-other" in message
    assert message.count("runs edge") == 1, "only the other worker is named"
    leftovers = [p for p in (out / "cache").rglob("*") if p.is_file()] if out.exists() else []
    assert leftovers == [], "nothing was computed"


def test_an_unreachable_scheduler_is_a_clear_error(monkeypatch):
    import socket

    from edge.batch import engine as engine_module

    monkeypatch.setattr(engine_module, "CONNECT_TIMEOUT_S", 2.0)
    with socket.socket() as s:       # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(BatchError, match=f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}"):
        with open_engine(scheduler=f"tcp://127.0.0.1:{port}"):
            pass
    with pytest.raises(BatchError, match="give an address such as tcp://HOST:8786"):
        with open_engine(scheduler="localhost"):
            pass


def test_the_scheduler_comes_from_the_environment(monkeypatch):
    from edge.batch import SCHEDULER_VARIABLE
    from edge.batch import engine as engine_module

    monkeypatch.setattr(engine_module, "CONNECT_TIMEOUT_S", 1.0)
    monkeypatch.setenv(SCHEDULER_VARIABLE, "tcp://127.0.0.1:9")
    with pytest.raises(BatchError, match="tcp://127.0.0.1:9"):
        with open_engine(jobs=1):
            pass


def test_index_add_on_the_cluster_writes_the_index_one_process_writes(cluster, tmp_path):
    """Workers encode, this process writes: the same rows, row for row, as a run in one process."""
    from test_index_atomic_site import dump, make_site

    from edge.index.build import index_passes

    site = make_site(tmp_path / "site")
    model = site["models"]["ha"]
    here = index_passes(tmp_path / "here.sqlite", site["passes"], model, show_progress=False)
    with open_engine(scheduler=cluster.address, files=[model], paths=site["passes"]) as engine:
        there = index_passes(tmp_path / "there.sqlite", site["passes"], model,
                             show_progress=False, engine=engine)
        used = {c.worker for c in engine.costs if c.kind == "index"}
    assert [(r.pass_id, r.status) for r in there] == [(r.pass_id, r.status) for r in here]
    assert len(used) == 2, used
    a, b = dump(tmp_path / "here.sqlite"), dump(tmp_path / "there.sqlite")
    assert a == b


def test_index_add_refuses_a_worker_with_other_model_bytes(cluster, tmp_path):
    from test_index_atomic_site import make_site

    from edge.index.build import index_passes

    site = make_site(tmp_path / "site")
    model = site["models"]["ha"]
    with open_engine(scheduler=cluster.address, files=[model], paths=site["passes"]) as engine:
        # the model changes after the check: the workers' own sha256 check refuses it
        original = model.read_bytes()
        model.write_bytes(site["models"]["vlad"].read_bytes())
        try:
            with pytest.raises(Exception, match="sha256|manifest|not the one"):
                index_passes(tmp_path / "x.sqlite", site["passes"], model, show_progress=False,
                             engine=engine)
        finally:
            model.write_bytes(original)


def test_vocab_train_samples_on_the_cluster_and_fits_the_same_words(world, cluster):
    import numpy as np

    from edge.passes import find_passes
    from edge.vocab import train_vocabulary

    passes = sorted(find_passes(world))
    args = dict(method="sf_gabor", k=16, frames_per_pass=5, descriptors_per_frame=30,
                engine="graph", show_progress=False)
    here = train_vocabulary(passes, **args)
    with open_engine(scheduler=cluster.address, paths=passes) as engine:
        there = train_vocabulary(passes, batch=engine, **args)
        assert {c.kind for c in engine.costs} == {"vocab-samples"}
        assert len({c.worker for c in engine.costs}) == 2
    assert np.array_equal(here.words, there.words)
    assert here.sampling == there.sampling and here.trained_on == there.trained_on
