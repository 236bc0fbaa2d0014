"""A damaged index is reported, never answered from: bit flips, index b-trees, hand edits.

The site (:mod:`test_index_atomic_site`): four real passes encoded by a real
sparse (HA) and a real dense (VLAD) ONNX encoder into a real SQLite file.
Each damaged copy is read by ``edge index info``, ``edge index verify`` and
``Index.load_encodings``: each either reports the damage (an
IndexStoreError, an ``edge: error:`` line and exit status 1) or gives exactly
what the undamaged file gives.
"""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import sqlite3
import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_index_atomic_site import make_site

from edge.cli import main
from edge.errors import IndexStoreError


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    s = make_site(tmp_path_factory.mktemp("integrity"))
    index = s["root"] / "site.sqlite"
    p = s["passes"]
    for model, passes in (("ha", p), ("vlad", p[:2])):
        assert main(["index", "add", *map(str, passes), "--index", str(index),
                     "--model", str(s["models"][model])]) == 0
    s["index"] = index
    conn = sqlite3.connect(index)
    s["shas"] = [r[0] for r in conn.execute("SELECT sha256 FROM models ORDER BY encoding")]
    s["page_size"] = conn.execute("PRAGMA page_size").fetchone()[0]
    s["pages"] = {}
    for name, page in conn.execute("SELECT name, pageno FROM dbstat"):
        s["pages"].setdefault(name, []).append(page)
    conn.close()
    s["base"] = outcomes(index, s["shas"])
    assert s["base"]["info"][0] == 0 and s["base"]["verify"][0] == 0
    assert all(r[0] == "ok" for r in s["base"]["load"])
    return s


def run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def summary(db) -> tuple:
    """Everything an EncodingSet answers from, as comparable values."""
    m = db.model
    arrays = (db.frame_ids, db.frame_idx, db.pass_ids, db.routes, db.positions,
              db.dense, db.indptr, db.words, db.values)
    return ((m["sha256"], m["encoding"], m["scoring"], m["dim"], m["window"], m["meta_json"]),
            db.kind, db.dim,
            tuple(None if a is None else (a.dtype.str, a.shape, a.tolist() if a.dtype == object
                                          else a.tobytes()) for a in arrays))


def outcomes(path: Path, shas: list[str]) -> dict:
    from edge.index import open_index

    load = []
    for sha in shas:
        try:
            with open_index(path) as ix:
                load.append(("ok", summary(ix.load_encodings(sha)),
                             summary(ix.load_encodings(sha, exclude_passes=["C1_P01"]))))
        except IndexStoreError as exc:
            load.append(("error", str(exc)))
    info, verify = (tuple(x.replace(str(path), "INDEX") if isinstance(x, str) else x
                          for x in run(["index", command, "--index", str(path)]))
                    for command in ("info", "verify"))
    load = [tuple(x.replace(str(path), "INDEX") if isinstance(x, str) else x for x in r)
            for r in load]
    return {"load": load, "info": info, "verify": verify}


def without_spoken_names(text: str) -> str:
    return re.sub(r"^route (\S+) \('[^\n]*?', ", r"route \1 (..., ", text, flags=re.M)


def check_damaged_copy(s, data: bytes, offset: int, bit: int):
    damaged = bytearray(data)
    damaged[offset] ^= 1 << bit
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "site.sqlite"
        path.write_bytes(bytes(damaged))
        got = outcomes(path, s["shas"])
    base = s["base"]
    for (rc, _out, err), name in ((got["info"], "info"), (got["verify"], "verify")):
        assert rc in (0, 1), (name, rc, err)          # never an internal error
        if rc == 1:
            assert err.startswith("edge: error: ") or "\nedge: error: " in err, err
    if got["info"][0] == 0:
        # the only column no checksum covers: routes.spoken_name (yours to edit)
        same = got["info"][1] == base["info"][1]
        assert same or without_spoken_names(got["info"][1]) == without_spoken_names(
            base["info"][1]), (offset, bit, got["info"][1])
    if got["verify"][0] == 0:
        assert got["load"] == base["load"]
        assert without_spoken_names(got["info"][1]) == without_spoken_names(base["info"][1])
    for mine, theirs in zip(got["load"], base["load"], strict=True):
        assert mine[0] == "error" or mine == theirs, (offset, bit)
        if mine[0] == "error":
            assert "INDEX" in mine[1]
    return got


@st.composite
def flips(draw, s, size: int):
    """A bit to flip: anywhere, in the header, or in a page of a chosen table or index."""
    where = draw(st.sampled_from(["anywhere", "header", *sorted(s["pages"])]))
    if where == "anywhere":
        offset = draw(st.integers(0, size - 1))
    elif where == "header":
        offset = draw(st.integers(0, 99))
    else:
        page = draw(st.sampled_from(s["pages"][where]))
        offset = (page - 1) * s["page_size"] + draw(st.integers(0, s["page_size"] - 1))
    return min(offset, size - 1), draw(st.integers(0, 7))


def flip_test(s, data, examples: int, derandomize: bool):
    raw = s["index"].read_bytes()

    @settings(max_examples=examples, deadline=None, derandomize=derandomize,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(st.data())
    def body(d):
        offset, bit = d.draw(flips(s, len(raw)))
        check_damaged_copy(s, raw, offset, bit)

    body()


def test_bit_flips_are_reported_or_change_nothing(site):
    flip_test(site, None, examples=40, derandomize=True)


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_many_bit_flips_are_reported_or_change_nothing(site):
    flip_test(site, None, examples=1000, derandomize=False)


# -- each class of damage, deterministically ------------------------------------
def varint(buf: bytes, i: int) -> tuple[int, int]:
    v = 0
    for k in range(9):
        b = buf[i + k]
        if k == 8:
            return (v << 8) | b, i + 9
        v = (v << 7) | (b & 0x7F)
        if b < 0x80:
            return v, i + k + 1
    raise AssertionError


SIZES = {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8, 7: 8, 8: 0, 9: 0}


def index_rowid_bytes(data: bytes, page: int, page_size: int) -> list[int]:
    """Offsets in the file of the last byte of each cell's rowid on an index leaf page."""
    base = (page - 1) * page_size
    head = base + (100 if page == 1 else 0)
    if data[head] != 0x0A:      # not an index leaf page
        return []
    n = int.from_bytes(data[head + 3:head + 5], "big")
    out = []
    for c in range(n):
        cell = base + int.from_bytes(data[head + 8 + 2 * c:head + 10 + 2 * c], "big")
        size, i = varint(data, cell)
        hsize, j = varint(data, i)
        types, k = [], j
        while k < i + hsize:
            t, k = varint(data, k)
            types.append(t)
        lengths = [SIZES[t] if t < 12 else (t - 12) // 2 for t in types]
        if i + size > base + page_size:
            continue            # overflowing cell
        end = i + hsize + sum(lengths)
        if types[-1] in (1, 2, 3, 4, 5, 6):
            out.append(end - 1)
    return out


@pytest.mark.parametrize("name", ["frames_by_pass", "sqlite_autoindex_frames_1",
                                  "encodings_by_model", "sqlite_autoindex_encodings_1"])
def test_a_damaged_index_btree_that_quick_check_misses_is_reported(site, tmp_path, name):
    """A flipped bit in an index entry's rowid: quick_check passes, integrity_check fails;
    info and verify report it, load_encodings reports it or is unaffected."""
    raw = site["index"].read_bytes()
    offsets = [o for page in site["pages"][name]
               for o in index_rowid_bytes(raw, page, site["page_size"])]
    assert len(offsets) > 20
    offset = offsets[len(offsets) // 2]
    damaged = bytearray(raw)
    damaged[offset] ^= 1
    path = tmp_path / "site.sqlite"
    path.write_bytes(bytes(damaged))
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA quick_check").fetchall() == [("ok",)]
    assert conn.execute("PRAGMA integrity_check").fetchall() != [("ok",)]
    conn.close()
    got = check_damaged_copy(site, raw, offset, 0)
    assert got["verify"][0] == 1 and "integrity_check" in got["verify"][2]
    assert got["info"][0] == 1 and "edge: error: index INDEX" in got["info"][2]
    assert got["info"][2].rstrip().endswith("problem(s)")


def copy_index(site, tmp_path) -> Path:
    path = tmp_path / "site.sqlite"
    shutil.copy(site["index"], path)
    return path


def blob_offset(path: Path, sql: str) -> int:
    conn = sqlite3.connect(path)
    blob = conn.execute(sql).fetchone()[0]
    conn.close()
    data = path.read_bytes()
    at = data.find(blob)
    assert at > 0 and data.find(blob, at + 1) < 0
    return at + len(blob) // 2


@pytest.mark.parametrize("what,sql", [
    ("sparse counts", "SELECT counts FROM encodings WHERE kind = 'sparse' AND nnz > 20 "
                      "ORDER BY frame_id LIMIT 1 OFFSET 50"),
    ("dense vector", "SELECT substr(vector, 8000, 64) FROM encodings WHERE kind = 'dense' "
                     "ORDER BY frame_id LIMIT 1 OFFSET 30"),
])
def test_a_flipped_bit_in_an_encoding_is_refused_on_load(site, tmp_path, what, sql):
    path = copy_index(site, tmp_path)
    raw = path.read_bytes()
    got = check_damaged_copy(site, raw, blob_offset(path, sql), 3)
    errors = [r for r in got["load"] if r[0] == "error"]
    assert len(errors) == 1 and "do not match their checksum" in errors[0][1]
    assert "edge index verify" in errors[0][1]
    assert got["verify"][0] == 1 and "do not match their checksum" in got["verify"][2]


def test_a_flipped_bit_in_a_ground_truth_position_is_refused_on_load(site, tmp_path):
    path = copy_index(site, tmp_path)
    conn = sqlite3.connect(path)
    pos = conn.execute("SELECT position_m FROM frames WHERE pass_id = 'C1_P02' AND idx = 17"
                       ).fetchone()[0]
    conn.close()
    raw = path.read_bytes()
    needle = struct.pack(">d", pos)
    frames_pages = site["pages"]["frames"]
    hits = [i for i in range(len(raw)) if raw.startswith(needle, i)
            and (i // site["page_size"] + 1) in frames_pages]
    assert len(hits) == 1
    got = check_damaged_copy(site, raw, hits[0] + 7, 0)
    assert [r[0] for r in got["load"]] == ["error", "error"]
    assert all("C1_P02" in r[1] for r in got["load"])


def test_a_flipped_key_in_a_catalog_row_behind_its_index_is_reported(site, tmp_path):
    # 'C1_P03' -> 'C1_P02' in the indexed_passes table row itself: the key columns that a
    # covering index would answer from are read from the table by the catalog's checksum
    raw = copy_index(site, tmp_path).read_bytes()
    pages = site["pages"]["indexed_passes"]
    hits = [i for i in range(len(raw)) if raw.startswith(b"C1_P03", i)
            and (i // site["page_size"] + 1) in pages]
    assert hits
    got = check_damaged_copy(site, raw, hits[0] + 5, 0)
    assert got["info"][0] == 1 and "checksum" in got["info"][2]


def edited(site, tmp_path, *statements) -> Path:
    path = copy_index(site, tmp_path)
    conn = sqlite3.connect(path)
    for sql in statements:
        conn.execute(sql)
    conn.commit()
    conn.close()
    return path


def test_hand_edits_of_the_catalog_are_reported(site, tmp_path):
    from edge.index import open_index

    path = edited(site, tmp_path, "UPDATE models SET scoring = 'euclidean'")
    with open_index(path) as ix, pytest.raises(IndexStoreError, match="catalog|checksum"):
        ix.load_encodings(site["shas"][0])
    rc, out, err = run(["index", "info", "--index", str(path)])
    assert rc == 1 and "meta.catalog_sha256" in err and out == ""
    # a damaged catalog is not certified anew by the next write
    rc, _, err = run(["index", "add", str(site["passes"][3]), "--index", str(path),
                      "--model", str(site["models"]["vlad"])])
    assert rc == 1 and "damaged" in err


def test_spoken_names_may_be_edited_by_hand(site, tmp_path):
    path = edited(site, tmp_path, "UPDATE routes SET spoken_name = 'the long hall'")
    rc, out, _ = run(["index", "info", "--index", str(path)])
    assert rc == 0 and "route C1 ('the long hall'" in out
    assert run(["index", "verify", "--index", str(path)])[0] == 0


def test_info_and_verify_name_counts_that_do_not_match(site, tmp_path):
    path = edited(site, tmp_path,
                  "DELETE FROM encodings WHERE frame_id = (SELECT id FROM frames "
                  "WHERE pass_id = 'C1_P03' AND idx = 4)",
                  "DELETE FROM frames WHERE pass_id = 'C1_P04' AND idx = 9")
    rc, out, err = run(["index", "info", "--index", str(path)])
    assert rc == 1 and out == ""
    assert "pass C1_P04 has 39 frames rows, its passes row says 40" in err
    assert "pass C1_P03 has 39 encodings by model" in err and "40 were written" in err
    assert err.rstrip().endswith("problem(s)")
    rc, _, err = run(["index", "verify", "--index", str(path)])
    assert rc == 1 and "C1_P04" in err and "C1_P03" in err
    assert "encoding row" in err                      # the orphan encoding of C1_P04's frame 9
    assert re.search(r"edge: error: index \S+ has \d+ problem\(s\)\n$", err)


def test_verify_reports_orphans_and_blobs_that_do_not_fit_the_model(site, tmp_path):
    sha_ha = site["shas"][0]
    path = edited(site, tmp_path,
                  f"INSERT INTO encodings VALUES (999999, '{sha_ha}', 'sparse', 0, x'', x'', NULL)",
                  "UPDATE encodings SET words = x'00000000' WHERE rowid = 5")
    rc, _, err = run(["index", "verify", "--index", str(path)])
    assert rc == 1
    assert "1 encoding rows belong to no frame" in err
    assert "do not fit the model" in err


def test_verify_checks_fingerprints_against_the_pass_directories(site, tmp_path):
    from toy_passes import strip, write_pass

    root = tmp_path / "site"
    shutil.copytree(site["passes"][0].parent, root / "passes")
    index = tmp_path / "site.sqlite"
    assert main(["index", "add", str(root / "passes"), "--index", str(index),
                 "--model", str(site["models"]["ha"])]) == 0
    assert run(["index", "verify", "--index", str(index)])[0] == 0
    moved = tmp_path / "moved"
    shutil.move(root / "passes", moved)
    write_pass(root / "passes", strip(13.0, 11), 2)      # C1_P02 recorded again in its place
    rc, out, err = run(["index", "verify", "--index", str(index)])
    assert rc == 1 and "C1_P02" in err and "fingerprint" in err and "--replace" in err
    assert "not checked" in out and "C1_P01" in out
    rc, out, err = run(["index", "verify", "--index", str(index), "--passes", str(moved)])
    assert rc == 0, err
    assert "4 pass fingerprint(s) checked" in out


def test_verify_on_files_that_are_not_indexes(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database" * 1000)
    rc, _, err = run(["index", "verify", "--index", str(junk)])
    assert rc == 1 and "not a readable SQLite database" in err and "1 problem(s)" in err
    rc, _, err = run(["index", "verify", "--index", str(tmp_path / "none.sqlite")])
    assert rc == 1 and "does not exist" in err


def test_verify_help():
    from edge.cli import build_parser

    with pytest.raises(SystemExit), contextlib.redirect_stdout(io.StringIO()) as out:
        build_parser().parse_args(["index", "verify", "--help"])
    text = " ".join(out.getvalue().split())
    assert "integrity_check" in text and "--passes" in text and "checksum" in text
    assert "Exit status 0 when the file is sound" in text


def test_load_checks_the_rows_it_loads_only(site, tmp_path):
    """Damage in a pass left out of the load does not refuse the others."""
    from edge.index import open_index

    path = copy_index(site, tmp_path)
    raw = path.read_bytes()
    offset = blob_offset(path, "SELECT e.counts FROM encodings e JOIN frames f ON f.id = "
                               "e.frame_id WHERE f.pass_id = 'C1_P01' AND e.kind = 'sparse' "
                               "AND e.nnz > 20 LIMIT 1")
    damaged = bytearray(raw)
    damaged[offset] ^= 4
    path.write_bytes(bytes(damaged))
    with open_index(path) as ix:
        with pytest.raises(IndexStoreError, match="C1_P01"):
            ix.load_encodings(site["shas"][0])
        db = ix.load_encodings(site["shas"][0], exclude_passes=["C1_P01"])
    assert site["base"]["load"][0][2] == summary(db)
    np.testing.assert_array_equal(np.unique(db.pass_ids), ["C1_P02", "C1_P03", "C1_P04"])


def test_index_add_refuses_a_damaged_file_before_writing(site, tmp_path):
    """A damaged index b-tree that quick_check misses (what a truncation or a flipped bit can
    leave): edge index add refuses the file and does not write through it."""
    raw = site["index"].read_bytes()
    offsets = [o for page in site["pages"]["encodings_by_model"]
               for o in index_rowid_bytes(raw, page, site["page_size"])]
    damaged = bytearray(raw)
    damaged[offsets[len(offsets) // 3]] ^= 1
    path = tmp_path / "site.sqlite"
    path.write_bytes(bytes(damaged))
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA quick_check").fetchall() == [("ok",)]
    conn.close()
    rc, out, err = run(["index", "add", str(site["passes"][3]), "--index", str(path),
                        "--model", str(site["models"]["vlad"])])
    assert rc == 1 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"edge: error: index {path} is damaged")
    assert path.read_bytes() == bytes(damaged)


def test_info_and_verify_print_problems_then_one_error_line(site, tmp_path):
    path = edited(site, tmp_path,
                  "DELETE FROM frames WHERE pass_id = 'C1_P04' AND idx = 9",
                  "DELETE FROM frames WHERE pass_id = 'C1_P04' AND idx = 10")
    for command in ("info", "verify"):
        rc, _, err = run(["index", command, "--index", str(path)])
        lines = err.strip().splitlines()
        assert rc == 1 and len(lines) >= 2, err
        assert all(ln.startswith(f"edge: problem: index {path}: ") for ln in lines[:-1]), err
        assert re.fullmatch(rf"edge: error: index {re.escape(str(path))} has "
                            rf"{len(lines) - 1} problem\(s\)", lines[-1]), err


def test_storage_failures_are_named_not_taken_for_damage(tmp_path):
    from edge.index.store import SQLITE_CANTOPEN, SQLITE_FULL, SQLITE_READONLY, storage_error

    def err(code, text):
        exc = sqlite3.OperationalError(text)
        exc.sqlite_errorcode = code
        return exc

    path = tmp_path / "site.sqlite"
    full = str(storage_error(path, err(SQLITE_FULL, "database or disk is full")))
    assert str(path) in full and "the disk is full" in full and "rebuild" not in full
    gone = tmp_path / "no" / "site.sqlite"
    cant = str(storage_error(gone, err(SQLITE_CANTOPEN, "unable to open database file")))
    assert str(gone) in cant and "does not exist" in cant and "rebuild" not in cant
    ro = str(storage_error(path, err(SQLITE_READONLY | (3 << 8), "attempt to write a readonly "
                                                                   "database")))
    assert str(path) in ro and "cannot be written" in ro
    assert storage_error(path, err(11, "database disk image is malformed")) is None
