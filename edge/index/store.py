"""The site index: one SQLite file of routes, passes, frames, models and encodings.

Written with sqlite-utils; readable with any SQLite tool (``docs/INDEX.md``
describes every table).  Opening a file checks that it is an edge index,
runs ``PRAGMA quick_check`` and migrates it to the current schema.

Example::

    with open_index("site.sqlite", create=True) as ix:
        ix.add_model(sha256, method="sf_gabor", encoding="ha", scoring="chi2", dim=500, window=1)
        ix.add_pass(meta, t_mono, t_wall, positions)
        ix.add_encodings(meta["pass_id"], sha256, encodings)   # (N, E) float32
        db = ix.load_encodings(sha256)                          # an EncodingSet
"""

from __future__ import annotations

import json
import re
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.errors import IndexStoreError
from edge.index import codec, schema


@dataclass
class EncodingSet:
    """Every encoding of one model (optionally some routes), in memory.

    Rows are ordered by route, pass and frame number.  Shapes: ``N`` rows.

    Attributes
    ----------
    model : the ``models`` row (dict).
    kind : ``"sparse"`` or ``"dense"``; dim : encoding length ``E``.
    frame_ids, frame_idx : ``(N,) int64`` database ids and frame numbers in their pass.
    pass_ids, routes : ``(N,)`` object arrays of strings.
    positions : ``(N,) float64`` ground truth, metres.
    dense : ``(N, E) float32`` (dense kind), else ``None``.
    indptr, words, values : CSR arrays (sparse kind): row ``i`` has words
        ``words[indptr[i]:indptr[i+1]]`` (``uint32``) with ``values`` (``float32``).
    """

    model: dict
    kind: str
    dim: int
    frame_ids: np.ndarray
    frame_idx: np.ndarray
    pass_ids: np.ndarray
    routes: np.ndarray
    positions: np.ndarray
    dense: np.ndarray | None = None
    indptr: np.ndarray | None = None
    words: np.ndarray | None = None
    values: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.frame_ids.size)

    def row(self, i: int) -> np.ndarray:
        """Row ``i`` as a dense ``(E,) float32`` vector."""
        if self.kind == "dense":
            return self.dense[i]
        out = np.zeros(self.dim, dtype=np.float32)
        lo, hi = self.indptr[i], self.indptr[i + 1]
        out[self.words[lo:hi]] = self.values[lo:hi]
        return out

    def to_dense(self) -> np.ndarray:
        """All rows as ``(N, E) float32`` (for checks; large for big indexes)."""
        if self.kind == "dense":
            return self.dense
        out = np.zeros((len(self), self.dim), dtype=np.float32)
        rows = np.repeat(np.arange(len(self)), np.diff(self.indptr))
        out[rows, self.words] = self.values
        return out


def spoken_route_name(route: str) -> str:
    """What to say for a route id: ``"C3"`` -> ``"corridor 3"``; others unchanged."""
    m = re.fullmatch(r"[Cc](\d+)", route)
    return f"corridor {int(m.group(1))}" if m else route.replace("_", " ")


class Index:
    """An open site index; use :func:`open_index` to get one.  A context manager."""

    def __init__(self, path: Path, conn: sqlite3.Connection) -> None:
        import sqlite_utils

        self.path = path
        self.conn = conn
        self.db = sqlite_utils.Database(conn)

    # -- lifecycle -------------------------------------------------------
    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Index:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- writing ---------------------------------------------------------
    def add_route(self, route: str, site: str | None = None, spoken_name: str | None = None,
                  length_m: float | None = None) -> None:
        """Add ``route`` or update its site, spoken name and length (the longest seen)."""
        row = self.route(route)
        if row is not None:
            length_m = max(filter(None, [length_m, row["length_m"]]), default=None)
            site = site or row["site"]
            spoken_name = spoken_name or row["spoken_name"]
        self.db["routes"].upsert(
            {"route": route, "site": site, "spoken_name": spoken_name or spoken_route_name(route),
             "length_m": length_m},
            pk="route",
        )

    def add_model(self, sha256: str, method: str, encoding: str, scoring: str, dim: int,
                  window: int = 1, vocab_k: int | None = None, vocab_route: str | None = None,
                  vocab_trained_on: list[str] | None = None, vocab_sha256: str | None = None,
                  meta: dict | None = None) -> None:
        """Record which graph (by the sha256 of its ``.onnx``) made encodings, and how."""
        existing = self.model(sha256, missing_ok=True)
        if existing is not None:
            if (existing["dim"], existing["encoding"]) != (int(dim), encoding):
                raise IndexStoreError(
                    f"index {self.path}: model {sha256[:12]} is already recorded with "
                    f"encoding {existing['encoding']} of dimension {existing['dim']}, "
                    f"not {encoding} of {dim}"
                )
            return
        self.db["models"].insert({
            "sha256": sha256, "method": method, "encoding": encoding, "scoring": scoring,
            "dim": int(dim), "window": int(window), "vocab_k": vocab_k, "vocab_route": vocab_route,
            "vocab_trained_on": json.dumps(list(vocab_trained_on or [])),
            "vocab_sha256": vocab_sha256, "meta_json": json.dumps(meta or {}, sort_keys=True),
        })

    def add_pass(self, meta: dict, t_mono: np.ndarray, t_wall: np.ndarray | None,
                 positions: np.ndarray, path: str | None = None) -> str:
        """Add a pass and its frames (``(N,)`` times in seconds, positions in metres).

        Idempotent: adding the same pass again with the same frame count does nothing.
        """
        for key in ("pass_id", "route"):
            if not meta.get(key):
                raise IndexStoreError(f"pass metadata has no {key!r}; cannot index it ({path})")
        pass_id, route = str(meta["pass_id"]), str(meta["route"])
        t_mono = np.asarray(t_mono, dtype=np.float64)
        positions = np.asarray(positions, dtype=np.float64)
        n = t_mono.size
        if positions.shape != (n,) or (t_wall is not None and np.shape(t_wall) != (n,)):
            raise IndexStoreError(
                f"pass {pass_id}: {n} frame times but {positions.size} positions; "
                f"the pass is inconsistent"
            )
        if n == 0:
            raise IndexStoreError(f"pass {pass_id} has no frames; record it again")
        old = self.pass_row(pass_id)
        if old is not None:
            if old["n_frames"] != n:
                raise IndexStoreError(
                    f"index {self.path} already holds pass {pass_id} with {old['n_frames']} "
                    f"frames, this one has {n}; remove the old index or rename the pass"
                )
            return pass_id
        profile = meta.get("device_profile")
        tw = None if t_wall is None else np.asarray(t_wall, dtype=np.float64)
        self.add_route(route, site=meta.get("site"), length_m=float(positions.max()))
        self.db["passes"].insert({
            "pass_id": pass_id, "route": route, "path": path, "device_profile": profile,
            "n_frames": n, "length_m": float(positions[-1]),
            "t_mono_start": float(t_mono[0]), "t_mono_end": float(t_mono[-1]),
            "t_wall_start": None if tw is None else float(tw[0]),
            "t_wall_end": None if tw is None else float(tw[-1]),
            "meta_json": json.dumps(meta, sort_keys=True, default=str),
        })
        self.db["frames"].insert_all(
            ({"pass_id": pass_id, "idx": i, "t_mono": float(t_mono[i]),
              "t_wall": None if tw is None else float(tw[i]),
              "position_m": float(positions[i]), "device_profile": profile} for i in range(n)),
            batch_size=2000,
        )
        return pass_id

    def add_encodings(self, pass_id: str, model_sha256: str, encodings: np.ndarray,
                      seconds: float | None = None) -> None:
        """Store ``(N, E)`` encodings of every frame of ``pass_id``; mark the pass indexed.

        Partial encodings of an interrupted earlier run are replaced.
        """
        model = self.model(model_sha256)
        row = self.pass_row(pass_id)
        if row is None:
            raise IndexStoreError(f"index {self.path} has no pass {pass_id}; add_pass first")
        enc = np.asarray(encodings, dtype=np.float32)
        if enc.shape != (row["n_frames"], model["dim"]):
            raise IndexStoreError(
                f"pass {pass_id}: encodings of shape {enc.shape}, expected "
                f"({row['n_frames']}, {model['dim']}) for model {model_sha256[:12]}"
            )
        if not np.isfinite(enc).all():
            raise IndexStoreError(f"pass {pass_id}: encodings contain NaN or infinity")
        ids = [r[0] for r in self.conn.execute(
            "SELECT id FROM frames WHERE pass_id = ? ORDER BY idx", (pass_id,))]
        kind = codec.kind_for(model["encoding"])
        self.conn.execute(
            "DELETE FROM encodings WHERE model_sha256 = ? AND frame_id IN "
            "(SELECT id FROM frames WHERE pass_id = ?)", (model_sha256, pass_id))
        self.conn.commit()

        def rows():
            for fid, v in zip(ids, enc, strict=True):
                if kind == "sparse":
                    w, c, nnz = codec.pack_sparse(v)
                    yield {"frame_id": fid, "model_sha256": model_sha256, "kind": kind,
                           "nnz": nnz, "words": w, "counts": c, "vector": None}
                else:
                    yield {"frame_id": fid, "model_sha256": model_sha256, "kind": kind,
                           "nnz": v.size, "words": None, "counts": None,
                           "vector": codec.pack_dense(v)}

        self.db["encodings"].insert_all(rows(), batch_size=500)
        self.db["indexed_passes"].upsert(
            {"pass_id": pass_id, "model_sha256": model_sha256, "n_frames": len(ids),
             "seconds": seconds, "t_wall_done": time.time()},
            pk=("pass_id", "model_sha256"),
        )

    # -- reading ---------------------------------------------------------
    def _rows(self, sql: str, params=()) -> list[dict]:
        cur = self.conn.execute(sql, params)
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def meta(self) -> dict[str, str]:
        """The ``meta`` table as a dict."""
        return dict(self.conn.execute("SELECT key, value FROM meta").fetchall())

    def routes(self) -> list[dict]:
        return self._rows("SELECT * FROM routes ORDER BY route")

    def route(self, route: str) -> dict | None:
        rows = self._rows("SELECT * FROM routes WHERE route = ?", (route,))
        return rows[0] if rows else None

    def passes(self, route: str | None = None) -> list[dict]:
        if route is None:
            return self._rows("SELECT * FROM passes ORDER BY route, pass_id")
        return self._rows("SELECT * FROM passes WHERE route = ? ORDER BY pass_id", (route,))

    def pass_row(self, pass_id: str) -> dict | None:
        rows = self._rows("SELECT * FROM passes WHERE pass_id = ?", (pass_id,))
        return rows[0] if rows else None

    def models(self) -> list[dict]:
        return self._rows("SELECT * FROM models ORDER BY sha256")

    def model(self, sha256: str | None = None, missing_ok: bool = False) -> dict | None:
        """The ``models`` row of ``sha256`` (or of the only model when ``None``)."""
        if sha256 is None:
            models = self.models()
            if len(models) == 1:
                return models[0]
            raise IndexStoreError(
                f"index {self.path} holds {len(models)} models; name one by its sha256 "
                f"(known: {', '.join(m['sha256'][:12] for m in models) or 'none'})"
            )
        rows = self._rows("SELECT * FROM models WHERE sha256 = ?", (sha256,))
        if not rows:
            if missing_ok:
                return None
            raise IndexStoreError(
                f"index {self.path} has no encodings made by model {sha256[:12]}; "
                f"index passes with it first ('edge index add PASS --model MODEL')"
            )
        return rows[0]

    def is_indexed(self, pass_id: str, model_sha256: str) -> bool:
        """Whether every frame of ``pass_id`` has an encoding by this model."""
        return self.conn.execute(
            "SELECT 1 FROM indexed_passes WHERE pass_id = ? AND model_sha256 = ?",
            (pass_id, model_sha256)).fetchone() is not None

    def indexed_passes(self, model_sha256: str) -> list[str]:
        return [r[0] for r in self.conn.execute(
            "SELECT pass_id FROM indexed_passes WHERE model_sha256 = ? ORDER BY pass_id",
            (model_sha256,))]

    def load_encodings(self, model_sha256: str, routes: list[str] | None = None,
                       exclude_passes: list[str] | tuple = ()) -> EncodingSet:
        """Every encoding by ``model_sha256`` of completely indexed passes, in memory.

        ``routes`` restricts to those routes; ``exclude_passes`` leaves passes out
        (the pass being replayed, for instance).
        """
        model = self.model(model_sha256)
        where = ["e.model_sha256 = ?"]
        params: list = [model_sha256]
        if routes:
            where.append(f"p.route IN ({','.join('?' * len(routes))})")
            params += list(routes)
        if exclude_passes:
            where.append(f"p.pass_id NOT IN ({','.join('?' * len(exclude_passes))})")
            params += list(exclude_passes)
        sql = (
            "SELECT f.id, f.idx, f.pass_id, p.route, f.position_m, e.words, e.counts, e.vector "
            "FROM encodings e JOIN frames f ON f.id = e.frame_id "
            "JOIN passes p ON p.pass_id = f.pass_id "
            "JOIN indexed_passes ip ON ip.pass_id = p.pass_id AND ip.model_sha256 = e.model_sha256 "
            f"WHERE {' AND '.join(where)} ORDER BY p.route, p.pass_id, f.idx"
        )
        dim = int(model["dim"])
        kind = codec.kind_for(model["encoding"])
        meta_rows, words, values = [], [], []
        dense = None
        if kind == "dense":
            count = self.conn.execute(f"SELECT count(*) FROM ({sql})", params).fetchone()[0]
            dense = np.empty((count, dim), dtype=np.float32)
        cur = self.conn.execute(sql, params)
        for i, r in enumerate(cur):
            meta_rows.append(r[:5])
            if kind == "dense":
                v = np.frombuffer(r[7], dtype=codec.VALUE_DTYPE)
                if v.size != dim or i >= len(dense):
                    raise IndexStoreError(
                        f"index {self.path}: frame {r[0]} has a dense encoding of {v.size} "
                        f"values, model {model_sha256[:12]} makes {dim}; rebuild the index")
                dense[i] = v
            else:
                words.append(r[5])
                values.append(r[6])
        if not meta_rows:
            raise IndexStoreError(
                f"index {self.path} has no complete passes encoded by model {model_sha256[:12]}"
                + (f" on routes {', '.join(routes)}" if routes else "")
                + "; add some with 'edge index add'"
            )
        out = EncodingSet(
            model=model, kind=kind, dim=dim,
            frame_ids=np.array([r[0] for r in meta_rows], dtype=np.int64),
            frame_idx=np.array([r[1] for r in meta_rows], dtype=np.int64),
            pass_ids=np.array([r[2] for r in meta_rows], dtype=object),
            routes=np.array([r[3] for r in meta_rows], dtype=object),
            positions=np.array([r[4] for r in meta_rows], dtype=np.float64),
        )
        if kind == "dense":
            out.dense = dense[:len(meta_rows)]
        else:
            lengths = np.array([len(w) // 4 for w in words], dtype=np.int64)
            out.indptr = np.concatenate([[0], np.cumsum(lengths)])
            out.words = np.frombuffer(b"".join(words), dtype=codec.WORD_DTYPE).copy()
            out.values = np.frombuffer(b"".join(values), dtype=codec.VALUE_DTYPE).copy()
            if out.words.size != out.values.size or (out.words.size and out.words.max() >= dim):
                raise IndexStoreError(
                    f"index {self.path}: sparse encodings of model {model_sha256[:12]} are "
                    f"inconsistent with dimension {dim}; rebuild the index"
                )
        return out


def open_index(path: str | Path, create: bool = False) -> Index:
    """Open (or with ``create=True`` create) the index file ``path``.

    Raises :class:`~edge.errors.IndexStoreError` naming the file when it is
    missing, not SQLite, damaged (``PRAGMA quick_check``), not an edge index,
    or of a newer schema.
    """
    path = Path(path)
    if not path.exists() and not create:
        raise IndexStoreError(
            f"index file {path} does not exist; build it with 'edge index add PASS... "
            f"--index {path} --model MODEL'"
        )
    if path.is_dir():
        raise IndexStoreError(f"index path {path} is a directory; give a .sqlite file name")
    if create:
        path.parent.mkdir(parents=True, exist_ok=True)
    try:
        conn = sqlite3.connect(str(path))
        check = conn.execute("PRAGMA quick_check").fetchall()
        if check != [("ok",)]:
            lines = [ln for r in check for ln in str(r[0]).splitlines() if "***" not in ln]
            detail = "; ".join(lines[:2]) + (f"; ... {len(lines) - 2} more" if len(lines) > 2 else "")
            conn.close()
            raise IndexStoreError(
                f"index file {path} is damaged (quick_check: {detail}); rebuild it with "
                f"'edge index add' or restore a backup"
            )
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        version = schema.user_version(conn)
    except sqlite3.DatabaseError as exc:
        raise IndexStoreError(
            f"index file {path} is not a readable SQLite database ({exc}); "
            f"rebuild it with 'edge index add' or restore a backup"
        ) from exc
    if version == 0 and tables:
        conn.close()
        raise IndexStoreError(
            f"{path} is an SQLite file but not an edge index (tables: "
            f"{', '.join(sorted(tables))}); choose another --index file"
        )
    if version == 0 and not create:
        conn.close()
        raise IndexStoreError(f"index file {path} is empty; build it with 'edge index add'")
    conn.execute("PRAGMA foreign_keys = ON")
    if version == 0:
        # dense encodings are blobs of 1-140 kB: larger pages mean shorter overflow chains
        conn.execute("PRAGMA page_size = 16384")
        conn.execute("VACUUM")
    schema.migrate(conn, str(path))
    if version == 0:
        from edge import __version__

        conn.executemany(
            "INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)",
            [("format", schema.FORMAT), ("created_by", f"edge {__version__}"),
             ("created_wall", str(time.time()))],
        )
        conn.commit()
    fmt = conn.execute("SELECT value FROM meta WHERE key = 'format'").fetchone()
    if fmt is None or fmt[0] != schema.FORMAT:
        conn.close()
        raise IndexStoreError(f"{path} is not an edge index (no meta.format = {schema.FORMAT!r})")
    return Index(path, conn)
