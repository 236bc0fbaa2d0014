"""The client's check of its workers (edge.batch.facts): each refusal names the worker and the fix."""

from __future__ import annotations

import pytest

from edge.batch.facts import check_workers, code_fingerprint, file_sha256, worker_facts
from edge.errors import BatchError


def _facts(**change):
    facts = worker_facts()
    facts.update(change)
    return facts


def test_facts_of_this_process(tmp_path):
    import edge

    f = tmp_path / "model.onnx"
    f.write_bytes(b"graph")
    facts = worker_facts((str(f), str(tmp_path / "absent")), paths=(str(tmp_path), "/no/such"))
    assert facts["edge"] == edge.__version__
    assert facts["code"] == code_fingerprint() and len(facts["code"]) == 64
    assert facts["files"][str(f)] == file_sha256(f) and facts["files"][str(tmp_path / "absent")] is None
    assert facts["unseen"] == ["/no/such"]
    assert facts["missing"] == []


def test_identical_workers_pass_and_library_versions_only_warn():
    mine = worker_facts()
    assert check_workers(mine, {"tcp://a:1": _facts(), "tcp://b:1": _facts()}) == []
    libs = dict(mine["libraries"], numpy="0.1")
    warnings = check_workers(mine, {"tcp://a:1": _facts(libraries=libs)})
    assert len(warnings) == 1 and "numpy 0.1" in warnings[0] and "tcp://a:1" in warnings[0]


@pytest.mark.parametrize("change, words", [
    ({"edge": "9.9"}, ["runs edge 9.9", "install the same edge"]),
    ({"code": "0" * 64}, ["with other code", "same checkout"]),
    ({"missing": ["onnx", "sklearn"]}, ["lacks onnx, sklearn", "edge[build,batch]"]),
    ({"unseen": ["/data/a.pass"]}, ["cannot see 1 of the inputs", "/data/a.pass"]),
    ({"probe": None}, ["does not see the cache folder", "--cache"]),
])
def test_each_mismatch_is_refused_naming_the_worker(change, words):
    with pytest.raises(BatchError) as err:
        check_workers(worker_facts(), {"tcp://good:1": _facts(probe="token"),
                                       "tcp://bad:1": _facts(**{"probe": "token", **change})},
                      probe_text="token")
    message = str(err.value)
    assert "before any work" in message and "tcp://bad:1" in message and "tcp://good:1" not in message
    for w in words:
        assert w in message


def test_a_file_with_other_bytes_or_unreadable_is_refused(tmp_path):
    f = tmp_path / "m.onnx"
    f.write_bytes(b"one")
    mine = worker_facts((str(f),))
    with pytest.raises(BatchError, match="other bytes at"):
        check_workers(mine, {"tcp://w:1": _facts(files={str(f): "f" * 64})})
    with pytest.raises(BatchError, match="cannot read"):
        check_workers(mine, {"tcp://w:1": _facts(files={str(f): None})})


def test_no_workers_is_refused():
    with pytest.raises(BatchError, match="no workers"):
        check_workers(worker_facts(), {})


def test_one_job_needs_no_dask_and_more_names_the_extra():
    """On a device (no Dask installed) one-job batch work runs in process; more jobs say what to install."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "for m in ('dask', 'distributed'): sys.modules[m] = None  # not installed on a device\n"
        "import edge.cli.cmd_index, edge.index.build\n"
        "from edge.batch import open_engine\n"
        "from edge.errors import BatchError\n"
        "with open_engine(1) as e: print(e.map('x', abs, [-1, -2]), e.where)\n"
        "try:\n"
        "    with open_engine(2): pass\n"
        "except BatchError as exc: print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "[1, 2] this process" in out.stdout
    assert "pip install 'edge[batch]'" in out.stdout
