"""The rows sidecar: one model's sparse encodings of an index as flat arrays, mapped at start.

Loading an index's rows from SQLite means reading every blob through Python
(about 10 s and 700 MB for 100,000 HA-4000 frames).  The sidecar keeps the
same rows, already flattened, in one file beside the index::

    <index>.<model sha256, 12 digits>.rows

which the next start maps into memory (:mod:`mmap`) instead: the arrays are
not copied, and only the pages a query touches become resident (a projected
or windowed query reads the few rows it re-ranks).

The index owns the file.  It is keyed by the index's content
(:func:`content_key`: the model's ``models`` row and, for each pass indexed
by that model, its ``passes`` and ``indexed_passes`` facts: route, frame
counts, fingerprint, the rows' checksum and when they were written), all of
them in the catalog that ``meta.catalog_sha256`` covers, so adding,
replacing or removing a pass makes the sidecar stale.  At open it is
trusted only when its header names that key and every byte of its arrays
matches the CRC-32 recorded for it (read in 4 MiB blocks by two threads,
not mapped: about 0.3 s for 100,000 frames on one x86 core).  A missing,
stale, truncated or damaged sidecar is never used: the rows are loaded from
SQLite with every check of :meth:`edge.index.store.Index.load_encodings`,
and the sidecar is written again from them (a temporary file renamed over
it, :mod:`edge.atomic`).  A folder that cannot take it costs a warning and
the slow load at every start, never an answer.

The file is an :mod:`edge.index.arrayfile` (a JSON header holding the key and
the passes' row spans, then the arrays, every 4 MiB block under a CRC-32).
Arrays: ``frame_ids, frame_idx (N,) int64``, ``positions (N,) float64``,
``inv_norms (N,) float32`` (:func:`inverse_row_norms`), ``indptr (N+1,)
int64``, ``words (nnz,)`` (``uint16`` when the model has at most 65,536
words, else ``uint32``) and ``values (nnz,) float32``, as stored.  Dense
encodings (VLAD, LW_COLOR) are not kept in a sidecar.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.index.arrayfile import ArrayFile, open_array_file, pread_into, write_array_file
from edge.index.store import EncodingSet

FORMAT = "edge-index-rows/1"
#: Environment variable that switches the sidecar off (``off``): every start reads SQLite.
ENV_SWITCH = "EDGE_INDEX_SIDECAR"


def sidecar_enabled() -> bool:
    """Whether ``EDGE_INDEX_SIDECAR`` leaves the sidecar on (anything but ``off``/``0``/``no``)."""
    return os.environ.get(ENV_SWITCH, "").strip().lower() not in ("off", "0", "no", "false")


def sidecar_path(index_path: str | Path, model_sha256: str) -> Path:
    """``<index>.<sha12>.rows`` beside ``index_path``."""
    index_path = Path(index_path)
    return index_path.with_name(f"{index_path.name}.{model_sha256[:12]}.rows")


def inverse_row_norms(indptr: np.ndarray, values: np.ndarray, block: int = 8192) -> np.ndarray:
    """``(N,) float32`` inverse L2 norms of the sparse rows (norms summed in float64; 0 for a
    row of norm 0), block by block so temporary memory is bounded by ``block`` rows.

    ``values[indptr[i]:indptr[i+1]] * inv[i]`` (float32) are row ``i``'s normalised values,
    the rows :class:`edge.index.fast.ProjectedMatcher` scores.
    """
    indptr = np.asarray(indptr, np.int64)
    n = indptr.size - 1
    out = np.zeros(n, np.float32)
    for r0 in range(0, n, block):
        r1 = min(n, r0 + block)
        lo, hi = int(indptr[r0]), int(indptr[r1])
        if hi == lo:
            continue
        lens = np.diff(indptr[r0:r1 + 1])
        full = lens > 0  # a segment of reduceat per row that has values
        sq = np.add.reduceat(np.square(values[lo:hi], dtype=np.float64),
                             indptr[r0:r1][full] - lo)
        inv = np.divide(1.0, np.sqrt(sq), out=np.zeros_like(sq), where=sq > 0)
        out[r0:r1][full] = inv
    return out


# -- the key -------------------------------------------------------------------
def content_key(conn, model: dict) -> tuple[str, bool]:
    """``(sha256 hex, sound)``: the key of the rows of ``model`` (a ``models`` row) in the
    index ``conn``; ``sound`` is ``False`` when a pass is marked indexed without a
    ``passes`` row (damage :meth:`Index.load_encodings` reports)."""
    rows = conn.execute(
        "SELECT ip.pass_id, p.route, p.n_frames, p.fingerprint, ip.n_frames, ip.checksum, "
        "ip.t_wall_done FROM indexed_passes ip LEFT JOIN passes p ON p.pass_id = ip.pass_id "
        "WHERE ip.model_sha256 = ? ORDER BY ip.pass_id", (model["sha256"],)).fetchall()
    h = hashlib.sha256(FORMAT.encode())
    h.update(json.dumps([sorted(model.items()), rows], default=repr,
                        separators=(",", ":")).encode("utf-8", "surrogatepass"))
    return h.hexdigest(), all(r[1] is not None for r in rows)


# -- the rows, mapped or in memory ----------------------------------------------
@dataclass(frozen=True)
class PassSpan:
    """A pass's rows: ``rows[first:first + count]``."""

    pass_id: str
    route: str
    first: int
    count: int


@dataclass(frozen=True)
class RowFacts:
    """What the sidecar knows of the rows of an :class:`EncodingSet` (its ``sidecar``).

    content_key : sha256 hex naming exactly these rows (the sidecar's key and the passes
        selected); :func:`edge.index.fast.projection_fingerprint` uses it instead of
        hashing the rows.
    inv_norms : ``(N,) float32`` :func:`inverse_row_norms` of the rows.
    value_min : the smallest stored value (``None`` without values).
    read_rows : ``read_rows(rows (R,) int) -> (lengths (R,) int64, words, values)``: the
        words and values of those rows, concatenated in the order given, read from the
        file (``os.pread``) rather than through the mapping, so a query's few rows do not
        make the pages around them resident in the process.
    keep : ``keep(name, version, build) -> dict of arrays``: arrays a matcher derives from
        exactly these rows (``build()`` makes them), kept beside the sidecar
        (:func:`keep_derived`) and mapped from there at the next start.
    """

    content_key: str
    inv_norms: np.ndarray
    value_min: float | None
    read_rows: object
    keep: object = None


class Rows:
    """One model's rows (every indexed pass, in the index's row order) and what to select.

    ``arrays``: ``frame_ids, frame_idx, positions, inv_norms, indptr, words, values``
    (``words`` and ``values`` mapped read-only from a sidecar, the others copied; or all
    in memory); ``passes``: :class:`PassSpan` s; ``file``: the opened sidecar
    (:class:`edge.index.arrayfile.ArrayFile`) and ``path``, ``None`` for rows in memory.
    """

    def __init__(self, key: str, kind: str, dim: int, passes: list[PassSpan],
                 value_min: float | None, arrays: dict[str, np.ndarray],
                 file: ArrayFile | None = None, path: Path | None = None) -> None:
        self.key, self.kind, self.dim = key, kind, dim
        self.passes, self.value_min, self.arrays = passes, value_min, arrays
        self.file, self.path = file, path

    @classmethod
    def from_encodings(cls, key: str, db: EncodingSet) -> Rows:
        """The rows of a loaded (sparse) :class:`EncodingSet` of every pass of its model."""
        passes, start = [], 0
        ids = db.pass_ids
        for i in range(1, len(db) + 1):
            if i == len(db) or ids[i] != ids[start]:
                passes.append(PassSpan(str(ids[start]), str(db.routes[start]), start, i - start))
                start = i
        words = db.words.astype(_word_dtype(db.dim), copy=False)
        values = np.asarray(db.values, np.float32)
        arrays = {"frame_ids": np.asarray(db.frame_ids, np.int64),
                  "frame_idx": np.asarray(db.frame_idx, np.int64),
                  "positions": np.asarray(db.positions, np.float64),
                  "inv_norms": inverse_row_norms(db.indptr, values),
                  "indptr": np.asarray(db.indptr, np.int64), "words": words, "values": values}
        vmin = float(values.min()) if values.size else None
        return cls(key, db.kind, db.dim, passes, vmin, arrays)

    def read(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lengths, words, values)`` of the rows ``rows`` (indices into all rows)."""
        rows = np.asarray(rows, np.int64)
        ptr = self.arrays["indptr"]
        lo, hi = ptr[rows], ptr[rows + 1]
        lens = hi - lo
        words, values = self.arrays["words"], self.arrays["values"]
        if self.file is None:
            idx = np.arange(int(lens.sum())) + np.repeat(lo - (np.cumsum(lens) - lens), lens)
            return lens, words[idx], values[idx]
        w_out = np.empty(int(lens.sum()), words.dtype)
        v_out = np.empty(w_out.size, values.dtype)
        fd, w_off, v_off = self.file.fd, self.file.offsets["words"], self.file.offsets["values"]
        wb, vb = memoryview(w_out).cast("B"), memoryview(v_out).cast("B")
        ws, vs = words.dtype.itemsize, values.dtype.itemsize
        at = 0
        for a, b in zip(lo.tolist(), hi.tolist(), strict=True):
            n = b - a
            if n:
                pread_into(fd, wb[at * ws:(at + n) * ws], w_off + a * ws)
                pread_into(fd, vb[at * vs:(at + n) * vs], v_off + a * vs)
            at += n
        return lens, w_out, v_out

    def select(self, model: dict, routes, exclude_passes) -> EncodingSet | None:
        """The :class:`EncodingSet` of the passes on ``routes`` (all when empty) but
        ``exclude_passes``, in row order; ``None`` when no pass is left."""
        excluded = {str(p) for p in exclude_passes}
        keep = [p for p in self.passes
                if (not routes or p.route in routes) and p.pass_id not in excluded]
        if not keep:
            return None
        a = self.arrays
        runs: list[list[int]] = []  # [first, end) of contiguous rows
        for p in keep:
            if runs and runs[-1][1] == p.first:
                runs[-1][1] = p.first + p.count
            else:
                runs.append([p.first, p.first + p.count])
        ptr = a["indptr"]
        scalars = ("frame_ids", "frame_idx", "positions", "inv_norms")
        if len(runs) == 1:
            r0, r1 = runs[0]
            take = {name: np.array(a[name][r0:r1]) for name in scalars}
            indptr = ptr[r0:r1 + 1] - ptr[r0]
            words = a["words"][int(ptr[r0]):int(ptr[r1])]
            values = a["values"][int(ptr[r0]):int(ptr[r1])]
            chosen = np.arange(r0, r1)
        else:
            take = {name: np.concatenate([a[name][r0:r1] for r0, r1 in runs]) for name in scalars}
            lengths = np.concatenate([np.diff(ptr[r0:r1 + 1]) for r0, r1 in runs])
            indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
            words = np.concatenate([a["words"][int(ptr[r0]):int(ptr[r1])] for r0, r1 in runs])
            values = np.concatenate([a["values"][int(ptr[r0]):int(ptr[r1])] for r0, r1 in runs])
            chosen = np.concatenate([np.arange(r0, r1) for r0, r1 in runs])
        counts = [p.count for p in keep]
        pass_ids = np.repeat(np.array([p.pass_id for p in keep], dtype=object), counts)
        route_of = np.repeat(np.array([p.route for p in keep], dtype=object), counts)
        key = hashlib.sha256(json.dumps([self.key, [p.pass_id for p in keep]]).encode())
        content = key.hexdigest()
        facts = RowFacts(content, take["inv_norms"], self.value_min,
                         lambda rows: self.read(chosen[np.asarray(rows, np.int64)]),
                         lambda name, version, build: keep_derived(
                             self.path, name, f"{content}/{version}", build))
        return EncodingSet(
            model=model, kind=self.kind, dim=self.dim, frame_ids=take["frame_ids"],
            frame_idx=take["frame_idx"], pass_ids=pass_ids, routes=route_of,
            positions=take["positions"], indptr=indptr, words=words, values=values,
            sidecar=facts)


def _word_dtype(dim: int) -> np.dtype:
    return np.dtype("<u2") if dim <= 1 << 16 else np.dtype("<u4")


# -- writing and reading --------------------------------------------------------
_NAMES = ("frame_ids", "frame_idx", "positions", "inv_norms", "indptr", "words", "values")


def write_sidecar(path: str | Path, rows: Rows, model_sha256: str) -> None:
    """Write ``rows`` to ``path`` atomically (a temporary file renamed over it).

    Raises :class:`OSError` as the filesystem does (the caller warns and goes on).
    """
    header = {"key": rows.key, "model_sha256": model_sha256, "kind": rows.kind,
              "dim": rows.dim, "rows": int(rows.arrays["frame_ids"].size),
              "passes": [[p.pass_id, p.route, p.first, p.count] for p in rows.passes],
              "value_min": rows.value_min}
    write_array_file(path, FORMAT, header, {n: rows.arrays[n] for n in _NAMES})


def open_sidecar(path: str | Path, key: str) -> tuple[Rows | None, str]:
    """``(rows, "ok")`` when ``path`` holds the rows of ``key``, whole and undamaged;
    otherwise ``(None, why)`` with ``why`` ``"missing"``, ``"stale"`` (another key or
    format) or ``"damaged: ..."``.  Never raises for the file's content."""
    f, why = open_array_file(path, FORMAT, key)
    if f is None:
        return None, why
    try:
        header, arrays = f.header, dict(f.arrays)
        for name in _NAMES[:5]:
            arrays[name] = np.array(arrays[name])  # small: in memory, writable
        n = int(header["rows"])
        passes = [PassSpan(str(p), str(r), int(a), int(c)) for p, r, a, c in header["passes"]]
        if set(arrays) != set(_NAMES) or sum(p.count for p in passes) != n or \
                arrays["indptr"].shape != (n + 1,) or \
                not int(arrays["indptr"][-1]) == arrays["words"].size == arrays["values"].size:
            return None, "damaged: its arrays do not fit together"
        vmin = header["value_min"]
        return Rows(key, str(header["kind"]), int(header["dim"]), passes,
                    None if vmin is None else float(vmin), arrays, file=f,
                    path=Path(path)), "ok"
    except (KeyError, TypeError, ValueError) as exc:
        return None, f"damaged: {type(exc).__name__}: {exc}"


DERIVED_FORMAT = "edge-index-derived/1"


def derived_path(rows_path: Path, name: str) -> Path:
    """``<index>.<sha12>.<name>`` beside the rows sidecar ``<index>.<sha12>.rows``."""
    return rows_path.with_suffix(f".{name}")


def keep_derived(rows_path: Path | None, name: str, key: str, build) -> dict[str, np.ndarray]:
    """The arrays ``build()`` makes from the rows of a sidecar, kept in
    :func:`derived_path` under ``key`` (the rows' content key and the builder's version):
    mapped from there when the file is whole and of this key, else built and written
    (atomically; a folder that cannot take it costs a warning).  Rows in memory
    (``rows_path`` ``None``) are built every time."""
    if rows_path is None:
        return build()
    path = derived_path(rows_path, name)
    f, why = open_array_file(path, DERIVED_FORMAT, key)
    if f is not None:
        return dict(f.arrays)
    if why.startswith("damaged"):
        print(f"edge: warning: {path} is {why}; it is built again", file=sys.stderr)
    arrays = build()
    try:
        write_array_file(path, DERIVED_FORMAT, {"key": key}, arrays)
    except OSError as exc:
        print(f"edge: warning: cannot keep {path} ({exc.strerror or exc}); it will be built "
              "again at the next start", file=sys.stderr)
        return arrays
    f, _ = open_array_file(path, DERIVED_FORMAT, key)
    return dict(f.arrays) if f is not None else arrays


# -- the index's loading path ------------------------------------------------------
def load_encodings(ix, model: dict, routes, exclude_passes, load_all) -> EncodingSet | None:
    """The rows of ``model`` from its sidecar beside ``ix.path`` (written first when missing,
    stale or damaged, from ``load_all()``: every pass's rows, loaded and checked from SQLite).

    Returns ``None`` when no pass is selected (the caller raises its error).  Sparse
    encodings only (the caller loads dense ones from SQLite).
    """
    key, sound = content_key(ix.conn, model)
    path = sidecar_path(ix.path, model["sha256"])
    rows, why = open_sidecar(path, key) if sound else (None, "unsound")
    if rows is None:
        if why.startswith("damaged"):
            print(f"edge: warning: the rows sidecar {path} is {why}; it is built again from "
                  f"the index", file=sys.stderr)
        rows = Rows.from_encodings(key, load_all())
        try:
            write_sidecar(path, rows, model["sha256"])
        except OSError as exc:
            print(f"edge: warning: cannot keep the index's rows in {path} ({exc.strerror or exc}); "
                  "they will be read from the index again at the next start", file=sys.stderr)
        else:
            mapped, _ = open_sidecar(path, key)
            rows = mapped or rows  # the mapped rows: what every later start uses
    return rows.select(model, routes, exclude_passes)
