"""The index's SQLite schema, its version and its migrations.

One file per site.  The schema version is kept in ``PRAGMA user_version``
(and mirrored in the ``meta`` table for people reading the file with other
tools); :func:`migrate` walks a file from its version to
:data:`SCHEMA_VERSION` one step at a time, each step in a transaction.
The tables are described for users in ``docs/INDEX.md``.

Version 2 adds what makes the file self-verifying:

- ``passes.fingerprint``: the pass's content fingerprint
  (:func:`edge.passes.pass_fingerprint`), ``NULL`` for passes migrated from
  version 1 until they are added again or verified against their directory;
- ``indexed_passes.checksum``: SHA-256 of the pass's frames and encodings by
  that model, in frame order, computed from the rows (the version-1 step
  computes it from the rows it finds) (:class:`edge.index.codec.PassChecksum`);
  ``indexed_passes.n_frames`` is the number of encoding rows written;
- ``meta.catalog_sha256``: SHA-256 of the small tables (:func:`catalog_digest`).

Blobs (all little-endian):

- sparse encodings (HA histograms): ``words`` = ascending word ids as
  ``uint32``, ``counts`` = their values as ``float32`` (raw counts for HA);
- dense encodings (VLAD, LW_COLOR, ...): ``vector`` = ``float32`` values.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import time
from collections.abc import Callable

from edge.errors import IndexStoreError

#: The schema this version of edge writes and reads.
SCHEMA_VERSION = 2

#: ``meta.format`` value that marks a file as an edge index.
FORMAT = "edge-index"

SCHEMA_V1 = """
CREATE TABLE meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE routes (
    route TEXT PRIMARY KEY,          -- e.g. "C3"
    site TEXT,                       -- site name from the passes' metadata
    spoken_name TEXT,                -- what announcements say, e.g. "corridor 3"
    length_m REAL                    -- longest ground-truth position seen, metres
);
CREATE TABLE passes (
    pass_id TEXT PRIMARY KEY,        -- e.g. "C3_P01"
    route TEXT NOT NULL REFERENCES routes(route),
    path TEXT,                       -- where the pass directory was when indexed
    device_profile TEXT,             -- "handheld", "headworn", ...
    n_frames INTEGER NOT NULL,
    length_m REAL,                   -- last ground-truth position, metres
    t_mono_start REAL, t_mono_end REAL,
    t_wall_start REAL, t_wall_end REAL,
    meta_json TEXT NOT NULL          -- the pass's whole meta.json
);
CREATE TABLE frames (
    id INTEGER PRIMARY KEY,
    pass_id TEXT NOT NULL REFERENCES passes(pass_id),
    idx INTEGER NOT NULL,            -- frame number within its pass, from 0
    t_mono REAL NOT NULL,            -- CLOCK_MONOTONIC seconds on the recording device
    t_wall REAL,                     -- epoch seconds (NTP-disciplined)
    position_m REAL NOT NULL,        -- ground truth, metres along the route
    device_profile TEXT,
    UNIQUE (pass_id, idx)
);
CREATE TABLE models (
    sha256 TEXT PRIMARY KEY,         -- of the .onnx graph file
    method TEXT NOT NULL,            -- descriptor: sf_gabor, dsift, ...
    encoding TEXT NOT NULL,          -- ha, vlad, none
    scoring TEXT NOT NULL,           -- chi2, hellinger, euclidean
    dim INTEGER NOT NULL,            -- encoding length E
    window INTEGER NOT NULL,         -- frames per encoding
    vocab_k INTEGER,                 -- vocabulary size (NULL without a vocabulary)
    vocab_route TEXT,                -- route the vocabulary was trained for
    vocab_trained_on TEXT,           -- JSON list of pass ids the vocabulary saw
    vocab_sha256 TEXT,
    meta_json TEXT NOT NULL          -- the model manifest as written by save_model
);
CREATE TABLE encodings (
    frame_id INTEGER NOT NULL REFERENCES frames(id),
    model_sha256 TEXT NOT NULL REFERENCES models(sha256),
    kind TEXT NOT NULL CHECK (kind IN ('sparse', 'dense')),
    nnz INTEGER NOT NULL,            -- non-zero entries (sparse) or length (dense)
    words BLOB,                      -- sparse: uint32 word ids, ascending
    counts BLOB,                     -- sparse: float32 values of those words
    vector BLOB,                     -- dense: float32 values
    PRIMARY KEY (frame_id, model_sha256)
);
CREATE TABLE indexed_passes (
    pass_id TEXT NOT NULL REFERENCES passes(pass_id),
    model_sha256 TEXT NOT NULL REFERENCES models(sha256),
    n_frames INTEGER NOT NULL,
    seconds REAL,                    -- time the encoding took
    t_wall_done REAL NOT NULL,       -- when it completed (epoch seconds)
    PRIMARY KEY (pass_id, model_sha256)
);
CREATE INDEX frames_by_pass ON frames(pass_id, idx);
CREATE INDEX encodings_by_model ON encodings(model_sha256);
"""

#: ``MIGRATIONS[v]`` upgrades a file from version ``v`` to ``v + 1``.
#: Version 0 is an empty file; its step creates the version-1 schema.
Migration = Callable[[sqlite3.Connection], None]


def _create_v1(conn: sqlite3.Connection) -> None:
    # Statement by statement: ``executescript`` would commit the open transaction.
    for statement in SCHEMA_V1.split(";"):
        if statement.strip():
            conn.execute(statement)
    # The file's identity lands in the same transaction as its tables: a file
    # is either empty (and created again) or a complete edge index.
    from edge import __version__

    conn.executemany(
        "INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)",
        [("format", FORMAT), ("created_by", f"edge {__version__}"),
         ("created_wall", str(time.time()))],
    )


#: Tables covered by ``meta.catalog_sha256``, with the columns left out.
#: ``routes.spoken_name`` is what announcements say and yours to edit by hand.
CATALOG_TABLES: dict[str, tuple[str, ...]] = {
    "meta": (), "routes": ("spoken_name",), "models": (), "passes": (), "indexed_passes": (),
}
CATALOG_KEY = "catalog_sha256"


def catalog_digest(conn: sqlite3.Connection) -> str:
    """SHA-256 (hex) of every row of the small tables (:data:`CATALOG_TABLES`).

    Rows are taken in primary-key order, columns by name; the digest itself
    (``meta.catalog_sha256``) and the excluded columns are left out.  Values
    are hashed as JSON (floats by their exact ``repr``).
    """
    digest = hashlib.sha256(b"edge-index-catalog-v1")
    for table, excluded in CATALOG_TABLES.items():
        info = conn.execute(f"PRAGMA table_info({table})").fetchall()
        cols = sorted(r[1] for r in info if r[1] not in excluded)
        pk = [r[1] for r in sorted(info, key=lambda r: r[5]) if r[5]] or cols
        where = f" WHERE key != '{CATALOG_KEY}'" if table == "meta" else ""
        # NOT INDEXED: the values come from the table itself, never from an index b-tree
        # that covers the key columns (a damaged table row would hide behind its index)
        rows = conn.execute(
            f"SELECT {', '.join(cols)} FROM {table} NOT INDEXED{where} "
            f"ORDER BY {', '.join(pk)}").fetchall()
        digest.update(json.dumps([table, cols, rows], default=_json_bytes,
                                 separators=(",", ":")).encode("utf-8", "surrogatepass"))
    return digest.hexdigest()


def _json_bytes(value):
    if isinstance(value, bytes):
        return {"blob": value.hex()}
    raise TypeError(type(value).__name__)


def stored_catalog_digest(conn: sqlite3.Connection) -> str | None:
    row = conn.execute("SELECT value FROM meta WHERE key = ?", (CATALOG_KEY,)).fetchone()
    return None if row is None else row[0]


def store_catalog_digest(conn: sqlite3.Connection) -> None:
    """Record :func:`catalog_digest` in ``meta`` (inside the caller's transaction)."""
    conn.execute("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)",
                 (CATALOG_KEY, catalog_digest(conn)))


def _v1_to_v2(conn: sqlite3.Connection) -> None:
    """Add fingerprints and checksums; checksums are computed from the stored rows."""
    from edge.index import codec

    conn.execute("ALTER TABLE passes ADD COLUMN fingerprint TEXT")
    conn.execute("ALTER TABLE indexed_passes ADD COLUMN checksum TEXT")
    markers = conn.execute(
        "SELECT ip.pass_id, ip.model_sha256, ip.n_frames, p.n_frames FROM indexed_passes ip "
        "LEFT JOIN passes p ON p.pass_id = ip.pass_id ORDER BY ip.pass_id, ip.model_sha256"
    ).fetchall()
    for pass_id, sha, n_marker, n_pass in markers:
        check = codec.PassChecksum()
        for row in conn.execute(
                "SELECT f.idx, f.t_mono, f.t_wall, f.position_m, f.device_profile, e.kind, "
                "e.nnz, e.words, e.counts, e.vector FROM frames f JOIN encodings e ON e.frame_id = f.id "
                "WHERE f.pass_id = ? AND e.model_sha256 = ? ORDER BY f.idx", (pass_id, sha)):
            check.add(*row)
        if not (n_marker == n_pass == check.count):
            raise IndexStoreError(
                f"cannot migrate the index to schema version 2: pass {pass_id} is marked "
                f"indexed by model {str(sha)[:12]} with {n_marker} frames, its passes row says "
                f"{n_pass} and {check.count} encodings are stored; the file is damaged, "
                f"rebuild it with 'edge index add' or restore a backup"
            )
        conn.execute("UPDATE indexed_passes SET checksum = ? WHERE pass_id = ? AND model_sha256 = ?",
                     (check.hexdigest(), pass_id, sha))


MIGRATIONS: dict[int, Migration] = {0: _create_v1, 1: _v1_to_v2}


def user_version(conn: sqlite3.Connection) -> int:
    """The file's ``PRAGMA user_version``."""
    return int(conn.execute("PRAGMA user_version").fetchone()[0])


def migrate(
    conn: sqlite3.Connection,
    name: str,
    target: int = SCHEMA_VERSION,
    migrations: dict[int, Migration] | None = None,
) -> int:
    """Bring the open index ``conn`` (file ``name``, for messages) to version ``target``.

    Each step runs in its own transaction and bumps ``user_version``; a step
    that fails leaves the file at the previous version.  Returns the number
    of steps applied.  A file newer than this edge raises
    :class:`~edge.errors.IndexStoreError`.
    """
    steps = MIGRATIONS if migrations is None else migrations
    version = user_version(conn)
    if version > target:
        raise IndexStoreError(
            f"index {name} has schema version {version}, newer than this edge "
            f"understands ({target}); upgrade edge to read it"
        )
    applied = 0
    while version < target:
        step = steps.get(version)
        if step is None:
            raise IndexStoreError(
                f"index {name}: no migration from schema version {version}; "
                f"rebuild it with 'edge index add'"
            )
        try:
            conn.execute("BEGIN IMMEDIATE")
            step(conn)
            conn.execute(f"PRAGMA user_version = {version + 1}")
            conn.execute(
                "INSERT OR REPLACE INTO meta(key, value) VALUES ('schema_version', ?)",
                (str(version + 1),),
            )
            if version + 1 >= 2:
                store_catalog_digest(conn)
            conn.execute("COMMIT")
        except Exception:
            # SQLite may have rolled back already (a full disk, an I/O error): the step's
            # own error is the one to report, not that there is nothing to roll back
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            raise
        version += 1
        applied += 1
    return applied
