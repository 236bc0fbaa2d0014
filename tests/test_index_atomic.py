"""Crash atomicity of `edge index add`: SIGKILL at any moment, run again, get a clean index.

Real passes, real ONNX encoders, real SQLite files, `edge index add` in a
subprocess killed with SIGKILL; the index after the rerun is compared row by
row (:func:`test_index_atomic_site.dump`) with the one a clean run builds.
Also: indexes left by older edge versions (schema version 1, unfinished
passes), the same pass_id with other content (refused, or ``--replace``),
and the migration from schema version 1.
"""

from __future__ import annotations

import json
import shutil
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from test_index_atomic_site import REPO, dump, edge_command, make_site, run_edge

from edge.cli import main


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    s = make_site(tmp_path_factory.mktemp("atomic"))
    s["clean"] = s["root"] / "clean.sqlite"
    assert main(["index", "add", *map(str, s["passes"]), "--index", str(s["clean"]),
                 "--model", str(s["models"]["ha"])]) == 0
    s["clean_dump"] = dump(s["clean"])
    # one clean run as a subprocess: the moments to kill at are drawn over its duration
    t0 = time.monotonic()
    sub = s["root"] / "sub.sqlite"
    done = run_edge("index", "add", *s["passes"], "--index", sub, "--model", s["models"]["ha"])
    s["duration"] = time.monotonic() - t0
    assert done.returncode == 0, done.stderr
    assert dump(sub) == s["clean_dump"]
    return s


def add_argv(s, index, passes=None, model="ha"):
    return ["index", "add", *map(str, passes or s["passes"]), "--index", str(index),
            "--model", str(s["models"][model])]


def assert_every_pass_complete_or_absent(s, index):
    """After a kill: the file is absent or empty, or every pass in it is complete."""
    from edge.index import open_index
    from edge.index.store import verify_index

    if not index.exists() or sqlite3.connect(index).execute(
            "PRAGMA user_version").fetchone()[0] == 0:
        return
    problems, _ = verify_index(index)
    assert problems == []
    with open_index(index) as ix:
        assert ix.unfinished_passes() == []
        present = [p["pass_id"] for p in ix.passes()]
    # passes are written in order: what is there is a prefix of the list
    assert present == [f"C1_P{k:02d}" for k in range(1, len(present) + 1)]


def kill_and_resume(s, index, moment: float):
    proc = subprocess.Popen(edge_command(*add_argv(s, index)), cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(moment)  # the moment of the kill
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert_every_pass_complete_or_absent(s, index)
    done = run_edge(*add_argv(s, index))
    assert done.returncode == 0, done.stderr
    assert dump(index) == s["clean_dump"]


def kill_moments(duration: float, n: int, seed: int) -> list[float]:
    """``n`` moments over ``duration``, one drawn at random in each of ``n`` equal slices."""
    rng = np.random.default_rng(seed)
    return [duration * (i + rng.uniform()) / n for i in range(n)]


def test_sigkill_at_random_moments_then_rerun_gives_the_clean_index(site, tmp_path):
    for i, moment in enumerate(kill_moments(site["duration"], 4, seed=1)):
        kill_and_resume(site, tmp_path / f"kill{i}.sqlite", moment)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_sigkill_at_fifty_random_moments(site, tmp_path):
    for i, moment in enumerate(kill_moments(site["duration"], 50, seed=2)):
        kill_and_resume(site, tmp_path / f"kill{i}.sqlite", moment)


# A child that stops inside a chosen write transaction, after its rows are
# written and before COMMIT, and waits there to be killed.
CHILD = r"""
import sys
from edge.index import schema, store

mode, nth = sys.argv[1], int(sys.argv[2])
calls = [0]

def hook(original):
    def hooked(*args, **kwargs):
        out = original(*args, **kwargs)
        calls[0] += 1
        if calls[0] == nth:
            print("inside the transaction", flush=True)
            sys.stdin.read()
        return out
    return hooked

if mode == "encodings":
    store.Index._write_encodings = hook(store.Index._write_encodings)
elif mode == "delete":
    store.Index._delete_pass = hook(store.Index._delete_pass)
else:
    schema.MIGRATIONS[1] = hook(schema.MIGRATIONS[1])
from edge.cli import main
sys.exit(main(sys.argv[3:]))
"""


def kill_inside(mode: str, nth: int, argv: list[str]):
    proc = subprocess.Popen([sys.executable, "-c", CHILD, mode,
                             str(nth), *argv], cwd=REPO, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert line == "inside the transaction\n", proc.stderr.read()


@pytest.mark.parametrize("nth", [1, 3])
def test_kill_inside_the_transaction_of_a_pass_loses_only_that_pass(site, tmp_path, nth):
    index = tmp_path / "site.sqlite"
    kill_inside("encodings", nth, add_argv(site, index))
    assert (tmp_path / "site.sqlite-journal").exists()      # a hot journal: rolled back on open
    assert_every_pass_complete_or_absent(site, index)
    from edge.index import open_index

    with open_index(index) as ix:
        assert [p["pass_id"] for p in ix.passes()] == [f"C1_P{k:02d}" for k in range(1, nth)]
    assert run_edge(*add_argv(site, index)).returncode == 0
    assert dump(index) == site["clean_dump"]


# -- indexes left by older versions ------------------------------------------
def make_v1_index(s, path, complete, unfinished=None, partial=20):
    """An index as edge with schema version 1 wrote it: ``complete`` passes fully
    encoded by the ha model; ``unfinished`` with its passes row, frames and the
    encodings of its first ``partial`` frames, but no indexed_passes row (what a
    kill between its commits left)."""
    from edge.graphs.artifact import read_manifest
    from edge.graphs.runtime import load_encoder
    from edge.graphs.stream import encode_pass
    from edge.index import codec, schema
    from edge.index.build import read_pass_for_index

    model = s["models"]["ha"]
    encoder = load_encoder(model)
    manifest = read_manifest(model)
    sha = manifest["sha256"]
    vocab = encoder.meta.get("vocabulary") or {}
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA page_size = 16384")
    conn.execute("VACUUM")
    schema.migrate(conn, str(path), target=1)
    conn.execute(
        "INSERT INTO models VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (sha, encoder.method, encoder.encoding, encoder.scoring, encoder.dim, encoder.window,
         int(encoder.meta.get("words") or 0) or None, vocab.get("route"),
         json.dumps(list(vocab.get("trained_on") or [])), vocab.get("words_sha256"),
         json.dumps({"file": str(model), **manifest}, sort_keys=True)))
    for pass_path in [*complete, *([unfinished] if unfinished else [])]:
        reader, pos = read_pass_for_index(pass_path)
        with reader:
            meta = dict(reader.meta)
            pid, route = meta["pass_id"], meta["route"]
            t, tw = reader.times(), reader.wall_times()
            old = conn.execute("SELECT length_m FROM routes WHERE route = ?", (route,)).fetchone()
            conn.execute("INSERT OR REPLACE INTO routes VALUES (?, ?, ?, ?)",
                         (route, meta.get("site"), "corridor 1",
                          max(float(pos.max()), old[0] if old else 0.0)))
            conn.execute(
                "INSERT INTO passes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (pid, route, str(pass_path.resolve()), meta.get("device_profile"), len(t),
                 float(pos[-1]), float(t[0]), float(t[-1]), float(tw[0]), float(tw[-1]),
                 json.dumps(meta, sort_keys=True, default=str)))
            conn.executemany(
                "INSERT INTO frames(pass_id, idx, t_mono, t_wall, position_m, device_profile) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                [(pid, i, float(t[i]), float(tw[i]), float(pos[i]), meta.get("device_profile"))
                 for i in range(len(t))])
            conn.commit()
            enc = encode_pass(encoder, reader, show_progress=False)
        ids = [r[0] for r in conn.execute("SELECT id FROM frames WHERE pass_id = ? ORDER BY idx",
                                          (pid,))]
        n = partial if pass_path == unfinished else len(ids)
        rows = []
        for fid, v in list(zip(ids, enc, strict=True))[:n]:
            w, c, nnz = codec.pack_sparse(v)
            rows.append((fid, sha, "sparse", nnz, w, c, None))
        conn.executemany("INSERT INTO encodings VALUES (?, ?, ?, ?, ?, ?, ?)", rows)
        conn.commit()
        if pass_path != unfinished:
            conn.execute("INSERT INTO indexed_passes VALUES (?, ?, ?, ?, ?)",
                         (pid, sha, len(ids), 1.0, time.time()))
            conn.commit()
    conn.close()
    return sha


def test_an_unfinished_pass_of_an_older_version_is_redone(site, tmp_path):
    p = site["passes"]
    index = tmp_path / "old.sqlite"
    make_v1_index(site, index, complete=p[:2], unfinished=p[2])
    done = run_edge(*add_argv(site, index))
    assert done.returncode == 0, done.stderr
    assert "C1_P03  route C1  40 frames  indexed" in done.stdout
    assert dump(index) == site["clean_dump"]


def test_an_unfinished_pass_of_this_version_is_reported_and_redone(site, tmp_path):
    """add_pass without add_encodings leaves an unfinished pass, as older runs did."""
    from edge.index import open_index
    from edge.index.build import read_pass_for_index

    index = tmp_path / "site.sqlite"
    assert main(add_argv(site, index, site["passes"][:2])) == 0
    reader, pos = read_pass_for_index(site["passes"][2])
    with reader, open_index(index) as ix:
        ix.add_pass(dict(reader.meta), reader.times(), reader.wall_times(), pos)
        fid = ix.conn.execute("SELECT min(id) FROM frames WHERE pass_id = 'C1_P03'").fetchone()[0]
        sha = ix.models()[0]["sha256"]
        ix.conn.execute("INSERT INTO encodings VALUES (?, ?, 'sparse', 0, x'', x'', NULL)",
                        (fid, sha))
    info = run_edge("index", "info", "--index", index)
    assert info.returncode == 0 and "pass C1_P03 is unfinished" in info.stdout
    verify = run_edge("index", "verify", "--index", index)
    assert verify.returncode == 1 and "C1_P03 is unfinished" in verify.stderr
    assert run_edge(*add_argv(site, index)).returncode == 0
    assert dump(index) == site["clean_dump"]


def test_migration_from_version_1(site, tmp_path):
    from edge.index import open_index, schema

    index = tmp_path / "v1.sqlite"
    sha = make_v1_index(site, index, complete=site["passes"])
    before = sqlite3.connect(index).execute("SELECT count(*) FROM encodings").fetchone()[0]
    with open_index(index) as ix:
        assert schema.user_version(ix.conn) == 2 and ix.meta()["schema_version"] == "2"
        assert all(p["fingerprint"] is None for p in ix.passes())
        db = ix.load_encodings(sha)
    assert len(db) == before == 160
    with open_index(site["clean"]) as ix:
        clean = ix.load_encodings(sha)
    np.testing.assert_array_equal(db.to_dense(), clean.to_dense())
    np.testing.assert_array_equal(db.positions, clean.positions)
    # checksums computed from the stored rows equal the ones written at indexing time
    got, want = dump(index), site["clean_dump"]
    assert got["markers"] == want["markers"]
    assert [r[:-1] for r in got["passes"]] == [r[:-1] for r in want["passes"]]
    # verify recomputes the fingerprints from the pass directories and fills them in
    verify = run_edge("index", "verify", "--index", index)
    assert verify.returncode == 0, verify.stderr
    assert "fingerprints of 4 pass(es) migrated from schema version 1 filled in" in verify.stdout
    assert dump(index) == want


def test_migrated_passes_added_again_get_their_fingerprints(site, tmp_path):
    index = tmp_path / "v1.sqlite"
    make_v1_index(site, index, complete=site["passes"])
    done = run_edge(*add_argv(site, index))
    assert done.returncode == 0 and "0 pass(es) indexed, 4 skipped" in done.stdout
    assert dump(index) == site["clean_dump"]


def test_migrating_a_damaged_v1_file_is_refused_and_leaves_it_as_it_was(site, tmp_path):
    index = tmp_path / "v1.sqlite"
    make_v1_index(site, index, complete=site["passes"][:2])
    conn = sqlite3.connect(index)
    conn.execute("DELETE FROM encodings WHERE rowid = (SELECT max(rowid) FROM encodings)")
    conn.commit()
    conn.close()
    raw = index.read_bytes()
    info = run_edge("index", "info", "--index", index)
    assert info.returncode == 1
    assert "cannot migrate" in info.stderr and "C1_P02" in info.stderr and "40 frames" in info.stderr
    assert index.read_bytes() == raw


def test_a_kill_inside_the_migration_leaves_a_version_1_file(site, tmp_path):
    index = tmp_path / "v1.sqlite"
    make_v1_index(site, index, complete=site["passes"][:2])
    kill_inside("migration", 1, ["index", "info", "--index", str(index)])
    assert sqlite3.connect(index).execute("PRAGMA user_version").fetchone()[0] == 1
    assert run_edge(*add_argv(site, index)).returncode == 0
    assert dump(index) == site["clean_dump"]


def test_a_kill_while_redoing_an_unfinished_pass_keeps_it_unfinished(site, tmp_path):
    p = site["passes"]
    index = tmp_path / "old.sqlite"
    make_v1_index(site, index, complete=p[:2], unfinished=p[2])
    assert run_edge("index", "info", "--index", index).returncode == 0     # migrate first
    kill_inside("delete", 1, add_argv(site, index))
    from edge.index import open_index

    with open_index(index) as ix:
        assert ix.unfinished_passes() == ["C1_P03"]
    assert run_edge(*add_argv(site, index)).returncode == 0
    assert dump(index) == site["clean_dump"]


# -- the same pass_id, other content -----------------------------------------
def test_a_different_pass_with_a_known_pass_id_is_refused(site, tmp_path):
    index = tmp_path / "site.sqlite"
    p = site["passes"]
    assert main(add_argv(site, index, p[:3])) == 0
    before = dump(index)
    done = run_edge(*add_argv(site, index, [site["other_p02"]]))
    assert done.returncode == 1
    err = done.stderr
    assert err.startswith("edge: error: ") and "Traceback" not in err
    assert str(p[1].resolve()) in err and str(site["other_p02"].resolve()) in err
    assert "C1_P02" in err and "rename" in err and "--replace" in err
    assert dump(index) == before
    # a shorter recording under a known pass_id is refused the same way
    from toy_passes import strip, write_pass

    short = write_pass(tmp_path / "short", strip(10.0, 9), 3, length_m=10.0)
    done = run_edge(*add_argv(site, index, [short]))
    assert done.returncode == 1 and "C1_P03" in done.stderr and "--replace" in done.stderr
    assert dump(index) == before


def test_the_same_pass_elsewhere_is_already_indexed(site, tmp_path):
    index = tmp_path / "site.sqlite"
    assert main(add_argv(site, index, site["passes"][:1])) == 0
    copy = tmp_path / "copy" / site["passes"][0].name
    shutil.copytree(site["passes"][0], copy)
    done = run_edge(*add_argv(site, index, [copy]))
    assert done.returncode == 0 and "already indexed" in done.stdout


def test_replace_gives_the_index_a_clean_run_with_the_new_pass_gives(site, tmp_path):
    p, other = site["passes"], site["other_p02"]
    index = tmp_path / "site.sqlite"
    for model in ("ha", "vlad"):
        assert main(add_argv(site, index, p[:3], model)) == 0
    done = run_edge(*add_argv(site, index, [other]), "--replace")
    assert done.returncode == 0, done.stderr
    assert "C1_P02  route C1  40 frames  replaced" in done.stdout
    assert "1 pass(es) indexed (1 replaced), 0 skipped" in done.stdout
    from edge.index import open_index

    with open_index(index) as ix:           # every model's encodings of the old pass are gone
        vlad = ix.models()[[m["encoding"] for m in ix.models()].index("vlad")]["sha256"]
        assert ix.indexed_passes(vlad) == ["C1_P01", "C1_P03"]
        assert set(ix.load_encodings(vlad).pass_ids) == {"C1_P01", "C1_P03"}
    assert main(add_argv(site, index, [other], "vlad")) == 0
    clean = tmp_path / "clean.sqlite"
    for model in ("ha", "vlad"):
        assert main(add_argv(site, clean, [p[0], other, p[2]], model)) == 0
    assert dump(index) == dump(clean)
    # the same pass again, even with --replace: skipped
    again = run_edge(*add_argv(site, index, [other]), "--replace")
    assert again.returncode == 0 and "already indexed" in again.stdout


def test_the_api_refuses_and_replaces_by_fingerprint(site, tmp_path):
    from edge.errors import IndexStoreError
    from edge.index import open_index
    from edge.index.build import read_pass_for_index
    from edge.passes import pass_fingerprint

    index = tmp_path / "site.sqlite"
    assert main(add_argv(site, index, site["passes"][:2])) == 0
    reader, pos = read_pass_for_index(site["other_p02"])
    with reader, open_index(index) as ix:
        sha = ix.models()[0]["sha256"]
        args = (dict(reader.meta), reader.times(), reader.wall_times(), pos, sha,
                np.ones((len(reader), 64), np.float32))
        fp = pass_fingerprint(reader)
        with pytest.raises(IndexStoreError, match="C1_P02.*different content.*--replace"):
            ix.index_pass(*args, path="elsewhere", fingerprint=fp)
        assert ix.index_pass(*args, path="elsewhere", fingerprint=fp, replace=True) == "replaced"
        assert ix.index_pass(*args, path="elsewhere", fingerprint=fp) == "skipped"
        assert ix.pass_row("C1_P02")["fingerprint"] == fp


def test_add_help_describes_atomicity_and_replace():
    done = run_edge("index", "add", "--help")
    assert done.returncode == 0
    text = " ".join(done.stdout.split())
    assert "one SQLite transaction" in text and "--replace" in text and "fingerprint" in text


# -- a new file, an empty file -----------------------------------------------
def test_an_existing_empty_file_is_refused_and_a_missing_one_created(site, tmp_path):
    """A 0-byte index (cut short, or replaced) must not silently become a new index that
    holds only the passes added now; a path that does not exist is created, whole."""
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    done = run_edge(*add_argv(site, empty, site["passes"][:1]))
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("edge: error: index file ") and str(empty) in last
    assert "empty (0 bytes)" in last and "remove it" in last and "restore a backup" in last
    assert empty.read_bytes() == b""
    for command in ("info", "verify"):
        done = run_edge("index", command, "--index", empty)
        assert done.returncode == 1 and "empty (0 bytes)" in done.stderr, done.stderr
    new = tmp_path / "sub" / "new.sqlite"
    assert main(add_argv(site, new)) == 0
    assert dump(new) == site["clean_dump"]
    assert sorted(p.name for p in new.parent.iterdir()) == ["new.sqlite"]   # no temporaries


def test_a_new_index_appears_whole_or_not_at_all(site, tmp_path, monkeypatch):
    """The tables and meta of a new file are made in a temporary and linked into place:
    a failure on the way leaves no file (and no temporary) at the path."""
    from edge.errors import IndexStoreError
    from edge.index import open_index, schema

    def broken(conn):
        conn.execute("ROLLBACK")   # as SQLite does itself on SQLITE_FULL: nothing to roll back
        raise sqlite3.OperationalError("database or disk is full")

    monkeypatch.setitem(schema.MIGRATIONS, 1, broken)
    index = tmp_path / "new.sqlite"
    with pytest.raises(IndexStoreError, match="the disk is full"):
        open_index(index, create=True)
    assert list(tmp_path.iterdir()) == []
