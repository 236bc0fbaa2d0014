"""The site index: one SQLite file of routes, passes, frames, models and encodings.

Written with the standard :mod:`sqlite3` module, every change in one explicit
``BEGIN IMMEDIATE ... COMMIT`` (rollback journal, ``synchronous = FULL``);
readable with any SQLite tool (``docs/INDEX.md`` describes every table).
Opening a file checks that it is an edge index, runs ``PRAGMA quick_check``
and migrates it to the current schema.

Crash atomicity: :meth:`Index.index_pass` (what ``edge index add`` runs)
writes a pass's ``passes`` row, frames, encodings and its ``indexed_passes``
marker in one transaction, so a killed run leaves either all of a pass or
none of it.  A ``passes`` row without any marker (left by an older edge, or
by :meth:`Index.add_pass` without :meth:`Index.add_encodings`) is an
unfinished pass: the next :meth:`Index.index_pass` of it deletes its rows
and writes it again, in the same transaction.

Self-verification: each marker keeps the count and the checksum
(:class:`edge.index.codec.PassChecksum`) of the pass's rows by that model,
and ``meta.catalog_sha256`` covers the small tables
(:func:`edge.index.schema.catalog_digest`).  :meth:`Index.load_encodings`
checks both for what it loads; :func:`verify_index` (``edge index verify``)
checks everything.

Example::

    with open_index("site.sqlite", create=True) as ix:
        ix.add_model(sha256, method="sf_gabor", encoding="ha", scoring="chi2", dim=500, window=1)
        ix.add_pass(meta, t_mono, t_wall, positions)
        ix.add_encodings(meta["pass_id"], sha256, encodings)   # (N, E) float32
        db = ix.load_encodings(sha256)                          # an EncodingSet
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sqlite3
import time
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.errors import IndexStoreError
from edge.index import codec, schema
from edge.index.encoding_set import EncodingSet  # noqa: F401  (re-exported)
from edge.routes import spoken_route_name


@dataclass(frozen=True)
class _PassRows:
    """A pass's ``passes`` row and frame rows, checked and ready to insert."""

    pass_id: str
    route: str
    site: str | None
    profile: str | None
    frames: list[tuple]  # (idx, t_mono, t_wall or None, position_m)
    row: dict
    length_m: float


def _damage_message(path, problems: list[str]) -> str:
    more = f" (and {len(problems) - 1} more problem(s))" if len(problems) > 1 else ""
    return (f"index {path} is damaged: {problems[0]}{more}; run 'edge index verify --index "
            f"{path}' for the details, then rebuild it with 'edge index add' or restore a backup")


class Index:
    """An open site index; use :func:`open_index` to get one.  A context manager."""

    def __init__(self, path: Path, conn: sqlite3.Connection, checked: str = "file") -> None:
        self.path = path
        self.conn = conn
        self.checked = checked  # what quick_check covered on open: "file" or "catalog"
        self._depth = 0

    # -- lifecycle -------------------------------------------------------
    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Index:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- transactions ----------------------------------------------------
    @contextlib.contextmanager
    def transaction(self) -> Iterator[None]:
        """One write transaction, ``BEGIN IMMEDIATE ... COMMIT``; nested uses join the outer one.

        Before the first change the catalog is checked against
        ``meta.catalog_sha256`` (a damaged file is refused rather than
        certified anew); before ``COMMIT`` its new digest is stored.  An
        exception rolls everything back.
        """
        if self._depth:
            self._depth += 1
            try:
                yield
            finally:
                self._depth -= 1
            return
        self.quick_check()  # an index opened for reading with check="catalog"
        self.conn.execute("BEGIN IMMEDIATE")
        self._depth = 1
        try:
            problem = self.catalog_problem()
            if problem:
                raise IndexStoreError(_damage_message(self.path, [problem]))
            yield
            schema.store_catalog_digest(self.conn)
            self.conn.execute("COMMIT")
        except BaseException as exc:
            with contextlib.suppress(sqlite3.Error):
                self.conn.execute("ROLLBACK")
            if isinstance(exc, sqlite3.Error):
                storage = storage_error(self.path, exc)
                if storage is not None:
                    raise storage from exc
            raise
        finally:
            self._depth = 0

    def catalog_problem(self) -> str | None:
        """What is wrong with ``meta.catalog_sha256``, or ``None`` when it matches."""
        stored = schema.stored_catalog_digest(self.conn)
        if stored is None:
            return f"meta.{schema.CATALOG_KEY} is missing"
        if stored != schema.catalog_digest(self.conn):
            return ("the tables meta, routes, models, passes and indexed_passes do not match "
                    f"their checksum meta.{schema.CATALOG_KEY} (a row was damaged or edited "
                    "by hand; only routes.spoken_name may be edited)")
        return None

    def check_for_writing(self) -> None:
        """Refuse a damaged file before anything is written to it.

        The cheap checks of ``edge index info`` (:meth:`count_problems`: the
        catalog against its checksum, the tables counted through each of their
        indexes, the markers' counts): ``quick_check`` (run on open) does not
        look into index b-trees, and writing through a damaged one makes the
        damage worse.  Unfinished passes are not damage (``edge index add``
        redoes them).
        """
        try:
            problems, _notes = self.count_problems()
        except sqlite3.DatabaseError as exc:
            raise (storage_error(self.path, exc)
                   or IndexStoreError(_damage_message(self.path, [f"SQLite: {exc}"]))) from exc
        if problems:
            raise IndexStoreError(_damage_message(self.path, problems))

    # -- writing ---------------------------------------------------------
    def add_route(self, route: str, site: str | None = None, spoken_name: str | None = None,
                  length_m: float | None = None) -> None:
        """Add ``route`` or update its site, spoken name and length (the longest seen)."""
        with self.transaction():
            row = self.route(route)
            if row is not None:
                length_m = max((x for x in (length_m, row["length_m"]) if x is not None),
                               default=None)
                site = site or row["site"]
                spoken_name = spoken_name or row["spoken_name"]
            self.conn.execute(
                "INSERT INTO routes(route, site, spoken_name, length_m) VALUES (?, ?, ?, ?) "
                "ON CONFLICT(route) DO UPDATE SET site = excluded.site, "
                "spoken_name = excluded.spoken_name, length_m = excluded.length_m",
                (route, site, spoken_name or spoken_route_name(route), length_m))

    def add_model(self, sha256: str, method: str, encoding: str, scoring: str, dim: int,
                  window: int = 1, vocab_k: int | None = None, vocab_route: str | None = None,
                  vocab_trained_on: list[str] | None = None, vocab_sha256: str | None = None,
                  meta: dict | None = None) -> None:
        """Record which graph (by the sha256 of its ``.onnx``) made encodings, and how."""
        with self.transaction():
            existing = self.model(sha256, missing_ok=True)
            if existing is not None:
                if (existing["dim"], existing["encoding"]) != (int(dim), encoding):
                    raise IndexStoreError(
                        f"index {self.path}: model {sha256[:12]} is already recorded with "
                        f"encoding {existing['encoding']} of dimension {existing['dim']}, "
                        f"not {encoding} of {dim}"
                    )
                return
            self.conn.execute(
                "INSERT INTO models(sha256, method, encoding, scoring, dim, window, vocab_k, "
                "vocab_route, vocab_trained_on, vocab_sha256, meta_json) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (sha256, method, encoding, scoring, int(dim), int(window), vocab_k, vocab_route,
                 json.dumps(list(vocab_trained_on or [])), vocab_sha256,
                 json.dumps(meta or {}, sort_keys=True)))

    def _prepare_pass(self, meta: dict, t_mono, t_wall, positions, path: str | None) -> _PassRows:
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
        if not (np.isfinite(t_mono).all() and np.isfinite(positions).all()):
            raise IndexStoreError(
                f"pass {pass_id} ({path}): its frame times or ground-truth positions contain "
                f"NaN or infinity; recover or re-import the pass")
        tw = [None] * n if t_wall is None else [
            float(x) if math.isfinite(x) else None for x in np.asarray(t_wall, dtype=np.float64)]
        frames = [(i, float(t_mono[i]), tw[i], float(positions[i])) for i in range(n)]
        profile = meta.get("device_profile")
        row = {
            "pass_id": pass_id, "route": route, "path": path, "device_profile": profile,
            "n_frames": n, "length_m": float(positions[-1]),
            "t_mono_start": float(t_mono[0]), "t_mono_end": float(t_mono[-1]),
            "t_wall_start": tw[0], "t_wall_end": tw[-1],
            "meta_json": json.dumps(meta, sort_keys=True, default=str),
        }
        return _PassRows(pass_id, route, meta.get("site"), profile, frames, row,
                         float(positions.max()))

    def _insert_pass(self, rows: _PassRows, fingerprint: str | None) -> None:
        self.add_route(rows.route, site=rows.site, length_m=rows.length_m)
        r = dict(rows.row, fingerprint=fingerprint)
        self.conn.execute(
            f"INSERT INTO passes({', '.join(r)}) VALUES ({', '.join('?' * len(r))})",
            tuple(r.values()))
        self.conn.executemany(
            "INSERT INTO frames(pass_id, idx, t_mono, t_wall, position_m, device_profile) "
            "VALUES (?, ?, ?, ?, ?, ?)",
            [(rows.pass_id, i, tm, tw, pos, rows.profile) for i, tm, tw, pos in rows.frames])

    def _delete_pass(self, pass_id: str) -> None:
        """Remove every row of ``pass_id`` (all models' encodings); inside a transaction."""
        old = self.pass_row(pass_id)
        self.conn.execute("DELETE FROM encodings WHERE frame_id IN "
                          "(SELECT id FROM frames WHERE pass_id = ?)", (pass_id,))
        self.conn.execute("DELETE FROM indexed_passes WHERE pass_id = ?", (pass_id,))
        self.conn.execute("DELETE FROM frames WHERE pass_id = ?", (pass_id,))
        self.conn.execute("DELETE FROM passes WHERE pass_id = ?", (pass_id,))
        if old is not None:
            # the longest ground truth of the passes that remain, as a fresh build has it
            self.conn.execute(
                "UPDATE routes SET length_m = (SELECT max(f.position_m) FROM frames f "
                "JOIN passes p ON p.pass_id = f.pass_id WHERE p.route = ?) WHERE route = ?",
                (old["route"], old["route"]))

    def add_pass(self, meta: dict, t_mono: np.ndarray, t_wall: np.ndarray | None,
                 positions: np.ndarray, path: str | None = None,
                 fingerprint: str | None = None) -> str:
        """Add a pass and its frames (``(N,)`` times in seconds, positions in metres).

        One transaction.  The pass counts as unfinished until :meth:`add_encodings`
        marks it indexed (:meth:`index_pass` does both at once).  Idempotent:
        adding the same pass again with the same frame count does nothing.
        """
        rows = self._prepare_pass(meta, t_mono, t_wall, positions, path)
        with self.transaction():
            old = self.pass_row(rows.pass_id)
            if old is not None:
                if old["n_frames"] != len(rows.frames):
                    raise IndexStoreError(
                        f"index {self.path} already holds pass {rows.pass_id} with "
                        f"{old['n_frames']} frames, this one has {len(rows.frames)}; remove the "
                        f"old index or rename the pass"
                    )
                if fingerprint and old["fingerprint"] and fingerprint != old["fingerprint"]:
                    raise self._different_pass(old, path, fingerprint)
                return rows.pass_id
            self._insert_pass(rows, fingerprint)
        return rows.pass_id

    def _pack(self, pass_id: str, model: dict, n_frames: int, encodings) -> list[tuple]:
        enc = np.asarray(encodings, dtype=np.float32)
        if enc.shape != (n_frames, model["dim"]):
            raise IndexStoreError(
                f"pass {pass_id}: encodings of shape {enc.shape}, expected "
                f"({n_frames}, {model['dim']}) for model {model['sha256'][:12]}"
            )
        if not np.isfinite(enc).all():
            raise IndexStoreError(f"pass {pass_id}: encodings contain NaN or infinity")
        if codec.kind_for(model["encoding"]) == "sparse":
            return [("sparse", nnz, w, c, None)
                    for w, c, nnz in (codec.pack_sparse(v) for v in enc)]
        return [("dense", int(v.size), None, None, codec.pack_dense(v)) for v in enc]

    def _write_encodings(self, pass_id: str, model: dict, packed: list[tuple],
                         seconds: float | None) -> None:
        """Replace the pass's encodings by this model and mark it indexed; inside a transaction."""
        sha = model["sha256"]
        frames = self.conn.execute(
            "SELECT id, idx, t_mono, t_wall, position_m, device_profile FROM frames "
            "WHERE pass_id = ? ORDER BY idx", (pass_id,)).fetchall()
        if len(frames) != len(packed):
            raise IndexStoreError(
                f"index {self.path}: pass {pass_id} has {len(frames)} frames rows, "
                f"{len(packed)} encodings were given; the index is damaged, run "
                f"'edge index verify --index {self.path}'")
        self.conn.execute(
            "DELETE FROM encodings WHERE model_sha256 = ? AND frame_id IN "
            "(SELECT id FROM frames WHERE pass_id = ?)", (sha, pass_id))
        check = codec.PassChecksum()
        rows = []
        for (fid, idx, tm, tw, pos, prof), (kind, nnz, w, c, v) in zip(frames, packed,
                                                                      strict=True):
            check.add(idx, tm, tw, pos, prof, kind, nnz, w, c, v)
            rows.append((fid, sha, kind, nnz, w, c, v))
        self.conn.executemany(
            "INSERT INTO encodings(frame_id, model_sha256, kind, nnz, words, counts, vector) "
            "VALUES (?, ?, ?, ?, ?, ?, ?)", rows)
        self.conn.execute(
            "INSERT OR REPLACE INTO indexed_passes(pass_id, model_sha256, n_frames, seconds, "
            "t_wall_done, checksum) VALUES (?, ?, ?, ?, ?, ?)",
            (pass_id, sha, check.count, seconds, time.time(), check.hexdigest()))

    def add_encodings(self, pass_id: str, model_sha256: str, encodings: np.ndarray,
                      seconds: float | None = None) -> None:
        """Store ``(N, E)`` encodings of every frame of ``pass_id``; mark the pass indexed.

        One transaction; earlier encodings of the pass by this model are replaced.
        """
        model = self.model(model_sha256)
        row = self.pass_row(pass_id)
        if row is None:
            raise IndexStoreError(f"index {self.path} has no pass {pass_id}; add_pass first")
        packed = self._pack(pass_id, model, row["n_frames"], encodings)
        with self.transaction():
            self._write_encodings(pass_id, model, packed, seconds)

    def _same_content(self, old: dict, rows: _PassRows) -> bool:
        """Whether the stored pass ``old`` has the frames, route and profile of ``rows``."""
        if (old["route"], old["device_profile"], old["n_frames"]) != \
                (rows.route, rows.profile, len(rows.frames)):
            return False
        stored = self.conn.execute(
            "SELECT idx, t_mono, t_wall, position_m FROM frames WHERE pass_id = ? ORDER BY idx",
            (rows.pass_id,)).fetchall()
        try:
            created = json.loads(old["meta_json"]).get("created_wall")
        except (TypeError, ValueError, AttributeError):
            return False
        new_created = json.loads(rows.row["meta_json"]).get("created_wall")
        return stored == rows.frames and created == new_created

    def pass_state(self, rows: _PassRows, fingerprint: str | None) -> tuple[str, dict | None]:
        """``("new" | "unfinished" | "same" | "different", stored passes row)`` for a pass."""
        old = self.pass_row(rows.pass_id)
        if old is None:
            return "new", None
        if not self.conn.execute("SELECT 1 FROM indexed_passes WHERE pass_id = ?",
                                 (rows.pass_id,)).fetchone():
            return "unfinished", old
        if fingerprint and old["fingerprint"]:
            same = fingerprint == old["fingerprint"]
        else:
            same = self._same_content(old, rows)
        return ("same" if same else "different"), old

    def _different_pass(self, old: dict, path, fingerprint: str | None) -> IndexStoreError:
        stored = old["fingerprint"]
        how = (f"fingerprint {fingerprint[:12]}, the indexed one {stored[:12]}"
               if fingerprint and stored else "its frames differ")
        return IndexStoreError(
            f"index {self.path} already holds pass {old['pass_id']} indexed from "
            f"{old['path'] or 'an unknown directory'}; {path} has the same pass_id but "
            f"different content ({how}); rename the new pass (give it another pass_id) or "
            f"replace the indexed one with 'edge index add --replace {path} ...'"
        )

    def fill_fingerprint(self, pass_id: str, fingerprint: str) -> bool:
        """Store ``fingerprint`` for a pass that has none (migrated from schema version 1).

        Call it only for a pass found the same by its frames (:meth:`check_pass`
        returned ``"skipped"``).  Returns whether it was filled in.
        """
        with self.transaction():
            cur = self.conn.execute(
                "UPDATE passes SET fingerprint = ? WHERE pass_id = ? AND fingerprint IS NULL",
                (fingerprint, pass_id))
            return cur.rowcount > 0

    def check_pass(self, meta: dict, t_mono, t_wall, positions, model_sha256: str,
                   path: str | None = None, fingerprint: str | None = None,
                   replace: bool = False) -> str:
        """What :meth:`index_pass` would do, without writing: ``"indexed"``, ``"replaced"``
        or ``"skipped"``; raises when it would refuse the pass (a different pass under a
        known pass_id without ``replace``)."""
        rows = self._prepare_pass(meta, t_mono, t_wall, positions, path)
        state, old = self.pass_state(rows, fingerprint)
        if state == "different":
            if not replace:
                raise self._different_pass(old, path, fingerprint)
            return "replaced"
        if state == "same" and self.is_indexed(rows.pass_id, model_sha256):
            return "skipped"
        return "indexed"

    def index_pass(self, meta: dict, t_mono, t_wall, positions, model_sha256: str, encodings,
                   path: str | None = None, fingerprint: str | None = None,
                   seconds: float | None = None, replace: bool = False) -> str:
        """Add a pass with its frames and ``(N, E)`` encodings in ONE transaction.

        Returns ``"indexed"``, ``"replaced"`` (``replace`` and a different pass
        was there under this pass_id: its rows, all models' encodings, are
        gone) or ``"skipped"`` (the same pass is already indexed by this model).
        An unfinished pass of the same pass_id (a ``passes`` row without any
        ``indexed_passes`` marker) is deleted and written again.  Without
        ``replace`` a different pass under a known pass_id is refused
        (:class:`~edge.errors.IndexStoreError` naming both directories).
        Same or different is decided by ``fingerprint``; when the stored
        pass has none (migrated from schema version 1) by its frames.
        """
        rows = self._prepare_pass(meta, t_mono, t_wall, positions, path)
        model = self.model(model_sha256)
        packed = self._pack(rows.pass_id, model, len(rows.frames), encodings)
        with self.transaction():
            state, old = self.pass_state(rows, fingerprint)
            status = "indexed"
            if state == "same":
                if self.is_indexed(rows.pass_id, model_sha256):
                    return "skipped"
                if fingerprint and old["fingerprint"] is None:
                    self.conn.execute("UPDATE passes SET fingerprint = ? WHERE pass_id = ?",
                                      (fingerprint, rows.pass_id))
            else:
                if state == "different":
                    if not replace:
                        raise self._different_pass(old, path, fingerprint)
                    status = "replaced"
                if state in ("different", "unfinished"):
                    self._delete_pass(rows.pass_id)
                self._insert_pass(rows, fingerprint)
            self._write_encodings(rows.pass_id, model, packed, seconds)
        return status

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

    def unfinished_passes(self) -> list[str]:
        """Passes with frames but no ``indexed_passes`` marker (an interrupted older run)."""
        return [r[0] for r in self.conn.execute(
            "SELECT pass_id FROM passes WHERE pass_id NOT IN (SELECT pass_id FROM indexed_passes) "
            "ORDER BY pass_id")]

    def load_encodings(self, model_sha256: str, routes: list[str] | None = None,
                       exclude_passes: list[str] | tuple = (), sidecar: bool = False
                       ) -> EncodingSet:
        """Every encoding by ``model_sha256`` of completely indexed passes, in memory.

        ``routes`` restricts to those routes; ``exclude_passes`` leaves passes out
        (the pass being replayed, for instance).  What is loaded is checked:
        the catalog's checksum, and per pass the number of rows and their
        checksum against the ones stored when the pass was indexed; a damaged
        index raises :class:`~edge.errors.IndexStoreError` naming the file.

        ``sidecar``: take the rows from the rows sidecar beside the index
        (:mod:`edge.index.sidecar`: mapped, not copied; dense rows are then a
        read-only map, ``dense``, and a reader of chosen rows, ``sidecar``),
        written first from the checked rows of every pass when it is missing,
        stale or damaged; the rows are the same either way.  Off when
        ``EDGE_INDEX_SIDECAR=off``.
        """
        try:
            if sidecar and self._sidecar_serves(model_sha256):
                return self._load_from_sidecar(model_sha256, routes, exclude_passes)
            self.quick_check()
            return self._load_encodings(model_sha256, routes, exclude_passes)
        except sqlite3.DatabaseError as exc:
            raise IndexStoreError(_damage_message(self.path, [f"SQLite: {exc}"])) from exc

    def _sidecar_serves(self, model_sha256: str) -> bool:
        from edge.index.sidecar import sidecar_enabled

        return sidecar_enabled() and self.model(model_sha256) is not None

    def _load_from_sidecar(self, model_sha256, routes, exclude_passes) -> EncodingSet:
        from edge.index import sidecar

        problem = self.catalog_problem()
        if problem:
            raise IndexStoreError(_damage_message(self.path, [problem]))
        model = self.model(model_sha256)

        if codec.kind_for(model["encoding"]) == "dense":
            def stream_all(sink) -> EncodingSet:
                self.quick_check()
                return self._load_encodings(model_sha256, None, (), dense_sink=sink)

            def selected() -> EncodingSet:
                self.quick_check()
                return self._load_encodings(model_sha256, routes, exclude_passes)

            db = sidecar.load_dense_encodings(self, model, routes, exclude_passes, stream_all,
                                              selected, reopen=open_index)
            if db is None:
                raise self._no_rows_error(model_sha256, routes)
            return db

        def every_row() -> EncodingSet:
            self.quick_check()
            return self._load_encodings(model_sha256, None, ())

        db = sidecar.load_encodings(self, model, routes, exclude_passes, every_row,
                                     reopen=open_index)
        if db is None:
            raise self._no_rows_error(model_sha256, routes)
        return db

    def quick_check(self) -> None:
        """``PRAGMA quick_check`` of the whole file, if :func:`open_index` checked only the
        catalog's tables (``check="catalog"``); an :class:`IndexStoreError` when damaged."""
        if self.checked == "file":
            return
        _quick_check(self.conn, self.path)
        self.checked = "file"

    def _no_rows_error(self, model_sha256: str, routes) -> IndexStoreError:
        return IndexStoreError(
            f"index {self.path} has no complete passes encoded by model {model_sha256[:12]}"
            + (f" on routes {', '.join(routes)}" if routes else "")
            + "; add some with 'edge index add'")

    def _load_encodings(self, model_sha256, routes, exclude_passes, dense_sink=None
                        ) -> EncodingSet:
        """The checked rows (:meth:`load_encodings`).  ``dense_sink``: ``sink(i, blob)``
        takes row ``i``'s ``4 E`` bytes of a dense model in order instead of memory (the
        set's ``dense`` is then ``None``), for the rows sidecar."""
        problem = self.catalog_problem()
        if problem:
            raise IndexStoreError(_damage_message(self.path, [problem]))
        model = self.model(model_sha256)
        dim = int(model["dim"])
        kind = codec.kind_for(model["encoding"])
        excluded = {str(p) for p in exclude_passes}
        expected: dict[str, tuple[int, str]] = {}
        problems: list[str] = []
        for pass_id, n, checksum, route in self.conn.execute(
                "SELECT ip.pass_id, ip.n_frames, ip.checksum, p.route FROM indexed_passes ip "
                "LEFT JOIN passes p ON p.pass_id = ip.pass_id WHERE ip.model_sha256 = ?",
                (model_sha256,)):
            if route is None:
                problems.append(f"pass {pass_id} is marked indexed but has no passes row")
            elif (not routes or route in routes) and pass_id not in excluded:
                expected[pass_id] = (n, checksum)
        if problems:
            raise IndexStoreError(_damage_message(self.path, problems))
        where = ["e.model_sha256 = ?"]
        params: list = [model_sha256]
        if routes:
            where.append(f"p.route IN ({','.join('?' * len(routes))})")
            params += list(routes)
        if exclude_passes:
            where.append(f"p.pass_id NOT IN ({','.join('?' * len(exclude_passes))})")
            params += list(exclude_passes)
        sql = (
            "SELECT f.id, f.pass_id, p.route, f.idx, f.t_mono, f.t_wall, f.position_m, "
            "f.device_profile, e.kind, e.nnz, e.words, e.counts, e.vector "
            "FROM encodings e JOIN frames f ON f.id = e.frame_id "
            "JOIN passes p ON p.pass_id = f.pass_id "
            "JOIN indexed_passes ip ON ip.pass_id = p.pass_id AND ip.model_sha256 = e.model_sha256 "
            f"WHERE {' AND '.join(where)} ORDER BY p.route, p.pass_id, f.idx"
        )
        total = sum(n for n, _ in expected.values() if isinstance(n, int) and n > 0)
        meta_rows, words, values, bad = [], [], [], []
        dense = np.empty((total, dim), dtype=np.float32) \
            if kind == "dense" and dense_sink is None else None
        # Each pass's rows are contiguous: its checksum is computed by a worker
        # thread as soon as they are all read (hashlib releases the GIL), so the
        # hashing overlaps with reading the next passes, and rows are not kept.
        checks: dict[str, Future] = {}
        counts: dict[str, int] = {}
        current, current_id = None, None
        with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
            for r in self.conn.execute(sql, params):
                pass_id = r[1]
                if pass_id != current_id:
                    if current is not None:
                        checks[current_id] = pool.submit(current.hexdigest)
                        counts[current_id] = current.count
                    if pass_id in checks:
                        problems.append(f"the rows of pass {pass_id} are not contiguous")
                    current, current_id = codec.PassChecksum(offset=3), pass_id
                current.add_row(r)
                i = len(meta_rows)
                meta_rows.append((r[0], r[3], pass_id, r[2], r[6]))
                w, c, v = r[10], r[11], r[12]
                if kind == "dense":
                    if type(v) is bytes and len(v) == 4 * dim and i < total:
                        if dense is None:
                            dense_sink(i, v)
                        else:
                            dense[i] = np.frombuffer(v, dtype=codec.VALUE_DTYPE)
                    else:
                        bad.append(f"frame {r[0]} has a dense encoding of "
                                   f"{len(v) // 4 if type(v) is bytes else 0} values, model "
                                   f"{model_sha256[:12]} makes {dim}")
                elif type(w) is bytes and type(c) is bytes and len(w) == len(c):
                    words.append(w)
                    values.append(c)
                else:
                    words.append(b"")
                    values.append(b"")
                    bad.append(f"frame {r[0]} has an inconsistent sparse encoding")
            if current is not None:
                checks[current_id] = pool.submit(current.hexdigest)
                counts[current_id] = current.count
            current = None
            digests = {pass_id: f.result() for pass_id, f in checks.items()}
        for pass_id in sorted(digests.keys() - expected.keys(), key=str):
            problems.append(f"{counts[pass_id]} rows of pass {pass_id} were loaded, "
                            f"which is not marked indexed by model {model_sha256[:12]}")
        for pass_id, (n, checksum) in sorted(expected.items(), key=str):
            count = counts.get(pass_id, 0)
            if count != n:
                problems.append(f"pass {pass_id} has {count} encodings by model "
                                f"{model_sha256[:12]}, {n} were written")
            elif pass_id in digests and digests[pass_id] != checksum:
                problems.append(f"the {n} encoding rows of pass {pass_id} by model "
                                f"{model_sha256[:12]} do not match their checksum")
        problems += bad[:1]
        if problems:
            raise IndexStoreError(_damage_message(self.path, problems))
        if not meta_rows:
            raise self._no_rows_error(model_sha256, routes)
        out = EncodingSet(
            model=model, kind=kind, dim=dim,
            frame_ids=np.array([r[0] for r in meta_rows], dtype=np.int64),
            frame_idx=np.array([r[1] for r in meta_rows], dtype=np.int64),
            pass_ids=np.array([r[2] for r in meta_rows], dtype=object),
            routes=np.array([r[3] for r in meta_rows], dtype=object),
            positions=np.array([r[4] for r in meta_rows], dtype=np.float64),
        )
        if kind == "dense":
            out.dense = None if dense is None else dense[:len(meta_rows)]
        else:
            lengths = np.array([len(w) // 4 for w in words], dtype=np.int64)
            out.indptr = np.concatenate([[0], np.cumsum(lengths)])
            out.words = _blobs_end_to_end(words, codec.WORD_DTYPE)
            out.values = _blobs_end_to_end(values, codec.VALUE_DTYPE)
            if out.words.size != out.values.size or (out.words.size and out.words.max() >= dim):
                raise IndexStoreError(
                    f"index {self.path}: sparse encodings of model {model_sha256[:12]} are "
                    f"inconsistent with dimension {dim}; rebuild the index"
                )
        return out

    # -- checking --------------------------------------------------------
    def _catalog_index_problems(self) -> list[str]:
        """The catalog's small tables read through each of their indexes against the table."""
        out = []
        for table in schema.CATALOG_TABLES:
            info = self.conn.execute(f"PRAGMA table_info({table})").fetchall()
            cols = ", ".join(r[1] for r in sorted(info, key=lambda r: r[5]) if r[5]) or "rowid"
            plain = sorted(self.conn.execute(f"SELECT rowid, {cols} FROM {table} NOT INDEXED"))
            for name in self._indexes(table):
                through = sorted(self.conn.execute(
                    f"SELECT rowid, {cols} FROM {table} INDEXED BY {name}"))
                if through != plain:
                    out.append(f"the index {name} does not match the table {table}")
        return out

    def count_problems(self) -> tuple[list[str], list[str]]:
        """The cheap checks of ``edge index info``: ``(problems, notes)``.

        Problems: the catalog does not match its checksum; a pass's frames rows
        (counted through the table and through its index) differ from
        ``passes.n_frames``; a model's encoding rows per pass differ from what
        its ``indexed_passes`` marker says were written; rows belong to no pass.
        Notes: unfinished passes and partial encodings left by interrupted runs
        (``edge index add`` redoes them).
        """
        problems, notes = [], []
        problem = self.catalog_problem()
        if problem:
            problems.append(problem)
        passes = {r["pass_id"]: r["n_frames"] for r in self.passes()}
        problems += self._catalog_index_problems()
        # every frame counted (and its id and number summed) through the table and
        # through each of its indexes: a damaged index b-tree disagrees
        sums = "SELECT pass_id, count(*), sum(id), sum(idx) FROM frames {} GROUP BY pass_id"
        by_table = {r[0]: r[1:] for r in self.conn.execute(sums.format("NOT INDEXED"))}
        for name in self._indexes("frames"):
            by_index = {r[0]: r[1:] for r in self.conn.execute(sums.format(f"INDEXED BY {name}"))}
            if by_index != by_table:
                wrong = sorted(by_index.keys() ^ by_table.keys()
                               | {k for k in by_index.keys() & by_table.keys()
                                  if by_index[k] != by_table[k]}, key=str)
                problems.append(f"the index {name} does not match the table frames (passes "
                                f"{', '.join(map(str, wrong[:3]))})")
        for pass_id in sorted(passes.keys() | by_table.keys(), key=str):
            n = passes.get(pass_id)
            got = by_table.get(pass_id, (0,))[0]
            if n is None:
                problems.append(f"{got} frames rows belong to pass {pass_id!r}, which has "
                                f"no passes row")
            elif got != n:
                problems.append(f"pass {pass_id} has {got} frames rows, its passes row says {n}")
        enc_sums = ("SELECT model_sha256, count(*), sum(rowid) FROM encodings {} "
                    "GROUP BY model_sha256")
        seen = None
        for name in self._indexes("encodings"):
            got = dict((r[0], r[1:]) for r in self.conn.execute(
                enc_sums.format(f"INDEXED BY {name}")))
            if seen is not None and got != seen[1]:
                problems.append(f"the indexes {seen[0]} and {name} of the table encodings "
                                f"disagree")
            seen = (name, got)
        unfinished = self.unfinished_passes()
        for pass_id in unfinished:
            notes.append(f"pass {pass_id} is unfinished (an interrupted run): run "
                         f"'edge index add' on it again")
        markers: dict[tuple, int] = {}
        for pass_id, sha, n in self.conn.execute(
                "SELECT pass_id, model_sha256, n_frames FROM indexed_passes"):
            markers[(pass_id, sha)] = n
            if passes.get(pass_id) != n:
                problems.append(f"pass {pass_id} is marked indexed by model {str(sha)[:12]} "
                                f"with {n} frames, its passes row says {passes.get(pass_id)}")
        for m in self.models():
            sha = m["sha256"]
            per_pass = dict(self.conn.execute(
                "SELECT f.pass_id, count(*) FROM encodings e JOIN frames f ON f.id = e.frame_id "
                "WHERE e.model_sha256 = ? GROUP BY f.pass_id", (sha,)))
            total = self.conn.execute("SELECT count(*) FROM encodings WHERE model_sha256 = ?",
                                      (sha,)).fetchone()[0]
            for pass_id in sorted(per_pass.keys() | {p for p, s in markers if s == sha}, key=str):
                n, got = markers.get((pass_id, sha)), per_pass.get(pass_id, 0)
                if n is None:
                    if pass_id in passes:
                        notes.append(f"pass {pass_id} has {got} partial encodings by model "
                                     f"{sha[:12]} (an interrupted run): run 'edge index add' "
                                     f"with that model on it again")
                    else:
                        problems.append(f"{got} encodings by model {sha[:12]} belong to pass "
                                        f"{pass_id!r}, which has no passes row")
                elif got != n:
                    problems.append(f"pass {pass_id} has {got} encodings by model {sha[:12]}, "
                                    f"{n} were written")
            if total != sum(per_pass.values()):
                problems.append(f"model {sha[:12]} has {total} encoding rows, "
                                f"{sum(per_pass.values())} of them belong to frames")
        return problems, notes

    def _indexes(self, table: str) -> list[str]:
        """The names of ``table``'s indexes (its own and SQLite's automatic ones)."""
        return [r[0] for r in self.conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'index' AND tbl_name = ? ORDER BY name",
            (table,))]

    def verify(self, pass_dirs=(), fill_fingerprints: bool = True) -> tuple[list[str], list[str]]:
        """Every cross-check of ``edge index verify`` but ``integrity_check``: ``(problems, notes)``.

        Beyond :meth:`count_problems`: frame numbers 0..N-1 per pass; rows
        pointing to missing frames, models or passes; every marker's count and
        checksum recomputed from the rows; every encoding row against its
        model's kind and dimension; and the fingerprint of each pass directory
        in ``pass_dirs`` (or at the pass's stored path) against the stored one.
        A pass without a stored fingerprint (migrated from schema version 1)
        whose directory has the same frames gets it filled in, when nothing
        else is wrong and ``fill_fingerprints``.
        """
        problems, leftovers = self.count_problems()
        problems += leftovers     # unfinished passes and partial encodings: not a sound index
        notes: list[str] = []
        add = problems.append
        meta = self.meta()
        if meta.get("format") != schema.FORMAT:
            add(f"meta.format is {meta.get('format')!r}, not {schema.FORMAT!r}")
        if meta.get("schema_version") != str(schema.user_version(self.conn)):
            add(f"meta.schema_version is {meta.get('schema_version')!r} but the file's "
                f"user_version is {schema.user_version(self.conn)}")
        passes = {r["pass_id"]: r for r in self.passes()}
        models = {m["sha256"]: m for m in self.models()}
        routes = {r["route"] for r in self.routes()}
        for pass_id, r in passes.items():
            if r["route"] not in routes:
                add(f"pass {pass_id}: its route {r['route']!r} has no routes row")
        for pass_id, n, lo, hi, distinct in self.conn.execute(
                "SELECT pass_id, count(*), min(idx), max(idx), count(DISTINCT idx) "
                "FROM frames NOT INDEXED GROUP BY pass_id"):
            if pass_id in passes and (lo, hi, distinct) != (0, n - 1, n):
                add(f"pass {pass_id}: its {n} frames are numbered {lo}..{hi} with {distinct} "
                    f"distinct numbers, not 0..{n - 1}")
        markers = {(r[0], r[1]): (r[2], r[3]) for r in self.conn.execute(
            "SELECT pass_id, model_sha256, n_frames, checksum FROM indexed_passes")}
        for (pass_id, sha), (_, checksum) in sorted(markers.items(), key=str):
            if pass_id not in passes:
                add(f"pass {pass_id!r} is marked indexed by model {str(sha)[:12]} but has no "
                    f"passes row")
            if sha not in models:
                add(f"pass {pass_id} is marked indexed by model {str(sha)[:12]}, which has no "
                    f"models row")
            if not checksum:
                add(f"pass {pass_id}: its marker for model {str(sha)[:12]} has no checksum")
        orphans = self.conn.execute(
            "SELECT count(*) FROM encodings NOT INDEXED WHERE frame_id NOT IN "
            "(SELECT id FROM frames)").fetchone()[0]
        if orphans:
            add(f"{orphans} encoding rows belong to no frame")
        for sha, n in self.conn.execute(
                "SELECT model_sha256, count(*) FROM encodings NOT INDEXED WHERE model_sha256 "
                "NOT IN (SELECT sha256 FROM models) GROUP BY model_sha256"):
            add(f"{n} encoding rows belong to model {str(sha)[:12]}, which has no models row")
        n_rows = 0
        for sha, model in models.items():
            try:
                dim, kind = int(model["dim"]), codec.kind_for(str(model["encoding"]))
            except (TypeError, ValueError):
                add(f"model {str(sha)[:12]}: dimension {model['dim']!r} or encoding "
                    f"{model['encoding']!r} is not valid")
                continue
            checks: dict[str, codec.PassChecksum] = {}
            bad: dict[str, list] = {}
            for pass_id, idx, t_mono, t_wall, pos, prof, ekind, nnz, w, c, v in self.conn.execute(
                    "SELECT f.pass_id, f.idx, f.t_mono, f.t_wall, f.position_m, f.device_profile, "
                    "e.kind, e.nnz, e.words, e.counts, e.vector FROM encodings e JOIN frames f "
                    "ON f.id = e.frame_id WHERE e.model_sha256 = ? ORDER BY f.pass_id, f.idx",
                    (sha,)):
                n_rows += 1
                check = checks.get(pass_id)
                if check is None:
                    check = checks[pass_id] = codec.PassChecksum()
                check.add(idx, t_mono, t_wall, pos, prof, ekind, nnz, w, c, v)
                why = _row_problem(kind, dim, ekind, nnz, w, c, v)
                if why:
                    bad.setdefault(pass_id, []).append((idx, why))
            for pass_id, check in sorted(checks.items(), key=str):
                marker = markers.get((pass_id, sha))
                if marker is None:
                    continue  # partial encodings: a note of count_problems
                if check.count == marker[0] and check.hexdigest() != marker[1]:
                    add(f"pass {pass_id}: its {check.count} encoding rows by model {sha[:12]} "
                        f"do not match their checksum")
            for pass_id, rows in sorted(bad.items(), key=str):
                add(f"pass {pass_id}: {len(rows)} encoding row(s) by model {sha[:12]} do not "
                    f"fit the model ({kind}, E={dim}); frame {rows[0][0]}: {rows[0][1]}")
        notes.append(f"{len(passes)} passes, {sum(r['n_frames'] for r in passes.values())} "
                     f"frames, {n_rows} encodings of {len(models)} model(s) checked")
        fill = self._check_fingerprints(passes, pass_dirs, problems, notes)
        if fill and not problems and fill_fingerprints:
            with self.transaction():
                self.conn.executemany("UPDATE passes SET fingerprint = ? WHERE pass_id = ?",
                                      [(fp, pid) for pid, fp in fill])
            notes.append(f"fingerprints of {len(fill)} pass(es) migrated from schema version 1 "
                         f"filled in from their directories")
        return problems, notes

    def _check_fingerprints(self, passes: dict, pass_dirs, problems: list, notes: list) -> list:
        from edge.errors import EdgeError
        from edge.index.provenance import provenance
        from edge.passes import open_pass, pass_fingerprint

        given = {}
        for d in pass_dirs:
            try:
                with open_pass(d) as reader:
                    given[str(reader.meta.get("pass_id") or Path(d).stem)] = Path(d)
            except (EdgeError, OSError, sqlite3.Error) as exc:
                problems.append(f"pass directory {d} cannot be read ({exc})")
        fill, checked, unchecked = [], 0, []
        for pass_id, row in passes.items():
            d = given.pop(pass_id, None)
            if d is None and row["path"] and Path(row["path"]).is_dir():
                d = Path(row["path"])
            if d is None:
                unchecked.append(pass_id)
                continue
            try:
                with open_pass(d) as reader:
                    fp = pass_fingerprint(reader)
                    same = None
                    if not row["fingerprint"]:
                        meta = dict(reader.meta, pass_id=pass_id)
                        rows = self._prepare_pass(meta, reader.times(), reader.wall_times(),
                                                  reader.positions(), str(d))
                        same = self._same_content(row, rows)
            except (EdgeError, OSError, sqlite3.Error) as exc:
                problems.append(f"pass {pass_id}: its directory {d} cannot be read ({exc})")
                continue
            checked += 1
            walk = provenance(row)
            if walk is not None:   # a grown pass: its directory is the walk it was cut from
                if fp != walk.get("from_fingerprint"):
                    problems.append(
                        f"pass {pass_id}: the walk it was grown from, {d}, has fingerprint "
                        f"{fp[:12]}, the index holds {str(walk.get('from_fingerprint'))[:12]} (the "
                        f"walk changed since it was grown); remove it with 'edge site shrink "
                        f"--pass {pass_id}' and grow the walk again")
            elif row["fingerprint"] and fp != row["fingerprint"]:
                problems.append(
                    f"pass {pass_id}: its directory {d} has fingerprint {fp[:12]}, the index "
                    f"holds {row['fingerprint'][:12]} (the pass changed or was recorded again "
                    f"since it was indexed); index it again with 'edge index add --replace {d}'")
            elif same is False:
                problems.append(
                    f"pass {pass_id}: its directory {d} holds other frames than the index "
                    f"(the pass changed or was recorded again since it was indexed); index it "
                    f"again with 'edge index add --replace {d}'")
            elif same:
                fill.append((pass_id, fp))
        notes.append(f"{checked} pass fingerprint(s) checked against their directories"
                     + (f"; not checked (directory not found, give it with --passes): "
                        f"{', '.join(sorted(unchecked))}" if unchecked else ""))
        for pass_id, d in sorted(given.items()):
            notes.append(f"{d}: pass {pass_id} is not in the index")
        return fill


def _blobs_end_to_end(blobs: list[bytes], dtype: np.dtype) -> np.ndarray:
    """The values of ``blobs`` end to end as one writable array; the list is emptied on the
    way (each blob freed once copied), so the rows are never held twice."""
    out = np.empty(sum(len(b) for b in blobs) // dtype.itemsize, dtype)
    view = memoryview(out).cast("B")
    at = view.nbytes
    while blobs:
        blob = blobs.pop()
        view[at - len(blob):at] = blob
        at -= len(blob)
    return out


def _row_problem(kind, dim, ekind, nnz, words, counts, vector) -> str | None:
    """Why an encoding row does not fit its model's storage kind and dimension, or ``None``."""
    if ekind != kind:
        return f"stored as {ekind!r}, the model's encoding is stored {kind!r}"
    if kind == "dense":
        if type(vector) is not bytes or len(vector) != 4 * dim or words is not None \
                or counts is not None:
            size = len(vector) if isinstance(vector, bytes | str) else None
            return f"a vector of {size} bytes, expected {4 * dim}"
        if nnz != dim:
            return f"nnz {nnz!r}, expected {dim}"
        return None
    if type(words) is not bytes or type(counts) is not bytes or vector is not None:
        return "words or counts are missing or not blobs"
    if not (type(nnz) is int and len(words) == len(counts) == 4 * nnz):
        return f"{len(words)} bytes of words and {len(counts)} of counts for nnz {nnz!r}"
    w = np.frombuffer(words, dtype=codec.WORD_DTYPE)
    if w.size and (int(w[-1]) >= dim or (w.size > 1 and not (np.diff(w.astype(np.int64)) > 0).all())):
        return f"word ids not ascending below {dim}"
    return None


def integrity_problems(conn: sqlite3.Connection, limit: int = 10) -> list[str]:
    """``PRAGMA integrity_check`` as problem lines (at most ``limit``, then a count)."""
    lines = [ln for r in conn.execute("PRAGMA integrity_check").fetchall()
             for ln in str(r[0]).splitlines() if ln.strip() and "***" not in ln]
    if lines == ["ok"]:
        return []
    out = [f"integrity_check: {ln}" for ln in lines[:limit]]
    if len(lines) > limit:
        out.append(f"integrity_check: ... and {len(lines) - limit} more")
    return out


#: SQLite's primary result codes of failures of the storage rather than of the file.
SQLITE_READONLY, SQLITE_IOERR, SQLITE_FULL, SQLITE_CANTOPEN = 8, 10, 13, 14


def _unwritable_because(path: Path) -> str | None:
    """Why the index file ``path`` (or the journal beside it) cannot be written, if the
    filesystem tells: read-only, a missing folder, no permission, no space left."""
    folder = path.parent
    try:
        st = os.statvfs(folder)
    except OSError:
        st = None
    if st is not None and st.f_flag & os.ST_RDONLY:
        return (f"the filesystem of {folder} is read-only; write the index somewhere else or "
                "remount it read-write")
    if not folder.is_dir():
        return f"its folder {folder} does not exist (or is not a folder); check the path"
    if path.exists() and not os.access(path, os.W_OK):
        return "the file is read-only (permission denied); check its owner and mode"
    if not os.access(folder, os.W_OK | os.X_OK):
        return (f"its folder {folder} cannot be written (permission denied; SQLite writes a "
                "journal beside the file); check the folder's owner and mode")
    if st is not None and st.f_bavail == 0:
        return f"the disk is full (no space left on {folder}); free some space (df -h) and run again"
    return None


def storage_error(path: Path, exc: sqlite3.Error) -> IndexStoreError | None:
    """An :class:`IndexStoreError` naming the real cause when ``exc`` is a failure of the
    storage (SQLITE_FULL, SQLITE_READONLY, SQLITE_CANTOPEN, SQLITE_IOERR) rather than damage
    of the file; ``None`` otherwise."""
    code = getattr(exc, "sqlite_errorcode", None)
    primary = code & 0xFF if isinstance(code, int) else None
    text = str(exc)
    if primary == SQLITE_FULL or "disk is full" in text:
        return IndexStoreError(
            f"index file {path}: the disk is full ({text}); free some space (df -h) and run "
            "again (what was committed before is kept)")
    if primary not in (SQLITE_READONLY, SQLITE_CANTOPEN, SQLITE_IOERR):
        return None
    why = _unwritable_because(path)
    if primary == SQLITE_READONLY:
        return IndexStoreError(f"index file {path} cannot be written ({text}): "
                               + (why or "the file or its folder is read-only; check their "
                                         "owner and mode, or the mount"))
    if primary == SQLITE_CANTOPEN:
        return IndexStoreError(f"index file {path} cannot be opened ({text}): "
                               + (why or "check that its folder exists and can be read and "
                                         "written"))
    return IndexStoreError(f"index file {path}: input/output error ({text}): "
                           + (why or "the storage may be failing; check it (dmesg)"))


def _connect(path: Path) -> sqlite3.Connection:
    """A connection in autocommit mode: every transaction of the index is explicit."""
    conn = sqlite3.connect(str(path), isolation_level=None)
    conn.execute("PRAGMA synchronous = FULL")
    return conn


def verify_index(path: str | Path, pass_dirs=()) -> tuple[list[str], list[str]]:
    """Check the index file ``path`` completely: ``(problems, notes)``; sound when no problems.

    ``PRAGMA integrity_check`` first (every page and index of the file), then
    :meth:`Index.verify`.  A damaged or unreadable file gives problems, not
    exceptions.  A file of an older schema is migrated first when it is sound.
    """
    path = Path(path)
    if not path.is_file():
        raise IndexStoreError(f"index file {path} does not exist (or is not a file)")
    problems: list[str] = []
    if path.stat().st_size == 0:
        return ["the file is empty (0 bytes): not an index; remove it to start a new index or "
                "restore a backup"], []
    try:
        conn = _connect(path)
    except sqlite3.Error as exc:
        storage = storage_error(path, exc)
        if storage is not None:
            raise storage from exc
        return [f"not a readable SQLite database ({exc})"], []
    try:
        try:
            problems += integrity_problems(conn)
            version = schema.user_version(conn)
        except sqlite3.DatabaseError as exc:
            return [f"not a readable SQLite database ({exc})"], []
        if version != schema.SCHEMA_VERSION:
            if problems or version == 0 or version > schema.SCHEMA_VERSION:
                problems.append(f"schema version {version}; this edge checks version "
                                f"{schema.SCHEMA_VERSION} files (older sound ones are migrated)")
                return problems, []
            conn.close()
            conn = None
            try:
                ix = open_index(path)
            except IndexStoreError as exc:
                return [str(exc)], []
        else:
            ix = Index(path, conn)
            conn = None
        with ix:
            try:
                more, notes = ix.verify(pass_dirs, fill_fingerprints=not problems)
            except (sqlite3.Error, IndexStoreError, ValueError, TypeError) as exc:
                more, notes = [f"the checks stopped: {type(exc).__name__}: {exc}"], []
        return problems + more, notes
    finally:
        if conn is not None:
            conn.close()


def _quick_check(conn: sqlite3.Connection, path: Path, tables=None) -> None:
    """``PRAGMA quick_check`` of the file, or of ``tables`` only (and their indexes);
    an :class:`IndexStoreError` naming ``path`` when it finds damage."""
    check = []
    for table in tables or (None,):
        check += conn.execute("PRAGMA quick_check" + (f"({table})" if table else "")).fetchall()
    check = [r for r in check if r != ("ok",)]
    if check:
        lines = [ln for r in check for ln in str(r[0]).splitlines() if "***" not in ln]
        detail = "; ".join(lines[:2]) + (f"; ... {len(lines) - 2} more" if len(lines) > 2 else "")
        raise IndexStoreError(
            f"index file {path} is damaged (quick_check: {detail}); rebuild it with "
            f"'edge index add' or restore a backup"
        )


def open_index(path: str | Path, create: bool = False, check: str = "file") -> Index:
    """Open (or with ``create=True`` create) the index file ``path``.

    Raises :class:`~edge.errors.IndexStoreError` naming the file when it is
    missing, not SQLite, damaged (``PRAGMA quick_check``; ``integrity_check``
    before a migration, which computes checksums from the stored rows), not
    an edge index, or of a newer schema.

    ``check="catalog"`` runs ``quick_check`` on the catalog's tables only
    (``edge.index.schema.CATALOG_TABLES``: milliseconds instead of reading the
    whole file, 0.8 s for 100,000 HA-4000 frames), for a reader of the rows
    sidecar; :meth:`Index.quick_check` checks the rest before any row is read
    from SQLite.  A file to be migrated or written is always checked whole.
    """
    if check not in ("file", "catalog"):
        raise ValueError(f"open_index: check must be 'file' or 'catalog', not {check!r}")
    path = Path(path)
    if create:
        check = "file"
    if not path.exists() and not create:
        raise IndexStoreError(
            f"index file {path} does not exist; build it with 'edge index add PASS... "
            f"--index {path} --model MODEL'"
        )
    if path.is_dir():
        raise IndexStoreError(f"index path {path} is a directory; give a .sqlite file name")
    if create and not path.exists():
        _create_new(path)
    elif create:
        from edge.atomic import remove_stale_temporaries

        remove_stale_temporaries(path)   # of a creation killed after its link
    if path.is_file() and path.stat().st_size == 0:
        # edge never leaves an empty index (a new one appears complete, by a rename): an
        # existing empty file was cut short or replaced; it must not become a new index
        # holding only what is added now
        raise IndexStoreError(
            f"index file {path} is empty (0 bytes); remove it to start a new index or "
            f"restore a backup")
    conn = None
    try:
        conn = _connect(path)
        _quick_check(conn, path, schema.CATALOG_TABLES if check == "catalog" else None)
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        version = schema.user_version(conn)
        if version == 0 and tables:
            raise IndexStoreError(
                f"{path} is an SQLite file but not an edge index (tables: "
                f"{', '.join(sorted(tables))}); choose another --index file"
            )
        if version == 0 and not create:
            raise IndexStoreError(
                f"index file {path} is an SQLite file without any table, not an edge index; "
                f"remove it to build a new index with 'edge index add', or restore a backup")
        conn.execute("PRAGMA foreign_keys = ON")
        if version == 0:
            # dense encodings are blobs of 1-140 kB: larger pages mean shorter overflow chains
            conn.execute("PRAGMA page_size = 16384")
            conn.execute("VACUUM")
        elif version < schema.SCHEMA_VERSION:
            if check == "catalog":
                _quick_check(conn, path)
                check = "file"
            damage = integrity_problems(conn, limit=2)
            if damage:
                raise IndexStoreError(
                    f"index file {path} is damaged ({'; '.join(damage)}); it cannot be migrated "
                    f"to schema version {schema.SCHEMA_VERSION}: rebuild it with 'edge index "
                    f"add' or restore a backup")
        schema.migrate(conn, str(path))
        fmt = conn.execute("SELECT value FROM meta WHERE key = 'format'").fetchone()
        if fmt is None or fmt[0] != schema.FORMAT:
            raise IndexStoreError(
                f"{path} is not an edge index (no meta.format = {schema.FORMAT!r})")
    except sqlite3.Error as exc:
        if conn is not None:
            conn.close()
        storage = storage_error(path, exc)
        if storage is not None:
            raise storage from exc
        raise IndexStoreError(
            f"index file {path} is not a readable SQLite database ({exc}); "
            f"rebuild it with 'edge index add' or restore a backup"
        ) from exc
    except BaseException:
        if conn is not None:
            conn.close()
        raise
    return Index(path, conn, checked=check)


def _create_new(path: Path) -> None:
    """Create a new, empty edge index at ``path`` (which does not exist), atomically.

    The tables and ``meta`` are written to a temporary file beside ``path``
    (``.<name>.<pid>-<token>.tmp.sqlite``), which is fsynced and then linked
    to ``path``: a run killed on the way, or stopped by a full disk, leaves
    no file at ``path`` (only a temporary that the next run removes), never
    an empty or half-made one.  If another process created ``path`` in the
    meantime, its file is kept.
    """
    from edge.atomic import (
        ensure_parent_folders,
        fsync_directory,
        remove_stale_temporaries,
        temporary_for,
    )

    ensure_parent_folders(path)
    remove_stale_temporaries(path)
    tmp = temporary_for(path)
    try:
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
        except OSError as exc:
            # named by the index file, not the hidden temporary
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        conn = _connect(tmp)
        try:
            # dense encodings are blobs of 1-140 kB: larger pages mean shorter overflow chains
            conn.execute("PRAGMA page_size = 16384")
            schema.migrate(conn, str(path))
        except sqlite3.Error as exc:
            raise (storage_error(path, exc) or IndexStoreError(
                f"index file {path} could not be created (SQLite: {exc})")) from exc
        finally:
            conn.close()
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass  # created by another process meanwhile: that one is the index
        except OSError:
            if not path.exists():  # a filesystem without hard links
                os.replace(tmp, path)
        fsync_directory(path.parent)
    finally:
        for leftover in (tmp, tmp.with_name(tmp.name + "-journal")):
            with contextlib.suppress(OSError):
                leftover.unlink()
