"""The batch engine in this process: order, costs, the ledger, and errors as they are."""

from __future__ import annotations

import json

import pytest

from edge.batch import open_engine
from edge.batch.engine import read_ledger
from edge.errors import ConfigError


def _square(x):
    return x * x


def _refuse(x):
    raise ConfigError(f"value {x}: refused")


def test_map_and_imap_keep_order_and_costs(tmp_path):
    with open_engine(1) as engine:
        engine.keep_ledger(tmp_path / "costs.jsonl")
        assert engine.map("sq", _square, [3, 1, 2], ["a", "b", "c"], [3.0, 1.0, 2.0]) == [9, 1, 4]
        assert list(engine.imap("sq2", _square, [5, 4], ["d", "e"])) == [25, 16]
        summary = engine.cost_summary()
    assert summary["sq"]["tasks"] == 3 and summary["sq"]["units"] == 6.0
    assert summary["sq2"]["tasks"] == 2 and summary["sq"]["workers"] == ["local"]
    rows = read_ledger(tmp_path / "costs.jsonl")
    assert [(r.kind, r.key) for r in rows] == [("sq", "a"), ("sq", "b"), ("sq", "c"),
                                               ("sq2", "d"), ("sq2", "e")]


def test_a_line_cut_by_a_crash_is_skipped(tmp_path):
    ledger = tmp_path / "costs.jsonl"
    good = {"kind": "k", "key": "1", "cpu_s": 1.5, "wall_s": 2.0, "units": 3.0, "worker": "w"}
    ledger.write_text(json.dumps(good) + "\n" + json.dumps(good)[:20])
    rows = read_ledger(ledger)
    assert len(rows) == 1 and rows[0].cpu_s == 1.5
    assert read_ledger(tmp_path / "absent.jsonl") == []


def test_an_edge_error_in_a_task_arrives_as_it_is():
    with open_engine(1) as engine, pytest.raises(ConfigError, match="value 7: refused"):
        engine.map("x", _refuse, [7])


def test_keys_and_units_must_match_the_items():
    with open_engine(1) as engine, pytest.raises(ValueError):
        engine.map("x", _square, [1, 2], ["only one"])


def _needs_a_missing_module(_x):
    import edge_module_nobody_installed  # noqa: F401


@pytest.mark.timeout(120)
def test_errors_from_local_workers():
    """On Dask workers too: an edge error arrives as it is; a missing module names itself."""
    from edge.errors import BatchError

    with open_engine(2) as engine:
        with pytest.raises(ConfigError, match="value 7: refused"):
            engine.map("x", _refuse, [7], ["seven"])
        with pytest.raises(BatchError, match="lacks the module edge_module_nobody_installed"):
            engine.map("y", _needs_a_missing_module, [1], ["one"])
        # the engine still works after failed tasks
        assert engine.map("z", _square, [4], ["four"]) == [16]
