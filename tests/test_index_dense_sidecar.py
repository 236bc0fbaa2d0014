"""The rows sidecar of dense encodings (VLAD, LW_COLOR): `edge.index.sidecar`'s dense file.

A synthetic VLAD index (16 words x 12 dimensions, five passes on two routes) is written
through the real `Index`; its rows loaded through the sidecar (fresh, damaged, stale,
switched off) are compared with those SQLite holds, and the compact VLAD query's answers
through the sidecar with its answers from memory.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from edge.errors import IndexStoreError
from edge.index import Matcher, make_matcher, open_index
from edge.index.mapped_rows import DenseRowFacts
from edge.index.sidecar import open_dense_sidecar, sidecar_path
from edge.index.vlad_compact import CompactVladMatcher

pytestmark = pytest.mark.device

WORDS, D = 16, 12
E = WORDS * D
SHA = "f" * 64
PASSES = [("C1", 1, 40), ("C1", 2, 35), ("C1", 3, 30), ("C2", 1, 25), ("C2", 2, 20)]


def vlad_rows(rng, n):
    x = rng.standard_normal((n, E)) * np.repeat(rng.gamma(0.5, 1.0, (1, WORDS)), D, axis=1)
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def add_pass(path, route, k, n, seed):
    with open_index(path) as ix:
        ix.index_pass({"pass_id": f"{route}_P{k:02d}", "route": route}, np.arange(n) * 0.2,
                      None, np.linspace(0, 20, n), SHA, vlad_rows(np.random.default_rng(seed), n))


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    path = tmp_path_factory.mktemp("dense") / "site.sqlite"
    with open_index(path, create=True) as ix:
        ix.add_model(SHA, method="sf_gabor", encoding="vlad", scoring="hellinger", dim=E)
    for i, (route, k, n) in enumerate(PASSES):
        add_pass(path, route, k, n, seed=i)
    return path


@pytest.fixture
def index(site, tmp_path):
    path = tmp_path / "site.sqlite"
    shutil.copy(site, path)
    return path


def load(path, sidecar=True, **kw):
    with open_index(path, check="catalog" if sidecar else "file") as ix:
        return ix.load_encodings(SHA, sidecar=sidecar, **kw)


def same_rows(a, b):
    assert len(a) == len(b) and a.kind == b.kind == "dense"
    for name in ("frame_ids", "frame_idx", "positions"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert list(a.pass_ids) == list(b.pass_ids) and list(a.routes) == list(b.routes)
    np.testing.assert_array_equal(np.asarray(a.dense), np.asarray(b.dense))


@pytest.mark.parametrize("select", [{}, {"routes": ["C2"]}, {"exclude_passes": ["C1_P02"]},
                                    {"routes": ["C1"], "exclude_passes": ["C1_P01"]}])
def test_rows_from_the_sidecar_are_the_rows_from_sqlite(index, select):
    want = load(index, sidecar=False, **select)
    got = load(index, **select)  # written, then mapped
    again = load(index, **select)  # mapped
    assert sidecar_path(index, SHA).is_file()
    for db in (got, again):
        assert isinstance(db.sidecar, DenseRowFacts)
        assert not db.dense.flags.writeable
        same_rows(db, want)
        rows = np.array([3, 0, 1, 2, len(db) - 1, 7])
        np.testing.assert_array_equal(db.sidecar.read_rows(rows), want.dense[rows])


def test_switched_off_everything_comes_from_sqlite(index, monkeypatch):
    monkeypatch.setenv("EDGE_INDEX_SIDECAR", "off")
    db = load(index)
    assert db.sidecar is None and db.dense.flags.writeable
    assert not sidecar_path(index, SHA).exists()


def flip(path, offset):
    with open(path, "r+b") as fh:
        fh.seek(offset)
        b = fh.read(1)
        fh.seek(offset)
        fh.write(bytes([b[0] ^ 0x40]))


def dense_offset(index):
    rows, why = open_dense_sidecar(sidecar_path(index, SHA), _key(index))
    assert why == "ok"
    return rows.file.offsets["dense"], rows.file.offsets["row_crc"]


def _key(index):
    from edge.index.sidecar import DENSE_FORMAT, content_key

    with open_index(index) as ix:
        return content_key(ix.conn, ix.model(SHA), DENSE_FORMAT)[0]


def test_a_flipped_byte_in_a_row_is_detected_and_the_row_read_from_the_index(index, capsys):
    want = load(index, sidecar=False)
    load(index)
    base, _ = dense_offset(index)
    row = 50
    flip(sidecar_path(index, SHA), base + row * E * 4 + 17)
    db = load(index)  # opens: the rows themselves are checked as read
    got = db.sidecar.read_rows(np.arange(45, 55))
    np.testing.assert_array_equal(got, want.dense[45:55])
    err = capsys.readouterr().err
    assert "damaged" in err and str(sidecar_path(index, SHA)) in err and "C1_P02" in err
    assert not sidecar_path(index, SHA).exists()  # removed: the next start writes it again
    same_rows(db, want)  # the whole map, with the pass patched in
    same_rows(load(index), want)
    assert sidecar_path(index, SHA).is_file()


def test_a_flipped_byte_seen_by_the_whole_map_is_detected(index, capsys):
    want = load(index, sidecar=False)
    load(index)
    base, _ = dense_offset(index)
    flip(sidecar_path(index, SHA), base + 120 * E * 4 + 3)
    same_rows(load(index), want)
    assert "C2_P01" in capsys.readouterr().err


def test_a_damaged_header_or_row_checksum_rebuilds_the_sidecar(index, capsys):
    want = load(index, sidecar=False)
    load(index)
    _, crc = dense_offset(index)
    for offset in (crc + 5, 40):
        flip(sidecar_path(index, SHA), offset)
        same_rows(load(index), want)
        assert "built again" in capsys.readouterr().err
        assert dense_offset(index)  # whole again


def test_a_changed_index_rebuilds_the_sidecar(index):
    first = load(index)
    key = first.sidecar.content_key
    add_pass(index, "C2", 3, 15, seed=99)
    db = load(index)
    assert len(db) == len(first) + 15 and db.sidecar.content_key != key
    same_rows(db, load(index, sidecar=False))


def test_rows_that_disagree_with_the_index_are_refused_naming_the_file(index):
    load(index)
    base, _ = dense_offset(index)
    db = load(index)
    with open_index(index) as ix:  # the index's rows change under the running process
        ix.conn.execute("UPDATE encodings SET vector = ? WHERE frame_id = "
                        "(SELECT id FROM frames WHERE pass_id = 'C1_P01' AND idx = 2)",
                        (np.zeros(E, np.float32).tobytes(),))
        ix.conn.commit()
    flip(sidecar_path(index, SHA), base + 2 * E * 4)
    with pytest.raises(IndexStoreError, match="site.sqlite"):
        db.sidecar.read_rows(np.array([2]))


@pytest.mark.parametrize("query", ["projected", "windowed"])
def test_the_compact_query_answers_the_same_through_the_sidecar(index, tmp_path, query):
    memory, mapped = load(index, sidecar=False), load(index)
    queries = vlad_rows(np.random.default_rng(5), 6)
    opts = {"dims": 24, "rerank": 20, "fit_rows": 100}
    a = make_matcher(memory, query, **opts)
    b = make_matcher(mapped, query, **opts)
    assert isinstance(b._rows.file, DenseRowFacts) and b._rows.dense is None
    assert mapped._dense is None  # the compact query never maps the rows whole
    for q in queries:
        ra, rb = a.query(q, k=5), b.query(q, k=5)
        assert [m.row for m in ra.matches] == [m.row for m in rb.matches]
        np.testing.assert_allclose(ra.scores, rb.scores, rtol=1e-6, atol=1e-7)
    exact = Matcher(mapped, copy=False)  # the exact query reads the map (a copy)
    np.testing.assert_allclose(exact.scores(queries[0]), Matcher(memory).scores(queries[0]),
                               rtol=1e-6, atol=1e-7)


def test_the_compact_cache_is_keyed_by_the_sidecar_content_key(index, tmp_path):
    cache = tmp_path / "vlad.npz"
    sel = {"routes": ["C1"]}
    m = CompactVladMatcher(load(index, **sel), dims=16, fit_rows=80, cache=cache)
    assert m.cache_status == "saved"
    db = load(index, **sel)
    db._whole = None  # a row read would fail: the cache is found by the key alone
    again = CompactVladMatcher(db, dims=16, fit_rows=80, cache=cache)
    assert again.cache_status == "loaded"
    np.testing.assert_array_equal(again._z, m._z)
    add_pass(index, "C1", 4, 10, seed=7)
    assert CompactVladMatcher(load(index, **sel), dims=16, fit_rows=80,
                              cache=cache).cache_status == "saved"
