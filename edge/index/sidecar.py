"""The rows sidecar: one model's sparse encodings of an index as flat arrays, mapped at start.

Loading an index's rows from SQLite means reading every blob through Python
(about 11 s and a 1.5 GB peak for 100,000 HA-4000 frames).  The sidecar keeps the
same rows, already flattened, in one file beside the index::

    <index>.<model sha256, 12 digits>.rows

which the next start maps into memory (:mod:`mmap`) instead
(:class:`edge.index.mapped_rows.Rows`): the arrays are not copied, and the
rows a projected or windowed query re-ranks are read from the file as it
needs them.

The index owns the file.  It is keyed by the index's content
(:func:`content_key`: the model's ``models`` row and, for each pass indexed
by that model, its ``passes`` and ``indexed_passes`` facts: route, frame
counts, fingerprint, the rows' checksum and when they were written), all of
them in the catalog that ``meta.catalog_sha256`` covers, so adding,
replacing or removing a pass makes the sidecar stale.  At open it is
trusted only when its header names that key and its per-row arrays (a few
MB) match the CRC-32 of their blocks; the large word ids and values are
checked as they are read, row by row or, before a matcher uses them whole,
block by block (:mod:`edge.index.mapped_rows`), so opening costs the same
whatever the index's size, also from cold storage.  A missing, stale,
truncated or damaged sidecar is never used: the rows are loaded from SQLite
with every check of :meth:`edge.index.store.Index.load_encodings`, and the
sidecar is written again from them (a temporary file renamed over it,
:mod:`edge.atomic`); a damaged row met later is read from the index instead.
A folder that cannot take it costs a warning and the slow load at every
start, never an answer.

The file is an :mod:`edge.index.arrayfile` (a JSON header holding the key and
the passes' row spans, then the arrays, every 4 MiB block under a CRC-32).
Arrays: ``frame_ids, frame_idx (N,) int64``, ``positions (N,) float64``,
``inv_norms (N,) float32`` (:func:`~edge.index.mapped_rows.inverse_row_norms`),
``indptr (N+1,) int64``, ``row_crc (N,) uint32``, ``words (nnz,)`` (``uint16``
when the model has at most 65,536 words, else ``uint32``) and ``values (nnz,)
float32``, as stored.

Dense encodings (VLAD, LW_COLOR) have a sidecar of their own format
(:data:`DENSE_FORMAT`, the same name and key): ``frame_ids, frame_idx (N,)
int64``, ``positions (N,) float64``, ``row_crc (N,) uint32`` (CRC-32 of each
row's bytes) and ``dense (N, E) float32`` as stored, written from SQLite a row
at a time (:func:`write_dense_sidecar`) and read through
:class:`edge.index.mapped_rows.DenseRows`: chosen rows with ``os.pread``, each
checked the first time, the whole map block by block before it is used whole.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

from edge.index.arrayfile import open_array_file, write_array_file, write_array_file_streamed
from edge.index.encoding_set import EncodingSet
from edge.index.mapped_rows import DenseRows, PassSpan, Rows

FORMAT = "edge-index-rows/2"
#: The format of a sidecar of dense rows (VLAD, LW_COLOR).
DENSE_FORMAT = "edge-index-dense-rows/1"
#: Environment variable that switches the sidecar off (``off``): every start reads SQLite.
ENV_SWITCH = "EDGE_INDEX_SIDECAR"


def sidecar_enabled() -> bool:
    """Whether ``EDGE_INDEX_SIDECAR`` leaves the sidecar on (anything but ``off``/``0``/``no``)."""
    return os.environ.get(ENV_SWITCH, "").strip().lower() not in ("off", "0", "no", "false")


def sidecar_path(index_path: str | Path, model_sha256: str) -> Path:
    """``<index>.<sha12>.rows`` beside ``index_path``."""
    index_path = Path(index_path)
    return index_path.with_name(f"{index_path.name}.{model_sha256[:12]}.rows")


# -- the key -------------------------------------------------------------------
def content_key(conn, model: dict, fmt: str = FORMAT) -> tuple[str, bool]:
    """``(sha256 hex, sound)``: the key of the rows of ``model`` (a ``models`` row) in the
    index ``conn`` for a sidecar of format ``fmt``; ``sound`` is ``False`` when a pass is
    marked indexed without a ``passes`` row (damage :meth:`Index.load_encodings` reports)."""
    rows = conn.execute(
        "SELECT ip.pass_id, p.route, p.n_frames, p.fingerprint, ip.n_frames, ip.checksum, "
        "ip.t_wall_done FROM indexed_passes ip LEFT JOIN passes p ON p.pass_id = ip.pass_id "
        "WHERE ip.model_sha256 = ? ORDER BY ip.pass_id", (model["sha256"],)).fetchall()
    h = hashlib.sha256(fmt.encode())
    h.update(json.dumps([sorted(model.items()), rows], default=repr,
                        separators=(",", ":")).encode("utf-8", "surrogatepass"))
    return h.hexdigest(), all(r[1] is not None for r in rows)


def word_dtype(dim: int) -> np.dtype:
    """The word ids' type in a sidecar: ``uint16`` up to 65,536 words, else ``uint32``."""
    return np.dtype("<u2") if dim <= 1 << 16 else np.dtype("<u4")


# -- writing and reading --------------------------------------------------------
_SMALL = ("frame_ids", "frame_idx", "positions", "inv_norms", "indptr", "row_crc")
_NAMES = (*_SMALL, "words", "values")


def write_sidecar(path: str | Path, rows: Rows, model_sha256: str) -> None:
    """Write ``rows`` to ``path`` atomically (a temporary file renamed over it).

    Raises :class:`OSError` as the filesystem does (the caller warns and goes on).
    """
    header = {"key": rows.key, "model_sha256": model_sha256, "kind": rows.kind,
              "dim": rows.dim, "rows": int(rows.arrays["frame_ids"].size),
              "passes": [[p.pass_id, p.route, p.first, p.count] for p in rows.passes],
              "value_min": rows.value_min}
    write_array_file(path, FORMAT, header, {n: rows.arrays[n] for n in _NAMES})


def open_sidecar(path: str | Path, key: str, source: tuple | None = None
                 ) -> tuple[Rows | None, str]:
    """``(rows, "ok")`` when ``path`` holds the rows of ``key`` with sound per-row arrays
    (the word ids and values are checked as they are read); otherwise ``(None, why)``
    with ``why`` ``"missing"``, ``"stale"`` (another key or format) or ``"damaged: ..."``.
    ``source``: ``(index path, model sha256, open_index)`` to read a damaged row's pass from
    (the opener is handed down by :mod:`edge.index.store`, which imports this module).
    Never raises for the file's content."""
    f, why = open_array_file(path, FORMAT, key, defer=("words", "values"))
    if f is None:
        return None, why
    try:
        header, arrays = f.header, dict(f.arrays)
        for name in _SMALL:
            arrays[name] = np.array(arrays[name])  # small: in memory, writable
        n = int(header["rows"])
        passes = [PassSpan(str(p), str(r), int(a), int(c)) for p, r, a, c in header["passes"]]
        ptr = arrays["indptr"]
        if set(arrays) != set(_NAMES) or sum(p.count for p in passes) != n or \
                ptr.shape != (n + 1,) or \
                any(arrays[name].shape != (n,) for name in _SMALL if name != "indptr") or \
                not int(ptr[-1]) == arrays["words"].size == arrays["values"].size or \
                (n and (int(ptr[0]) != 0 or bool((np.diff(ptr) < 0).any()))) or \
                [p.first for p in passes] != list(np.cumsum([0] + [p.count for p in passes])[:-1]):
            return None, "damaged: its arrays do not fit together"
        vmin = header["value_min"]
        return Rows(key, str(header["kind"]), int(header["dim"]), passes,
                    None if vmin is None else float(vmin), arrays, file=f, path=Path(path),
                    source=source), "ok"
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
def load_encodings(ix, model: dict, routes, exclude_passes, load_all,
                   reopen=None) -> EncodingSet | None:
    """The rows of ``model`` from its sidecar beside ``ix.path`` (written first when missing,
    stale or damaged, from ``load_all()``: every pass's rows, loaded and checked from SQLite).
    ``reopen``: :func:`edge.index.store.open_index`, to read a pass again whose rows turn out
    damaged while a localizer runs.

    Returns ``None`` when no pass is selected (the caller raises its error).  Sparse
    encodings only (dense ones: :func:`load_dense_encodings`).
    """
    key, sound = content_key(ix.conn, model)
    path = sidecar_path(ix.path, model["sha256"])
    source = (Path(ix.path), model["sha256"], reopen)
    rows, why = open_sidecar(path, key, source) if sound else (None, "unsound")
    if rows is None:
        if why.startswith("damaged"):
            print(f"edge: warning: the rows sidecar {path} is {why}; it is built again from "
                  f"the index", file=sys.stderr)
        rows = Rows.from_encodings(key, load_all(), word_dtype(int(model["dim"])))
        try:
            write_sidecar(path, rows, model["sha256"])
        except OSError as exc:
            print(f"edge: warning: cannot keep the index's rows in {path} ({exc.strerror or exc}); "
                  "they will be read from the index again at the next start", file=sys.stderr)
            return rows.select(model, routes, exclude_passes)
        mapped, _ = open_sidecar(path, key, source)
        if mapped is None:
            return rows.select(model, routes, exclude_passes)
        mapped.checked[:] = True  # written from the rows just checked, read back unchanged
        rows = mapped
    return rows.select(model, routes, exclude_passes,
                       keep=lambda name, k, build: keep_derived(path, name, k, build))


# -- dense rows -------------------------------------------------------------------
_DENSE_SMALL = ("frame_ids", "frame_idx", "positions", "row_crc")
_DENSE_NAMES = (*_DENSE_SMALL, "dense")


def indexed_spans(conn, model_sha256: str) -> list[PassSpan]:
    """The passes a model's ``indexed_passes`` markers promise, in the index's row order
    (route, pass), with the rows their markers count: the layout of a dense sidecar,
    known before its rows are read."""
    spans, first = [], 0
    for pass_id, route, n in conn.execute(
            "SELECT ip.pass_id, p.route, ip.n_frames FROM indexed_passes ip "
            "JOIN passes p ON p.pass_id = ip.pass_id WHERE ip.model_sha256 = ? "
            "ORDER BY p.route, p.pass_id", (model_sha256,)):
        spans.append(PassSpan(str(pass_id), str(route), first, int(n)))
        first += int(n)
    return spans


def write_dense_sidecar(path: str | Path, key: str, model: dict, passes: list[PassSpan],
                        stream_all) -> None:
    """Write the dense sidecar of ``model`` (the rows of ``passes``, ``model["dim"]`` values
    each) to ``path`` atomically, a row at a time: ``stream_all(sink)`` loads and checks
    every pass's rows from SQLite (:meth:`edge.index.store.Index.load_encodings`' checks),
    calling ``sink(i, blob)`` with row ``i``'s ``4 E`` bytes instead of keeping them, and
    returns the :class:`EncodingSet` of the rows' facts (``dense`` ``None``).  Memory: one
    pass's rows as SQLite hands them over (its checksum needs them), never the whole index.

    Raises :class:`OSError` as the filesystem does and the index's
    :class:`~edge.errors.IndexStoreError` when its rows are damaged (nothing is replaced).
    """
    import zlib

    dim, n = int(model["dim"]), sum(p.count for p in passes)
    crcs = np.zeros(n, np.uint32)
    shapes = {"dense": ("<f4", (n, dim)), "frame_ids": ("<i8", (n,)),
              "frame_idx": ("<i8", (n,)), "positions": ("<f8", (n,)),
              "row_crc": ("<u4", (n,))}

    def fill(writer) -> None:
        def sink(i: int, blob: bytes) -> None:
            writer.put("dense", np.frombuffer(blob, dtype="<f4"))
            crcs[i] = zlib.crc32(blob)

        db = stream_all(sink)
        ids = [str(p) for p in db.pass_ids]
        if ids != [p.pass_id for p in passes for _ in range(p.count)]:
            raise OSError("the index's rows are not in its markers' order")
        writer.put("frame_ids", np.asarray(db.frame_ids, np.int64))
        writer.put("frame_idx", np.asarray(db.frame_idx, np.int64))
        writer.put("positions", np.asarray(db.positions, np.float64))
        writer.put("row_crc", crcs)

    header = {"key": key, "model_sha256": model["sha256"], "kind": "dense", "dim": dim,
              "rows": n, "passes": [[p.pass_id, p.route, p.first, p.count] for p in passes]}
    write_array_file_streamed(path, DENSE_FORMAT, header, shapes, fill)


def open_dense_sidecar(path: str | Path, key: str, source: tuple | None = None
                       ) -> tuple[DenseRows | None, str]:
    """``(rows, "ok")`` when ``path`` holds the dense rows of ``key`` with sound per-row
    arrays (the rows themselves are checked as they are read); otherwise ``(None, why)`` as
    :func:`open_sidecar`.  Never raises for the file's content."""
    f, why = open_array_file(path, DENSE_FORMAT, key, defer=("dense",))
    if f is None:
        return None, why
    try:
        header, arrays = f.header, dict(f.arrays)
        for name in _DENSE_SMALL:
            arrays[name] = np.array(arrays[name])  # small: in memory, writable
        n, dim = int(header["rows"]), int(header["dim"])
        passes = [PassSpan(str(p), str(r), int(a), int(c)) for p, r, a, c in header["passes"]]
        if set(arrays) != set(_DENSE_NAMES) or sum(p.count for p in passes) != n or \
                arrays["dense"].shape != (n, dim) or \
                any(arrays[name].shape != (n,) for name in _DENSE_SMALL) or \
                [p.first for p in passes] != list(np.cumsum([0] + [p.count for p in passes])[:-1]):
            return None, "damaged: its arrays do not fit together"
        return DenseRows(key, dim, passes, arrays, file=f, path=Path(path), source=source), "ok"
    except (KeyError, TypeError, ValueError) as exc:
        return None, f"damaged: {type(exc).__name__}: {exc}"


def load_dense_encodings(ix, model: dict, routes, exclude_passes, stream_all,
                         load_selected, reopen=None) -> EncodingSet | None:
    """The dense rows of ``model`` from their sidecar beside ``ix.path``
    (:func:`write_dense_sidecar` first when it is missing, stale or damaged, from
    ``stream_all``); ``load_selected()``: the selected rows loaded from SQLite into memory,
    what a folder that cannot take the sidecar costs.  ``None`` when no pass is selected."""
    key, sound = content_key(ix.conn, model, DENSE_FORMAT)
    path = sidecar_path(ix.path, model["sha256"])
    source = (Path(ix.path), model["sha256"], reopen)
    rows, why = open_dense_sidecar(path, key, source) if sound else (None, "unsound")
    if rows is None:
        if why.startswith("damaged"):
            print(f"edge: warning: the rows sidecar {path} is {why}; it is built again from "
                  f"the index", file=sys.stderr)
        if not sound:
            return load_selected()  # raises the index's damage error
        try:
            write_dense_sidecar(path, key, model, indexed_spans(ix.conn, model["sha256"]),
                                stream_all)
        except OSError as exc:
            print(f"edge: warning: cannot keep the index's rows in {path} ({exc.strerror or exc}); "
                  "they will be read from the index again at the next start", file=sys.stderr)
            return load_selected()
        rows, _ = open_dense_sidecar(path, key, source)
        if rows is None:
            return load_selected()
    return rows.select(model, routes, exclude_passes,
                       keep=lambda name, k, build: keep_derived(path, name, k, build))
