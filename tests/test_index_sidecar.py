"""The rows sidecar (`edge.index.sidecar`): the same rows, the same answers, never trusted when
it does not match.

A real SF_GABOR HA model (random words) encodes three toy passes of route C1 into a real
SQLite index; a fourth pass, of route C2, is written through `Index.index_pass` with
synthetic histograms.  A held-out toy pass is localized through `Localizer.from_index`
with every query; its estimates with the sidecar (fresh, damaged, cut short, stale,
unwritable) are compared with those read from SQLite alone.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest
from toy_passes import strip, write_pass

from edge.errors import IndexStoreError

K = 64


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    from edge.graphs.build import build_model, save_model
    from edge.graphs.runtime import load_encoder
    from edge.index import index_passes
    from edge.passes import open_pass
    from edge.vocab import Vocabulary

    root = tmp_path_factory.mktemp("sidecar")
    texture = strip(14.0, 5)
    passes = [write_pass(root, texture, k) for k in (1, 2, 3, 4)]
    words = np.random.default_rng(0).standard_normal((K, 136)).astype(np.float32)
    words /= np.linalg.norm(words, axis=1, keepdims=True)
    model = root / "ha.onnx"
    save_model(build_model("sf_gabor", "ha", Vocabulary(words, "sf_gabor", ["X_P01"], "C1")),
               model)
    index = root / "site.sqlite"
    index_passes(index, passes[:3], model, show_progress=False)
    add_synthetic_pass(index, model, "C2_P01", "C2", seed=1)
    with open_pass(passes[3]) as p:
        frames = [(float(t), th) for t, th in zip(p.times(), p.thumbnails(), strict=True)]
    return {"root": root, "index": index, "model": model, "encoder": load_encoder(model),
            "frames": frames[:8]}


def add_synthetic_pass(index, model, pass_id: str, route: str, seed: int, n: int = 30) -> None:
    from edge.index import open_index
    from edge.index.build import model_sha256

    rng = np.random.default_rng(seed)
    rows = rng.poisson(0.6, size=(n, K)).astype(np.float32)
    rows[3] = 0.0  # a frame without words
    with open_index(index) as ix:
        ix.index_pass({"pass_id": pass_id, "route": route}, np.arange(n) / 4.0, None,
                      np.linspace(0, 9, n), model_sha256(model), rows)


def copy_site(site, tmp_path):
    index = tmp_path / "site.sqlite"
    shutil.copy(site["index"], index)
    return index


def sidecar_of(index, site):
    from edge.index.build import model_sha256
    from edge.index.sidecar import sidecar_path

    return sidecar_path(index, model_sha256(site["model"]))


def estimates(site, index, query="windowed", sidecar=True, **kw) -> list[dict]:
    """Every estimate of the held-out frames, all fields but the latency."""
    from edge.localize.pipeline import Localizer

    loc = Localizer.from_index(index, site["encoder"], query=query, sidecar=sidecar, **kw)
    out = [e for t, th in site["frames"] for e in loc.push(th, t)] + loc.flush()
    return [{k: v for k, v in dataclasses.asdict(e).items() if k != "latency_s"} for e in out]


def load(index, sha, sidecar, **kw):
    from edge.index import open_index

    with open_index(index, check="catalog" if sidecar else "file") as ix:
        return ix.load_encodings(sha, sidecar=sidecar, **kw)


@pytest.mark.parametrize("select", [{}, {"routes": ["C1"]}, {"routes": ["C2", "C1"]},
                                    {"exclude_passes": ["C1_P02"]},
                                    {"routes": ["C1"], "exclude_passes": ["C1_P01"]}])
def test_rows_from_the_sidecar_are_the_rows_from_sqlite(site, tmp_path, select):
    from edge.index.build import model_sha256

    index = copy_site(site, tmp_path)
    sha = model_sha256(site["model"])
    want = load(index, sha, sidecar=False, **select)
    for _ in range(2):  # written by the first load, read by the second
        got = load(index, sha, sidecar=True, **select)
        for name in ("frame_ids", "frame_idx", "positions", "indptr"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
        assert got.pass_ids.tolist() == want.pass_ids.tolist()
        assert got.routes.tolist() == want.routes.tolist()
        np.testing.assert_array_equal(got.words.astype(np.int64), want.words.astype(np.int64))
        np.testing.assert_array_equal(got.values, want.values)
        assert (got.kind, got.dim, got.model) == (want.kind, want.dim, want.model)
    assert sidecar_of(index, site).is_file()


@pytest.mark.parametrize("query", ["windowed", "projected", "exact"])
def test_estimates_with_the_sidecar_are_those_without(site, tmp_path, query):
    index = copy_site(site, tmp_path)
    want = estimates(site, index, query, sidecar=False, query_options={"cache": None}
                     if query != "exact" else None)
    assert not sidecar_of(index, site).exists()
    opts = {"cache": None} if query != "exact" else None
    assert estimates(site, index, query, query_options=opts) == want      # writes it
    assert estimates(site, index, query, query_options=opts) == want      # maps it
    assert estimates(site, index, query, route="C1", query_options=opts) == \
        estimates(site, index, query, sidecar=False, route="C1", query_options=opts)


def test_the_projection_cache_is_keyed_by_the_sidecar_without_reading_rows(site, tmp_path):
    from edge.localize.pipeline import Localizer, projection_cache_path

    index = copy_site(site, tmp_path)
    want = estimates(site, index, "projected", sidecar=False, query_options={"cache": None})
    first = Localizer.from_index(index, site["encoder"], query="projected")
    assert first.matcher.cache_status == "saved"
    again = Localizer.from_index(index, site["encoder"], query="projected")
    assert again.matcher.cache_status == "loaded"
    np.testing.assert_array_equal(again.matcher._z, first.matcher._z)
    assert projection_cache_path(index, first.matcher.db.model["sha256"]).is_file()
    assert estimates(site, index, "projected") == want


def damage(path, how: str) -> None:
    data = bytearray(path.read_bytes())
    if how == "header":
        data[40] ^= 0x20
    elif how == "rows":           # a byte of the values, near the end
        data[-200] ^= 0x01
    elif how == "words":          # a byte in the middle of the arrays
        data[len(data) // 2] ^= 0x80
    elif how == "truncated":
        data = data[:len(data) // 3]
    elif how == "empty":
        data = bytearray()
    elif how == "garbage":
        data = bytearray(b"not a sidecar at all\n" * 50)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("how", ["header", "rows", "words", "truncated", "empty", "garbage"])
def test_a_damaged_sidecar_never_changes_an_estimate(site, tmp_path, capsys, how):
    """Damage found on open rebuilds the sidecar; damage in the word ids or values, found
    when a row is read (or before the arrays are used whole), is read from the index."""
    from edge.index.build import model_sha256
    from edge.index.sidecar import content_key, open_sidecar

    index = copy_site(site, tmp_path)
    sha = model_sha256(site["model"])
    want = estimates(site, index, sidecar=False, query_options={"cache": None})
    estimates(site, index, query_options={"cache": None})
    side = sidecar_of(index, site)
    damage(side, how)
    capsys.readouterr()
    assert estimates(site, index, query_options={"cache": None}) == want
    got, truth = load(index, sha, sidecar=True), load(index, sha, sidecar=False)
    np.testing.assert_array_equal(got.values, truth.values)      # checked whole
    np.testing.assert_array_equal(got.words.astype(np.int64), truth.words.astype(np.int64))
    err = capsys.readouterr().err
    assert f"edge: warning: the rows sidecar {side} is damaged" in err
    assert "built again from the index" in err or "read from the index instead" in err
    assert estimates(site, index, query_options={"cache": None}) == want
    from edge.index import open_index

    with open_index(index) as ix:  # and it was written again, whole
        key, _ = content_key(ix.conn, ix.model(sha))
    rows, why = open_sidecar(side, key)
    assert why == "ok" and rows is not None
    assert not list(tmp_path.glob(".*.tmp*"))


def test_a_damaged_row_met_while_localizing_is_read_from_the_index(site, tmp_path, capsys):
    from edge.localize.pipeline import Localizer

    index = copy_site(site, tmp_path)
    want = estimates(site, index, "projected", sidecar=False, query_options={"cache": None})
    estimates(site, index, "projected")     # writes the sidecar and the projection cache
    loc = Localizer.from_index(index, site["encoder"], query="projected")
    assert loc.matcher.cache_status == "loaded" and loc.matcher.db.sidecar is not None
    side = sidecar_of(index, site)
    with open(side, "r+b") as fh:           # the last rows' values, after it was opened
        fh.seek(-4000, 2)
        tail = fh.read(3992)
        fh.seek(-4000, 2)
        fh.write(bytes(b ^ 0x10 for b in tail))
    capsys.readouterr()
    got = [e for t, th in site["frames"] for e in loc.push(th, t)] + loc.flush()
    got = [{k: v for k, v in dataclasses.asdict(e).items() if k != "latency_s"} for e in got]
    assert got == want
    assert "read from the index instead" in capsys.readouterr().err
    assert not side.exists()                # the next start writes it again


def test_a_stale_sidecar_is_rebuilt_when_a_pass_is_added_or_replaced(site, tmp_path, capsys):
    index = copy_site(site, tmp_path)
    estimates(site, index, query_options={"cache": None})
    side = sidecar_of(index, site)
    before = side.read_bytes()
    add_synthetic_pass(index, site["model"], "C2_P02", "C2", seed=2)
    capsys.readouterr()
    got = estimates(site, index, query_options={"cache": None})
    assert "warning" not in capsys.readouterr().err       # stale is not damage
    assert got == estimates(site, index, sidecar=False, query_options={"cache": None})
    assert side.read_bytes() != before
    # the same pass_id with other rows (edge index add --replace): stale again
    from edge.index import open_index
    from edge.index.build import model_sha256

    before = side.read_bytes()
    with open_index(index) as ix:
        rows = np.random.default_rng(9).poisson(0.6, size=(30, K)).astype(np.float32)
        assert ix.index_pass({"pass_id": "C2_P02", "route": "C2", "created_wall": 1.0},
                             np.arange(30) / 4.0, None, np.linspace(0, 9, 30),
                             model_sha256(site["model"]), rows, replace=True,
                             fingerprint="f" * 64) == "replaced"
    sha = model_sha256(site["model"])
    got = load(index, sha, sidecar=True)
    np.testing.assert_array_equal(got.values, load(index, sha, sidecar=False).values)
    assert side.read_bytes() != before


def test_an_unwritable_sidecar_costs_a_warning_not_an_answer(site, tmp_path, capsys, monkeypatch):
    from edge.index import sidecar

    index = copy_site(site, tmp_path)
    want = estimates(site, index, sidecar=False, query_options={"cache": None})

    def refuse(*_a, **_k):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(sidecar, "write_sidecar", refuse)
    capsys.readouterr()
    assert estimates(site, index, query_options={"cache": None}) == want
    assert "cannot keep the index's rows" in capsys.readouterr().err
    assert not sidecar_of(index, site).exists()


def test_switched_off_by_the_environment(site, tmp_path, monkeypatch):
    index = copy_site(site, tmp_path)
    monkeypatch.setenv("EDGE_INDEX_SIDECAR", "off")
    estimates(site, index, query_options={"cache": None})
    assert not sidecar_of(index, site).exists()


def test_a_catalog_checked_index_checks_the_whole_file_before_reading_rows(site, tmp_path):
    import sqlite3

    from edge.index import open_index
    from edge.index.build import model_sha256

    index = copy_site(site, tmp_path)
    conn = sqlite3.connect(index)
    page_size = conn.execute("PRAGMA page_size").fetchone()[0]
    pages = [p for (p,) in conn.execute("SELECT pageno FROM dbstat WHERE name = 'encodings'")]
    conn.close()
    data = bytearray(index.read_bytes())
    at = (pages[len(pages) // 2] - 1) * page_size
    data[at:at + 8] = b"\xff" * 8                     # a b-tree page header
    index.write_bytes(bytes(data))
    with open_index(index, check="catalog") as ix:    # the catalog is sound
        assert ix.checked == "catalog"
        with pytest.raises(IndexStoreError, match="damaged"):
            ix.load_encodings(model_sha256(site["model"]), sidecar=True)
    with pytest.raises(IndexStoreError, match="damaged|malformed"):
        open_index(index)                              # the whole file: refused on open


def test_a_sidecar_survives_damage_to_the_rows_it_was_built_from(site, tmp_path):
    """Built from checked rows, it answers as the undamaged index; the file's own checks
    still refuse the damaged file when it is read another way."""
    import sqlite3

    from edge.index.build import model_sha256

    index = copy_site(site, tmp_path)
    want = estimates(site, index, sidecar=False, query_options={"cache": None})
    estimates(site, index, query_options={"cache": None})
    conn = sqlite3.connect(index)
    conn.execute("UPDATE encodings SET counts = zeroblob(length(counts)) WHERE rowid = 5")
    conn.commit()
    conn.close()
    assert estimates(site, index, query_options={"cache": None}) == want
    with pytest.raises(IndexStoreError, match="checksum"):
        load(index, model_sha256(site["model"]), sidecar=False)


def test_dense_encodings_are_kept_in_a_sidecar_of_their_own(tmp_path):
    from edge.index import open_index

    index = tmp_path / "site.sqlite"
    sha = "d" * 64
    with open_index(index, create=True) as ix:
        ix.add_model(sha, "lw_color", "none", "euclidean", 8)
        ix.index_pass({"pass_id": "C1_P01", "route": "C1"}, np.arange(5.0), None,
                      np.arange(5.0), sha, np.ones((5, 8), np.float32))
    db = load(index, sha, sidecar=True)
    assert db.kind == "dense" and db.sidecar is not None and len(db) == 5
    np.testing.assert_array_equal(db.dense, np.ones((5, 8), np.float32))
    assert len(list(tmp_path.glob("*.rows"))) == 1  # tests/test_index_dense_sidecar.py


def test_the_exact_query_keeps_its_inverted_file_and_never_trusts_a_damaged_one(site, tmp_path,
                                                                                capsys):
    from edge.index.sidecar import derived_path

    index = copy_site(site, tmp_path)
    want = estimates(site, index, "exact", sidecar=False)
    assert estimates(site, index, "exact") == want
    postings = derived_path(sidecar_of(index, site), "postings")
    assert postings.is_file()
    assert estimates(site, index, "exact") == want                  # mapped
    data = bytearray(postings.read_bytes())
    data[len(data) // 2] ^= 0x04
    postings.write_bytes(bytes(data))
    capsys.readouterr()
    assert estimates(site, index, "exact") == want
    assert f"{postings} is damaged" in capsys.readouterr().err
    postings.write_bytes(postings.read_bytes()[:100])                # cut short
    assert estimates(site, index, "exact") == want


def test_the_word_probe_from_the_sidecar_is_the_one_from_sqlite_and_is_kept(site, tmp_path):
    from edge.index.build import model_sha256
    from edge.index.fast import ProjectedMatcher

    index = copy_site(site, tmp_path)
    sha = model_sha256(site["model"])
    plain = ProjectedMatcher(load(index, sha, sidecar=False))  # rows in memory, no cache
    assert plain.probe.rows.size > 0
    load(index, sha, sidecar=True)  # writes the sidecar
    cache = tmp_path / "proj.npz"
    ProjectedMatcher(load(index, sha, sidecar=True), cache=cache)  # fits, keeps both
    postings = tmp_path / "proj.npz.probe-0.1.postings"
    assert postings.is_file()
    postings.unlink()  # the projection loads; the probe is built from the sidecar's blocks
    mapped = ProjectedMatcher(load(index, sha, sidecar=True), cache=cache)
    assert mapped.cache_status == "loaded" and postings.is_file()
    for name in ("ptr", "rows", "vals", "idf"):
        np.testing.assert_array_equal(getattr(mapped.probe, name), getattr(plain.probe, name))
    again = ProjectedMatcher(load(index, sha, sidecar=True), cache=cache)
    assert isinstance(again.probe.rows, np.memmap) or again.probe.rows.base is not None
    np.testing.assert_array_equal(again.probe.rows, plain.probe.rows)
