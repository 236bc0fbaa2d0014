"""One model's rows of an index, mapped from its rows sidecar and checked row by row as read.

:class:`Rows` holds every indexed pass's rows of a model in the index's row order
(route, pass, frame): small per-row arrays in memory (``frame_ids, frame_idx
(N,) int64``, ``positions (N,) float64``, ``inv_norms (N,) float32``, ``indptr
(N+1,) int64`` and ``row_crc (N,) uint32``, all checked when the sidecar was
opened) and the large ``words`` and ``values`` (``nnz`` each) mapped read-only
from the sidecar and *not* read at open.

They are checked when they are read instead:

- :meth:`Rows.read` (the rows a projected or windowed query re-ranks, read
  with ``os.pread``, never through the mapping) compares each row's bytes,
  the first time it is read, with its ``row_crc`` (CRC-32 of its words'
  bytes, then its values'): about 7 kB per HA-4000 row;
- the whole arrays (the exact query's inverted file, the projection's fit,
  :meth:`EncodingSet.row`) are checked block by block first, then handed
  out (:class:`MappedEncodingSet` checks them on first use of ``words`` or
  ``values``).

A row that does not match is never used: its pass is read from the index
(``Index.load_encodings``, whose checksum covers it), served from memory from
then on, the sidecar file is removed (the next start writes it again) and a
warning says so; the answer is the one the index gives.  Rows from the index
that do not match the sidecar's ``row_crc`` (which cannot happen unless the
index changed under a running process) raise
:class:`~edge.errors.IndexStoreError`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.errors import IndexStoreError
from edge.index.arrayfile import ArrayFile, pread_into
from edge.index.encoding_set import EncodingSet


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


def row_crcs(indptr: np.ndarray, words: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``(N,) uint32``: CRC-32 of each row's word bytes followed by its value bytes."""
    wb, vb = memoryview(np.ascontiguousarray(words)).cast("B"), \
        memoryview(np.ascontiguousarray(values)).cast("B")
    ws, vs = words.dtype.itemsize, values.dtype.itemsize
    ptr = np.asarray(indptr, np.int64).tolist()
    crc32 = zlib.crc32
    return np.array([crc32(vb[a * vs:b * vs], crc32(wb[a * ws:b * ws]))
                     for a, b in zip(ptr[:-1], ptr[1:], strict=True)], dtype=np.uint32)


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
        checked words and values of those rows, concatenated in the order given
        (:meth:`Rows.read`).
    keep : ``keep(name, version, build) -> dict of arrays``: arrays a matcher derives from
        exactly these rows (``build()`` makes them), kept beside the sidecar
        (:func:`edge.index.sidecar.keep_derived`), or ``None``.
    """

    content_key: str
    inv_norms: np.ndarray
    value_min: float | None
    read_rows: object
    keep: object = None


class MappedEncodingSet(EncodingSet):
    """An :class:`EncodingSet` whose ``words`` and ``values`` come from ``whole()`` (the
    checked arrays of the selected rows) the first time either is used."""

    def __init__(self, whole, **fields) -> None:
        self._whole, self._wv = whole, None
        super().__init__(**fields)

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self._wv is None:
            self._wv = self._whole()
        return self._wv

    @property
    def words(self) -> np.ndarray:
        return self._arrays()[0]

    @words.setter
    def words(self, value) -> None:
        if value is not None:
            raise AttributeError("the words of mapped rows cannot be replaced")

    @property
    def values(self) -> np.ndarray:
        return self._arrays()[1]

    @values.setter
    def values(self, value) -> None:
        if value is not None:
            raise AttributeError("the values of mapped rows cannot be replaced")


class _SidecarRows:
    """What :class:`Rows` and :class:`DenseRows` share: the passes' spans, reading a damaged
    sidecar's passes again from the index, and choosing passes.

    Subclasses set ``passes``, ``path``, ``source`` (``(index path, model sha256,
    open_index)``), ``_firsts`` (each pass's first row) and ``_patched`` (pass index ->
    its rows read again).
    """

    def _pass_index(self, row: int) -> int:
        return int(np.searchsorted(self._firsts, row, side="right")) - 1

    def _read_again(self, bad_rows: list[int]):
        """``(pass indices, EncodingSet of those passes from the index)`` for the passes of
        ``bad_rows`` not read again yet, with a warning naming the sidecar and the passes."""
        which = sorted({self._pass_index(g) for g in bad_rows} - set(self._patched))
        names = [self.passes[i].pass_id for i in which]
        print(f"edge: warning: the rows sidecar {self.path} is damaged (row {bad_rows[0]} of "
              f"pass {names[0] if names else '?'} does not match its CRC-32); "
              f"pass(es) {', '.join(names)} are read from the index instead, and the sidecar "
              f"is removed (the next start writes it again)", file=sys.stderr)
        index_path, sha, open_index = self.source
        others = [p.pass_id for p in self.passes if p.pass_id not in names]
        with open_index(index_path) as ix:
            return which, ix.load_encodings(sha, exclude_passes=others)

    def _remove_file(self) -> None:
        """Remove the damaged sidecar (the next start writes it again)."""
        if self.path is not None:
            with contextlib.suppress(OSError):
                self.path.unlink()

    def _disagree(self, pass_id: str) -> IndexStoreError:
        return IndexStoreError(
            f"the rows sidecar {self.path} and the index {self.source[0]} disagree on pass "
            f"{pass_id} (the index changed while edge was running?); remove {self.path} and "
            f"start again")

    def _chosen_passes(self, routes, exclude_passes) -> list[PassSpan]:
        """The passes on ``routes`` (all when empty) but ``exclude_passes``, in row order."""
        excluded = {str(p) for p in exclude_passes}
        return [p for p in self.passes
                if (not routes or p.route in routes) and p.pass_id not in excluded]


class Rows(_SidecarRows):
    """Every indexed pass's rows of one model (module docstring), and what to select.

    ``arrays``: the per-row arrays, ``words`` and ``values``; ``passes``:
    :class:`PassSpan` s; ``file``: the opened sidecar (its ``words`` and ``values``
    not checked yet) or ``None`` for rows in memory (checked as they were loaded);
    ``source``: ``(index path, model sha256, open_index)`` to read a damaged row's pass again,
    ``path``: the sidecar's path (removed when a row of it is found damaged).
    """

    def __init__(self, key: str, kind: str, dim: int, passes: list[PassSpan],
                 value_min: float | None, arrays: dict[str, np.ndarray],
                 file: ArrayFile | None = None, path: Path | None = None,
                 source: tuple | None = None) -> None:
        self.key, self.kind, self.dim = key, kind, dim
        self.passes, self.value_min, self.arrays = passes, value_min, arrays
        self.file, self.path, self.source = file, path, source
        n = int(arrays["frame_ids"].size)
        self.checked = np.full(n, file is None)
        self._firsts = np.array([p.first for p in passes], np.int64)
        # pass index -> (first nnz, words, values) of a pass read again from the index
        self._patched: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        self._whole: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def from_encodings(cls, key: str, db: EncodingSet, word_dtype: np.dtype) -> Rows:
        """The rows of a loaded (sparse) :class:`EncodingSet` of every pass of its model."""
        passes, start = [], 0
        ids = db.pass_ids
        for i in range(1, len(db) + 1):
            if i == len(db) or ids[i] != ids[start]:
                passes.append(PassSpan(str(ids[start]), str(db.routes[start]), start, i - start))
                start = i
        words = db.words.astype(word_dtype, copy=False)
        values = np.asarray(db.values, np.float32)
        indptr = np.asarray(db.indptr, np.int64)
        arrays = {"frame_ids": np.asarray(db.frame_ids, np.int64),
                  "frame_idx": np.asarray(db.frame_idx, np.int64),
                  "positions": np.asarray(db.positions, np.float64),
                  "inv_norms": inverse_row_norms(indptr, values), "indptr": indptr,
                  "row_crc": row_crcs(indptr, words, values), "words": words,
                  "values": values}
        vmin = float(values.min()) if values.size else None
        return cls(key, db.kind, db.dim, passes, vmin, arrays)

    # -- reading rows --------------------------------------------------------------
    def read(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lengths, words, values)`` of ``rows`` (indices into all rows), concatenated in
        their order; each row checked against its CRC-32 the first time it is read."""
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
        crc, checked, bad = self.arrays["row_crc"], self.checked, []
        at = 0
        for g, a, b in zip(rows.tolist(), lo.tolist(), hi.tolist(), strict=True):
            n = b - a
            patched = self._patch_of(g) if self._patched else None
            if patched is not None:
                base, pw, pv = patched
                w_out[at:at + n], v_out[at:at + n] = pw[a - base:b - base], pv[a - base:b - base]
            elif n:
                w, v = wb[at * ws:(at + n) * ws], vb[at * vs:(at + n) * vs]
                pread_into(fd, w, w_off + a * ws)
                pread_into(fd, v, v_off + a * vs)
                if not checked[g]:
                    if zlib.crc32(v, zlib.crc32(w)) == int(crc[g]):
                        checked[g] = True
                    else:
                        bad.append(g)
            else:
                checked[g] = True
            at += n
        if bad:
            self._repair(bad)
            return self.read(rows)
        return lens, w_out, v_out

    def _patch_of(self, row: int) -> tuple[int, np.ndarray, np.ndarray] | None:
        """``(first nnz, words, values)`` of the repaired pass of ``row``, or ``None``."""
        return self._patched.get(self._pass_index(row))

    def whole(self) -> tuple[np.ndarray, np.ndarray]:
        """``(words, values)`` of every row, checked block by block first (damaged rows'
        passes read from the index and patched into copies)."""
        if self._whole is not None:
            return self._whole
        words, values = self.arrays["words"], self.arrays["values"]
        if self.file is not None:
            suspects: set[int] = set()
            ptr = self.arrays["indptr"]
            for name, array in (("words", words), ("values", values)):
                size = array.dtype.itemsize
                for start, length in self.file.bad_blocks(name):
                    r0 = max(0, int(np.searchsorted(ptr, start // size, side="right")) - 1)
                    r1 = int(np.searchsorted(ptr, -(-(start + length) // size), side="left"))
                    suspects.update(range(r0, min(r1 + 1, len(self.checked))))
            crc, patched = self.arrays["row_crc"], self._patched_rows()
            bad = [g for g in sorted(suspects)
                   if g not in patched and zlib.crc32(
                       memoryview(values[ptr[g]:ptr[g + 1]]).cast("B"),
                       zlib.crc32(memoryview(words[ptr[g]:ptr[g + 1]]).cast("B"))) != int(crc[g])]
            if bad:
                self._repair(bad)
            if self._patched:
                words, values = np.array(words), np.array(values)
                for lo, w, v in self._patched.values():
                    words[lo:lo + w.size], values[lo:lo + v.size] = w, v
            self.checked[:] = True
        self._whole = (words, values)
        return self._whole

    def _patched_rows(self) -> set[int]:
        out: set[int] = set()
        for i in self._patched:
            p = self.passes[i]
            out.update(range(p.first, p.first + p.count))
        return out

    def _repair(self, bad_rows: list[int]) -> None:
        """Read the passes of ``bad_rows`` from the index, check them against the sidecar's
        row CRCs, serve them from memory from now on, and remove the damaged sidecar."""
        which, db = self._read_again(bad_rows)
        ptr = self.arrays["indptr"]
        words, values = self.arrays["words"], self.arrays["values"]
        at = 0
        for i in which:  # the index's row order is the sidecar's
            p = self.passes[i]
            lo, hi = int(ptr[p.first]), int(ptr[p.first + p.count])
            own_ptr = ptr[p.first:p.first + p.count + 1] - lo
            got_ptr = np.asarray(db.indptr[at:at + p.count + 1], np.int64)
            if list(db.pass_ids[at:at + 1]) != [p.pass_id] or \
                    not np.array_equal(got_ptr - got_ptr[0], own_ptr):
                raise self._disagree(p.pass_id)
            w = np.asarray(db.words[got_ptr[0]:got_ptr[-1]]).astype(words.dtype)
            v = np.asarray(db.values[got_ptr[0]:got_ptr[-1]]).astype(values.dtype)
            if w.size != hi - lo or not np.array_equal(
                    row_crcs(own_ptr, w, v), self.arrays["row_crc"][p.first:p.first + p.count]):
                raise self._disagree(p.pass_id)
            self._patched[i] = (lo, w, v)
            at += p.count
        self._remove_file()

    # -- selecting -----------------------------------------------------------------
    def select(self, model: dict, routes, exclude_passes, keep=None) -> EncodingSet | None:
        """The :class:`EncodingSet` of the passes on ``routes`` (all when empty) but
        ``exclude_passes``, in row order; ``None`` when no pass is left.  ``keep``:
        ``keep(name, key, build)`` (:func:`edge.index.sidecar.keep_derived` of this
        sidecar) for :attr:`RowFacts.keep`."""
        keep_passes = self._chosen_passes(routes, exclude_passes)
        if not keep_passes:
            return None
        runs: list[list[int]] = []  # [first, end) of contiguous rows
        for p in keep_passes:
            if runs and runs[-1][1] == p.first:
                runs[-1][1] = p.first + p.count
            else:
                runs.append([p.first, p.first + p.count])
        a, ptr = self.arrays, self.arrays["indptr"]
        take = {name: np.concatenate([a[name][r0:r1] for r0, r1 in runs])
                for name in ("frame_ids", "frame_idx", "positions", "inv_norms")}
        lengths = np.concatenate([np.diff(ptr[r0:r1 + 1]) for r0, r1 in runs])
        indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        chosen = np.concatenate([np.arange(r0, r1) for r0, r1 in runs])

        def whole_of_selection() -> tuple[np.ndarray, np.ndarray]:
            words, values = self.whole()
            if len(runs) == 1:
                lo, hi = int(ptr[runs[0][0]]), int(ptr[runs[0][1]])
                return words[lo:hi], values[lo:hi]
            return (np.concatenate([words[int(ptr[r0]):int(ptr[r1])] for r0, r1 in runs]),
                    np.concatenate([values[int(ptr[r0]):int(ptr[r1])] for r0, r1 in runs]))

        counts = [p.count for p in keep_passes]
        content = hashlib.sha256(json.dumps([self.key, [p.pass_id for p in keep_passes]])
                                 .encode()).hexdigest()
        facts = RowFacts(content, take["inv_norms"], self.value_min,
                         lambda rows: self.read(chosen[np.asarray(rows, np.int64)]),
                         None if keep is None else
                         lambda name, version, build: keep(name, f"{content}/{version}", build))
        return MappedEncodingSet(
            whole_of_selection, model=model, kind=self.kind, dim=self.dim,
            frame_ids=take["frame_ids"], frame_idx=take["frame_idx"],
            pass_ids=np.repeat(np.array([p.pass_id for p in keep_passes], dtype=object), counts),
            routes=np.repeat(np.array([p.route for p in keep_passes], dtype=object), counts),
            positions=take["positions"], indptr=indptr, sidecar=facts)


# -- dense rows (VLAD, LW_COLOR) ------------------------------------------------------
def dense_row_crcs(dense: np.ndarray) -> np.ndarray:
    """``(N,) uint32``: CRC-32 of each ``(N, E) float32`` row's bytes."""
    return np.array([zlib.crc32(memoryview(np.ascontiguousarray(r)).cast("B")) for r in dense],
                    dtype=np.uint32)


@dataclass(frozen=True)
class DenseRowFacts:
    """What the sidecar knows of the dense rows of an :class:`EncodingSet` (its ``sidecar``),
    read as :class:`edge.index.vlad_compact.CompactVladMatcher` reads a
    :class:`~edge.index.vlad_compact.DenseRowFile`.

    content_key : sha256 hex naming exactly these rows (the sidecar's key and the passes
        selected); :func:`edge.index.fast.projection_fingerprint` uses it instead of
        hashing the rows.
    path : the sidecar file; rows, dim : the set's ``N`` rows of ``E`` values.
    reader : ``reader(rows (R,) int) -> (R, E) float32``: checked copies of those rows
        (:meth:`DenseRows.read`).
    file_rows : always ``None`` (``reader`` takes the set's own row numbers).
    keep : as :attr:`RowFacts.keep`.
    """

    content_key: str
    path: Path | None
    rows: int
    dim: int
    reader: object
    file_rows: None = None
    keep: object = None

    def read_rows(self, rows: np.ndarray) -> np.ndarray:
        """``(R, E) float32`` copies of the set's ``rows`` (in the order given), each checked
        against its CRC-32 the first time it is read; nothing mapped or kept."""
        return self.reader(np.asarray(rows, np.int64))


class MappedDenseEncodingSet(EncodingSet):
    """An :class:`EncodingSet` whose ``dense`` is ``whole()`` (the checked, read-only rows of
    the selection: mapped, or copied when the selected passes lie apart in the file) the
    first time it is used; the compact VLAD query never uses it (it reads rows through
    ``sidecar``)."""

    def __init__(self, whole, **fields) -> None:
        self._whole, self._dense = whole, None
        super().__init__(**fields)

    @property
    def dense(self) -> np.ndarray:
        if self._dense is None:
            self._dense = self._whole()
        return self._dense

    @dense.setter
    def dense(self, value) -> None:
        if value is not None:
            raise AttributeError("the rows of a mapped dense set cannot be replaced")

    def to_dense(self) -> np.ndarray:
        """All rows as a writable ``(N, E) float32`` copy (the matchers normalise it in place)."""
        return np.array(self.dense, dtype=np.float32)


class DenseRows(_SidecarRows):
    """Every indexed pass's dense rows of one model, mapped from its sidecar.

    ``arrays``: ``frame_ids, frame_idx (N,) int64``, ``positions (N,) float64``,
    ``row_crc (N,) uint32`` (in memory, checked on open) and ``dense (N, E) float32``
    (mapped read-only, checked as read: :meth:`read` row by row with ``os.pread``,
    :meth:`whole` block by block).  ``file``, ``path``, ``source``: as :class:`Rows`'.
    A row that does not match its CRC-32 is read again from the index, as :class:`Rows` does.
    """

    kind = "dense"

    def __init__(self, key: str, dim: int, passes: list[PassSpan], arrays: dict[str, np.ndarray],
                 file: ArrayFile | None = None, path: Path | None = None,
                 source: tuple | None = None) -> None:
        self.key, self.dim, self.passes, self.arrays = key, dim, passes, arrays
        self.file, self.path, self.source = file, path, source
        self.checked = np.full(int(arrays["frame_ids"].size), file is None)
        self._firsts = np.array([p.first for p in passes], np.int64)
        self._patched: dict[int, np.ndarray] = {}  # pass index -> its (count, E) rows
        self._whole: np.ndarray | None = None

    def read(self, rows: np.ndarray) -> np.ndarray:
        """``(R, E) float32`` copies of ``rows`` (indices into all rows) in their order: one
        ``os.pread`` per run of consecutive rows; each row checked the first time."""
        rows = np.asarray(rows, np.int64)
        dense = self.arrays["dense"]
        if self.file is None:
            return np.array(dense[rows], dtype=np.float32)
        out = np.empty((rows.size, self.dim), np.float32)
        if not rows.size:
            return out
        size = self.dim * 4
        buf = memoryview(out).cast("B")
        fd, base = self.file.fd, self.file.offsets["dense"]
        breaks = np.flatnonzero(np.diff(rows) != 1) + 1
        for a, b in zip(np.r_[0, breaks].tolist(), np.r_[breaks, rows.size].tolist(),
                        strict=True):
            pread_into(fd, buf[a * size:b * size], base + int(rows[a]) * size)
        if self._patched:
            for j, g in enumerate(rows.tolist()):
                i = self._pass_index(g)
                if i in self._patched:
                    out[j] = self._patched[i][g - self.passes[i].first]
        crc, checked, bad = self.arrays["row_crc"], self.checked, []
        for j in np.flatnonzero(~checked[rows]).tolist():
            g = int(rows[j])
            if checked[g]:
                continue  # the same row twice in one read
            if zlib.crc32(buf[j * size:(j + 1) * size]) == int(crc[g]):
                checked[g] = True
            else:
                bad.append(g)
        if bad:
            self._repair(bad)
            return self.read(rows)
        return out

    def whole(self) -> np.ndarray:
        """``(N, E)`` every row, checked block by block first: the read-only mapping, or a
        copy with the passes of damaged rows read from the index."""
        if self._whole is not None:
            return self._whole
        dense = self.arrays["dense"]
        if self.file is not None:
            size = self.dim * 4
            suspects: set[int] = set()
            for start, length in self.file.bad_blocks("dense"):
                suspects.update(range(start // size, min(len(self.checked),
                                                         -(-(start + length) // size))))
            crc = self.arrays["row_crc"]
            bad = [g for g in sorted(suspects)
                   if self._pass_index(g) not in self._patched
                   and zlib.crc32(memoryview(dense[g]).cast("B")) != int(crc[g])]
            if bad:
                self._repair(bad)
            if self._patched:
                dense = np.array(dense)
                for i, block in self._patched.items():
                    p = self.passes[i]
                    dense[p.first:p.first + p.count] = block
            self.checked[:] = True
        self._whole = dense
        return dense

    def _repair(self, bad_rows: list[int]) -> None:
        """Read the passes of ``bad_rows`` from the index, check them against the sidecar's
        row CRCs, serve them from memory from now on, and remove the damaged sidecar."""
        which, db = self._read_again(bad_rows)
        at = 0
        for i in which:  # the index's row order is the sidecar's
            p = self.passes[i]
            got = np.asarray(db.dense[at:at + p.count], np.float32)
            if list(db.pass_ids[at:at + 1]) != [p.pass_id] or got.shape != (p.count, self.dim) \
                    or not np.array_equal(dense_row_crcs(got),
                                          self.arrays["row_crc"][p.first:p.first + p.count]):
                raise self._disagree(p.pass_id)
            self._patched[i] = got
            self.checked[p.first:p.first + p.count] = True
            at += p.count
        self._remove_file()

    def select(self, model: dict, routes, exclude_passes, keep=None) -> EncodingSet | None:
        """The :class:`MappedDenseEncodingSet` of the passes on ``routes`` (all when empty)
        but ``exclude_passes``, in row order, its ``sidecar`` a :class:`DenseRowFacts`;
        ``None`` when no pass is left."""
        keep_passes = self._chosen_passes(routes, exclude_passes)
        if not keep_passes:
            return None
        chosen = np.concatenate([np.arange(p.first, p.first + p.count) for p in keep_passes])
        contiguous = bool(chosen.size) and int(chosen[-1]) - int(chosen[0]) + 1 == chosen.size
        a = self.arrays

        def whole_of_selection() -> np.ndarray:
            rows = self.whole()
            if contiguous:
                return rows[int(chosen[0]):int(chosen[-1]) + 1]
            out = np.concatenate([rows[p.first:p.first + p.count] for p in keep_passes])
            out.flags.writeable = False  # a copy of passes apart in the file, read-only too
            return out

        counts = [p.count for p in keep_passes]
        content = hashlib.sha256(json.dumps([self.key, [p.pass_id for p in keep_passes]])
                                 .encode()).hexdigest()
        facts = DenseRowFacts(content, self.path, int(chosen.size), self.dim,
                              lambda rows: self.read(chosen[rows]),
                              keep=None if keep is None else
                              lambda name, version, build: keep(name, f"{content}/{version}",
                                                                build))
        return MappedDenseEncodingSet(
            whole_of_selection, model=model, kind="dense", dim=self.dim,
            frame_ids=a["frame_ids"][chosen], frame_idx=a["frame_idx"][chosen],
            pass_ids=np.repeat(np.array([p.pass_id for p in keep_passes], dtype=object), counts),
            routes=np.repeat(np.array([p.route for p in keep_passes], dtype=object), counts),
            positions=a["positions"][chosen], sidecar=facts)
