"""The SQLite index: round trip, schema version, migrations, damaged files."""

from __future__ import annotations

import json
import re
import sqlite3

import numpy as np
import pytest
import sqlite_utils

from edge.errors import IndexStoreError
from edge.index import open_index, schema

pytestmark = pytest.mark.device

SHA = "ab" * 32


def fill(path, dim=64, kind="ha"):
    rng = np.random.default_rng(0)
    enc = (rng.poisson(0.4, (30, dim)) if kind == "ha" else rng.normal(size=(30, dim)))
    enc = enc.astype(np.float32)
    meta = {"pass_id": "C3_P01", "route": "C3", "site": "lab", "device_profile": "headworn"}
    t = 100 + np.arange(30) / 15
    pos = np.linspace(0.0, 12.5, 30)
    with open_index(path, create=True) as ix:
        ix.add_model(SHA, method="sf_gabor", encoding=kind, scoring="chi2", dim=dim,
                     vocab_k=dim, vocab_route="C3", vocab_trained_on=["C3_P02", "C3_P03"],
                     meta={"graph": "x"})
        ix.add_pass(meta, t, t + 1.7e9, pos, path="/data/C3_P01.pass")
        ix.add_encodings("C3_P01", SHA, enc, seconds=1.5)
    return enc, t, pos


@pytest.mark.parametrize("kind", ["ha", "vlad"])
def test_round_trip(tmp_path, kind):
    path = tmp_path / "site.sqlite"
    enc, t, pos = fill(path, kind=kind)
    with open_index(path) as ix:
        assert ix.is_indexed("C3_P01", SHA)
        db = ix.load_encodings(SHA)
        assert db.kind == ("sparse" if kind == "ha" else "dense")
        np.testing.assert_array_equal(db.to_dense(), enc)
        np.testing.assert_array_equal(db.row(7), enc[7])
        np.testing.assert_allclose(db.positions, pos)
        assert ix.route("C3")["spoken_name"] == "corridor 3"
        assert ix.route("C3")["length_m"] == pytest.approx(12.5)
        m = ix.model()
        assert json.loads(m["vocab_trained_on"]) == ["C3_P02", "C3_P03"]
        assert ix.meta()["schema_version"] == str(schema.SCHEMA_VERSION)


def test_plain_tables_for_other_tools(tmp_path):
    path = tmp_path / "site.sqlite"
    enc, t, _ = fill(path)
    db = sqlite_utils.Database(path)
    assert {"meta", "routes", "passes", "frames", "models", "encodings", "indexed_passes"} <= set(
        db.table_names())
    frames = list(db.query("select * from frames order by idx"))
    assert len(frames) == 30 and frames[3]["device_profile"] == "headworn"
    assert frames[3]["t_mono"] == pytest.approx(t[3])
    row = next(db.query("select words, counts from encodings where frame_id = ?",
                        [frames[3]["id"]]))
    words = np.frombuffer(row["words"], "<u4")
    counts = np.frombuffer(row["counts"], "<f4")
    np.testing.assert_array_equal(words, np.flatnonzero(enc[3]))
    np.testing.assert_array_equal(counts, enc[3][words])
    assert sqlite3.connect(path).execute("PRAGMA user_version").fetchone()[0] == schema.SCHEMA_VERSION


def test_add_pass_is_idempotent_and_checks_frame_count(tmp_path):
    path = tmp_path / "site.sqlite"
    fill(path)
    meta = {"pass_id": "C3_P01", "route": "C3"}
    with open_index(path) as ix:
        ix.add_pass(meta, np.arange(30.0), None, np.arange(30.0))
        with pytest.raises(IndexStoreError, match="C3_P01.*30 frames.*29"):
            ix.add_pass(meta, np.arange(29.0), None, np.arange(29.0))
        with pytest.raises(IndexStoreError, match="shape"):
            ix.add_encodings("C3_P01", SHA, np.zeros((29, 64)))


def test_reencoding_replaces_partial_rows(tmp_path):
    path = tmp_path / "site.sqlite"
    enc, _, _ = fill(path)
    with open_index(path) as ix:
        ix.add_encodings("C3_P01", SHA, enc * 2)
        assert ix.conn.execute("select count(*) from encodings").fetchone()[0] == 30
        np.testing.assert_array_equal(ix.load_encodings(SHA).to_dense(), enc * 2)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(IndexStoreError, match="nope.sqlite.*does not exist"):
        open_index(tmp_path / "nope.sqlite")


def test_not_sqlite_names_the_file(tmp_path):
    bad = tmp_path / "junk.sqlite"
    bad.write_bytes(b"this is not a database at all" * 100)
    with pytest.raises(IndexStoreError, match="junk.sqlite.*not a readable SQLite"):
        open_index(bad)


def test_corrupt_index_names_the_file(tmp_path):
    path = tmp_path / "site.sqlite"
    fill(path)
    data = bytearray(path.read_bytes())
    page = 4096
    assert len(data) > 4 * page
    # Scribble over every page but the header page: b-tree pages become garbage.
    for off in range(page, len(data), page):
        data[off:off + 64] = b"\xff" * 64
    path.write_bytes(bytes(data))
    with pytest.raises(IndexStoreError, match=r"site\.sqlite.*(damaged|not a readable)"):
        open_index(path)


def test_quick_check_failure_names_the_file_and_the_damage(tmp_path):
    path = tmp_path / "site.sqlite"
    fill(path)
    conn = sqlite3.connect(path)
    try:
        page = conn.execute("SELECT pageno FROM dbstat WHERE name = 'frames_by_pass'").fetchone()[0]
    except sqlite3.OperationalError:
        pytest.skip("this SQLite has no dbstat table to find a b-tree page with")
    size = conn.execute("PRAGMA page_size").fetchone()[0]
    conn.close()
    data = bytearray(path.read_bytes())
    off = (page - 1) * size
    data[off + 3:off + 5] = (200).to_bytes(2, "big")   # the page claims 200 cells
    path.write_bytes(bytes(data))
    with pytest.raises(IndexStoreError) as exc:
        open_index(path)
    msg = str(exc.value)
    # SQLite's own words: "... tree page 16 ..." (3.40), "Tree 16 page 16 cell 198" (3.46)
    assert "site.sqlite is damaged (quick_check:" in msg
    assert re.search(r"tree (\d+ )?page", msg, re.IGNORECASE), msg
    assert "more" in msg and len(msg) < 400


def test_other_sqlite_file_is_not_an_index(tmp_path):
    path = tmp_path / "other.sqlite"
    sqlite_utils.Database(path)["dogs"].insert({"name": "Cleo"})
    with pytest.raises(IndexStoreError, match="other.sqlite.*not an edge index.*dogs"):
        open_index(path)


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "site.sqlite"
    fill(path)
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA user_version = 99")
    conn.commit()
    conn.close()
    with pytest.raises(IndexStoreError, match="version 99.*upgrade edge"):
        open_index(path)


def test_migrations_run_in_order_and_roll_back(tmp_path):
    path = tmp_path / "site.sqlite"
    conn = sqlite3.connect(path)
    schema.migrate(conn, "site", target=1)          # a version-1 file

    def add_notes(c):
        c.execute("ALTER TABLE routes ADD COLUMN notes TEXT")

    def broken(c):
        c.execute("ALTER TABLE routes ADD COLUMN more TEXT")
        raise RuntimeError("step fails")

    steps = {**schema.MIGRATIONS, 1: add_notes, 2: broken}
    with pytest.raises(RuntimeError):
        schema.migrate(conn, "site", target=3, migrations=steps)
    assert schema.user_version(conn) == 2
    cols = [r[1] for r in conn.execute("PRAGMA table_info(routes)")]
    assert "notes" in cols and "more" not in cols
    assert dict(conn.execute("select key, value from meta"))["schema_version"] == "2"
    with pytest.raises(IndexStoreError, match="no migration from schema version 2"):
        schema.migrate(conn, "site", target=3, migrations={})
