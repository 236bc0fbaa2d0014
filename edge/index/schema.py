"""The index's SQLite schema, its version and its migrations.

One file per site.  The schema version is kept in ``PRAGMA user_version``
(and mirrored in the ``meta`` table for people reading the file with other
tools); :func:`migrate` walks a file from its version to
:data:`SCHEMA_VERSION` one step at a time, each step in a transaction.
The tables are described for users in ``docs/INDEX.md``.

Blobs (all little-endian):

- sparse encodings (HA histograms): ``words`` = ascending word ids as
  ``uint32``, ``counts`` = their values as ``float32`` (raw counts for HA);
- dense encodings (VLAD, LW_COLOR, ...): ``vector`` = ``float32`` values.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable

from edge.errors import IndexStoreError

#: The schema this version of edge writes and reads.
SCHEMA_VERSION = 1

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


MIGRATIONS: dict[int, Migration] = {0: _create_v1}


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
            conn.execute("COMMIT")
        except Exception:
            conn.execute("ROLLBACK")
            raise
        version += 1
        applied += 1
    return applied
