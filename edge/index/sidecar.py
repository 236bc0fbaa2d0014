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

Layout (all little-endian)::

    16 bytes   magic b"edge-index-rows\\n"
     8 bytes   header length H, uint64
     H bytes   header, JSON: format, key, model_sha256, kind, dim, rows,
               passes [[pass_id, route, first row, rows], ...] in row order,
               value_min, block, arrays {name: {dtype, shape, offset, crc32: [per block]}}
     4 bytes   CRC-32 of the header
     ...       the arrays, each at a 64-byte aligned offset

Arrays: ``frame_ids, frame_idx (N,) int64``, ``positions (N,) float64``,
``inv_norms (N,) float32`` (:func:`inverse_row_norms`), ``indptr (N+1,)
int64``, ``words (nnz,)`` (``uint16`` when the model has at most 65,536
words, else ``uint32``) and ``values (nnz,) float32``, as stored.  Dense
encodings (VLAD, LW_COLOR) are not kept in a sidecar.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
import sys
import threading
import weakref
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.index.store import EncodingSet

FORMAT = "edge-index-rows/1"
MAGIC = b"edge-index-rows\n"
BLOCK = 1 << 22  # bytes per CRC-32 block
ALIGN = 64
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
    """

    content_key: str
    inv_norms: np.ndarray
    value_min: float | None
    read_rows: object


class Rows:
    """One model's rows (every indexed pass, in the index's row order) and what to select.

    ``arrays``: ``frame_ids, frame_idx, positions, inv_norms, indptr, words, values``
    (``words`` and ``values`` mapped read-only from a sidecar, the others copied; or all
    in memory); ``passes``: :class:`PassSpan` s; ``fd``/``offsets``: the open sidecar and
    where its ``words`` and ``values`` start (``None`` for rows in memory).
    """

    def __init__(self, key: str, kind: str, dim: int, passes: list[PassSpan],
                 value_min: float | None, arrays: dict[str, np.ndarray],
                 fd: int | None = None, offsets: tuple[int, int] | None = None) -> None:
        self.key, self.kind, self.dim = key, kind, dim
        self.passes, self.value_min, self.arrays = passes, value_min, arrays
        self.fd, self.offsets = fd, offsets
        if fd is not None:
            weakref.finalize(self, os.close, fd)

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
        if self.fd is None:
            idx = np.arange(int(lens.sum())) + np.repeat(lo - (np.cumsum(lens) - lens), lens)
            return lens, words[idx], values[idx]
        w_out = np.empty(int(lens.sum()), words.dtype)
        v_out = np.empty(w_out.size, values.dtype)
        w_off, v_off = self.offsets
        wb, vb = memoryview(w_out).cast("B"), memoryview(v_out).cast("B")
        ws, vs = words.dtype.itemsize, values.dtype.itemsize
        at = 0
        for a, b in zip(lo.tolist(), hi.tolist(), strict=True):
            n = b - a
            if n:
                _pread_into(self.fd, wb[at * ws:(at + n) * ws], w_off + a * ws)
                _pread_into(self.fd, vb[at * vs:(at + n) * vs], v_off + a * vs)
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
        facts = RowFacts(key.hexdigest(), take["inv_norms"], self.value_min,
                         lambda rows: self.read(chosen[np.asarray(rows, np.int64)]))
        return EncodingSet(
            model=model, kind=self.kind, dim=self.dim, frame_ids=take["frame_ids"],
            frame_idx=take["frame_idx"], pass_ids=pass_ids, routes=route_of,
            positions=take["positions"], indptr=indptr, words=words, values=values,
            sidecar=facts)


def _pread_into(fd: int, buf: memoryview, offset: int) -> None:
    while len(buf):
        got = os.preadv(fd, [buf], offset)
        if got <= 0:
            raise OSError(f"the rows sidecar ended early (at byte {offset})")
        buf, offset = buf[got:], offset + got


def _word_dtype(dim: int) -> np.dtype:
    return np.dtype("<u2") if dim <= 1 << 16 else np.dtype("<u4")


# -- writing --------------------------------------------------------------------
def _block_crcs(buf: memoryview) -> list[int]:
    return [zlib.crc32(buf[i:i + BLOCK]) for i in range(0, len(buf), BLOCK)] or [0]


def write_sidecar(path: str | Path, rows: Rows, model_sha256: str) -> None:
    """Write ``rows`` to ``path`` atomically (a temporary file renamed over it).

    Raises :class:`OSError` as the filesystem does (the caller warns and goes on).
    """
    from edge.atomic import atomic_open

    names = ("frame_ids", "frame_idx", "positions", "inv_norms", "indptr", "words", "values")
    bufs = {n: np.ascontiguousarray(rows.arrays[n]) for n in names}
    specs, offset = {}, 0
    for n in names:
        b = bufs[n]
        specs[n] = {"dtype": b.dtype.str, "shape": list(b.shape), "offset": offset,
                    "crc32": _block_crcs(memoryview(b).cast("B"))}
        offset += -(-b.nbytes // ALIGN) * ALIGN
    header = {"format": FORMAT, "key": rows.key, "model_sha256": model_sha256,
              "kind": rows.kind, "dim": rows.dim, "rows": int(bufs["frame_ids"].size),
              "passes": [[p.pass_id, p.route, p.first, p.count] for p in rows.passes],
              "value_min": rows.value_min, "block": BLOCK, "arrays": specs}
    # offsets above are relative to the data start, which depends on the header's length
    text = json.dumps(header, separators=(",", ":")).encode("utf-8", "surrogatepass")
    start = -(-(len(MAGIC) + 8 + len(text) + 4) // ALIGN) * ALIGN
    with atomic_open(path, "wb") as fh:
        fh.write(MAGIC + len(text).to_bytes(8, "little") + text
                 + zlib.crc32(text).to_bytes(4, "little"))
        fh.write(b"\0" * (start - fh.tell()))
        for n in names:
            b = memoryview(bufs[n]).cast("B")
            fh.write(b)
            fh.write(b"\0" * (-len(b) % ALIGN))


# -- reading --------------------------------------------------------------------
def open_sidecar(path: str | Path, key: str) -> tuple[Rows | None, str]:
    """``(rows, "ok")`` when ``path`` holds the rows of ``key``, whole and undamaged;
    otherwise ``(None, why)`` with ``why`` ``"missing"``, ``"stale"`` (another key or
    format) or ``"damaged: ..."``.  Never raises for the file's content."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None, "missing"
    except OSError as exc:
        return None, f"damaged: it cannot be read ({exc.strerror})"
    try:
        return _open(fd, key)
    except (OSError, ValueError, KeyError, TypeError, IndexError, OverflowError) as exc:
        return None, f"damaged: {type(exc).__name__}: {exc}"
    finally:
        os.close(fd)


def _open(fd: int, key: str) -> tuple[Rows | None, str]:
    size = os.fstat(fd).st_size
    head = os.pread(fd, len(MAGIC) + 8, 0)
    if len(head) < len(MAGIC) + 8 or head[:len(MAGIC)] != MAGIC:
        return None, "damaged: not a rows sidecar (no magic)"
    length = int.from_bytes(head[len(MAGIC):], "little")
    if length > size:
        return None, "damaged: its header is cut short"
    text = os.pread(fd, length + 4, len(head))
    if len(text) != length + 4 or zlib.crc32(text[:length]) != int.from_bytes(text[length:], "little"):
        return None, "damaged: its header does not match its CRC-32"
    header = json.loads(text[:length])
    if header.get("format") != FORMAT or header.get("key") != key:
        return None, "stale"
    start = -(-(len(head) + length + 4) // ALIGN) * ALIGN
    block = int(header["block"])
    layout, jobs, end = {}, [], start
    for name, spec in header["arrays"].items():
        dtype = np.dtype(spec["dtype"])
        shape = tuple(int(x) for x in spec["shape"])
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        offset = start + int(spec["offset"])
        crcs = [int(c) for c in spec["crc32"]]
        if len(crcs) != max(1, -(-nbytes // block)):
            return None, f"damaged: array {name} has {len(crcs)} CRC blocks for {nbytes} bytes"
        layout[name] = (dtype, shape, offset)
        jobs += [(offset + i * block, min(block, nbytes - i * block), c)
                 for i, c in enumerate(crcs) if nbytes]
        end = max(end, offset + nbytes)
    if size < end:
        return None, f"damaged: truncated ({size} bytes, its arrays end at {end})"
    with ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        bad = [off for off, ok in zip((j[0] for j in jobs), pool.map(lambda j: _block_ok(fd, *j),
                                                                     jobs), strict=True) if not ok]
    if bad:
        return None, f"damaged: {len(bad)} block(s) do not match their CRC-32 (first at byte {bad[0]})"
    mm = mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
    if hasattr(mm, "madvise") and hasattr(mmap, "MADV_RANDOM"):
        # queries read a few rows here and there: no read-ahead around them (nor, on
        # Linux 6.4 and later, mapping of the cached pages around them)
        mm.madvise(mmap.MADV_RANDOM)
    arrays = {name: np.frombuffer(mm, dtype=dtype, count=int(np.prod(shape, dtype=np.int64)),
                                  offset=offset).reshape(shape)
              for name, (dtype, shape, offset) in layout.items()}
    for name in ("frame_ids", "frame_idx", "positions", "inv_norms", "indptr"):
        arrays[name] = np.array(arrays[name])  # small: in memory, writable
    n = int(header["rows"])
    passes = [PassSpan(str(p), str(r), int(f), int(c)) for p, r, f, c in header["passes"]]
    if sum(p.count for p in passes) != n or arrays["indptr"].shape != (n + 1,) or \
            not int(arrays["indptr"][-1]) == arrays["words"].size == arrays["values"].size:
        return None, "damaged: its arrays do not fit together"
    vmin = header["value_min"]
    return Rows(key, str(header["kind"]), int(header["dim"]), passes,
                None if vmin is None else float(vmin), arrays, fd=os.dup(fd),
                offsets=(layout["words"][2], layout["values"][2])), "ok"


_buffers = threading.local()


def _block_ok(fd: int, offset: int, size: int, crc: int) -> bool:
    """Whether ``size`` bytes at ``offset`` have the CRC-32 ``crc`` (read into a buffer kept
    per thread: the check does not grow the process by what it reads)."""
    buf = getattr(_buffers, "buf", None)
    if buf is None or len(buf) < size:
        buf = _buffers.buf = bytearray(max(size, BLOCK))
    view = memoryview(buf)[:size]
    try:
        _pread_into(fd, view, offset)
    except OSError:
        return False
    return zlib.crc32(view) == crc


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
