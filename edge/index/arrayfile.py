"""A file of named NumPy arrays under a key, every byte covered by CRC-32, mapped when opened.

What the index keeps beside itself to start fast (:mod:`edge.index.sidecar`) is
written in this one format.  Layout (all little-endian)::

    16 bytes   magic b"edge-index-rows\\n"
     8 bytes   header length H, uint64
     H bytes   header, JSON: format, key, block (bytes per CRC block), the writer's
               own facts, arrays {name: {dtype, shape, offset, crc32: [one per block]}}
     4 bytes   CRC-32 of the header
     ...       the arrays, each at a 64-byte aligned offset from the end of the header

:func:`open_array_file` trusts a file only when its format and key are the ones
asked for and every block of every array matches its CRC-32.  The blocks are
read with ``os.pread`` into a buffer kept per thread, by two threads (``zlib``
releases the GIL), not through the mapping: checking a file does not make its
pages resident in the process.  The arrays are then mapped read-only
(:mod:`mmap`, ``MADV_RANDOM``): nothing is copied, and only what is read
becomes resident.  Files are written through :mod:`edge.atomic` (a
temporary file renamed over the old one), never changed in place, so a mapped
file is never cut short under its reader.
"""

from __future__ import annotations

import json
import mmap
import os
import threading
import weakref
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

MAGIC = b"edge-index-rows\n"
BLOCK = 1 << 22  # bytes per CRC-32 block
ALIGN = 64


class ArrayFile:
    """An opened, checked array file: ``header`` (dict), ``arrays`` (name -> read-only
    array mapped from the file), ``offsets`` (name -> byte offset of the array in the
    file) and ``fd`` (open while this object lives; for :func:`pread_into`).

    The arrays named in ``deferred`` were not checked when the file was opened;
    :meth:`bad_blocks` checks one of them.
    """

    def __init__(self, header: dict, arrays: dict[str, np.ndarray], offsets: dict[str, int],
                 fd: int, deferred: dict[str, list] | None = None) -> None:
        self.header, self.arrays, self.offsets, self.fd = header, arrays, offsets, fd
        self.deferred = dict(deferred or {})
        weakref.finalize(self, os.close, fd)

    def bad_blocks(self, name: str) -> list[tuple[int, int]]:
        """``[(first byte, size), ...]`` within array ``name`` of its blocks that do not
        match their CRC-32 (``[]`` for an array checked on open or before)."""
        jobs = self.deferred.pop(name, [])
        with ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
            oks = list(pool.map(lambda job: _block_ok(self.fd, *job), jobs))
        base = self.offsets[name]
        return [(job[0] - base, job[1]) for job, ok in zip(jobs, oks, strict=True) if not ok]


def _block_crcs(buf: memoryview) -> list[int]:
    return [zlib.crc32(buf[i:i + BLOCK]) for i in range(0, len(buf), BLOCK)] or [0]


def write_array_file(path: str | Path, fmt: str, header: dict, arrays: dict[str, np.ndarray]
                     ) -> None:
    """Write ``arrays`` with ``header`` (which must hold ``key``) as format ``fmt`` to
    ``path``, atomically.  Raises :class:`OSError` as the filesystem does."""
    from edge.atomic import atomic_open

    bufs = {n: np.ascontiguousarray(a) for n, a in arrays.items()}
    specs, offset = {}, 0
    for n, b in bufs.items():
        specs[n] = {"dtype": b.dtype.str, "shape": list(b.shape), "offset": offset,
                    "crc32": _block_crcs(memoryview(b).cast("B"))}
        offset += -(-b.nbytes // ALIGN) * ALIGN
    text = json.dumps({**header, "format": fmt, "block": BLOCK, "arrays": specs},
                      separators=(",", ":")).encode("utf-8", "surrogatepass")
    start = _data_start(len(text))
    with atomic_open(path, "wb") as fh:
        fh.write(MAGIC + len(text).to_bytes(8, "little") + text
                 + zlib.crc32(text).to_bytes(4, "little"))
        fh.write(b"\0" * (start - fh.tell()))
        for b in bufs.values():
            view = memoryview(b).cast("B")
            fh.write(view)
            fh.write(b"\0" * (-len(view) % ALIGN))


def _data_start(header_length: int) -> int:
    return -(-(len(MAGIC) + 8 + header_length + 4) // ALIGN) * ALIGN


def open_array_file(path: str | Path, fmt: str, key: str, defer: tuple[str, ...] = ()
                    ) -> tuple[ArrayFile | None, str]:
    """``(file, "ok")`` when ``path`` is a whole, undamaged array file of format ``fmt``
    and key ``key``; otherwise ``(None, why)``, ``why`` one of ``"missing"``, ``"stale"``
    (another format or key) or ``"damaged: ..."``.  Never raises for the file's content.

    The arrays named in ``defer`` are not read: their blocks are checked by
    :meth:`ArrayFile.bad_blocks` when the caller needs them whole."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None, "missing"
    except OSError as exc:
        return None, f"damaged: it cannot be read ({exc.strerror})"
    try:
        return _open(fd, fmt, key, defer)
    except (OSError, ValueError, KeyError, TypeError, IndexError, OverflowError) as exc:
        return None, f"damaged: {type(exc).__name__}: {exc}"
    finally:
        os.close(fd)


def _open(fd: int, fmt: str, key: str, defer=()) -> tuple[ArrayFile | None, str]:
    size = os.fstat(fd).st_size
    head = os.pread(fd, len(MAGIC) + 8, 0)
    if len(head) < len(MAGIC) + 8 or head[:len(MAGIC)] != MAGIC:
        return None, "damaged: not an edge array file (no magic)"
    length = int.from_bytes(head[len(MAGIC):], "little")
    if length > size:
        return None, "damaged: its header is cut short"
    text = os.pread(fd, length + 4, len(head))
    if len(text) != length + 4 or \
            zlib.crc32(text[:length]) != int.from_bytes(text[length:], "little"):
        return None, "damaged: its header does not match its CRC-32"
    header = json.loads(text[:length])
    if header.get("format") != fmt or header.get("key") != key:
        return None, "stale"
    start, block = _data_start(length), int(header["block"])
    layout, jobs, end, deferred = {}, [], start, {}
    for name, spec in header["arrays"].items():
        dtype = np.dtype(spec["dtype"])
        shape = tuple(int(x) for x in spec["shape"])
        count = int(np.prod(shape, dtype=np.int64))
        nbytes = count * dtype.itemsize
        offset = start + int(spec["offset"])
        crcs = [int(c) for c in spec["crc32"]]
        if len(crcs) != max(1, -(-nbytes // block)) or offset % ALIGN:
            return None, f"damaged: array {name} has {len(crcs)} CRC blocks for {nbytes} bytes"
        layout[name] = (dtype, shape, count, offset)
        mine = [(offset + i * block, min(block, nbytes - i * block), c)
                for i, c in enumerate(crcs) if nbytes]
        if name in defer:
            deferred[name] = mine
        else:
            jobs += mine
        end = max(end, offset + nbytes)
    if size < end:
        return None, f"damaged: truncated ({size} bytes, its arrays end at byte {end})"
    with ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        oks = list(pool.map(lambda job: _block_ok(fd, *job), jobs))
    bad = [job[0] for job, ok in zip(jobs, oks, strict=True) if not ok]
    if bad:
        return None, (f"damaged: {len(bad)} block(s) do not match their CRC-32 (the first at "
                      f"byte {bad[0]})")
    mm = mmap.mmap(fd, 0, access=mmap.ACCESS_READ) if size else None
    if mm is not None and hasattr(mm, "madvise") and hasattr(mmap, "MADV_RANDOM"):
        mm.madvise(mmap.MADV_RANDOM)  # rows are read here and there: no read-ahead
    arrays = {name: (np.frombuffer(mm, dtype=dtype, count=count, offset=offset) if count
                     else np.zeros(0, dtype)).reshape(shape)
              for name, (dtype, shape, count, offset) in layout.items()}
    offsets = {name: lay[3] for name, lay in layout.items()}
    return ArrayFile(header, arrays, offsets, os.dup(fd), deferred), "ok"


_buffers = threading.local()


def _block_ok(fd: int, offset: int, size: int, crc: int) -> bool:
    """Whether ``size`` bytes at ``offset`` have the CRC-32 ``crc``."""
    buf = getattr(_buffers, "buf", None)
    if buf is None or len(buf) < size:
        buf = _buffers.buf = bytearray(max(size, BLOCK))
    view = memoryview(buf)[:size]
    try:
        pread_into(fd, view, offset)
    except OSError:
        return False
    return zlib.crc32(view) == crc


def pread_into(fd: int, buf: memoryview, offset: int) -> None:
    """Fill ``buf`` with the bytes of ``fd`` from ``offset``; :class:`OSError` at its end."""
    while len(buf):
        got = os.preadv(fd, [buf], offset)
        if got <= 0:
            raise OSError(f"the file ended early (at byte {offset})")
        buf, offset = buf[got:], offset + got


class _BlockCrc:
    """Running CRC-32 of consecutive :data:`BLOCK`-byte blocks of one array."""

    def __init__(self) -> None:
        self.crcs: list[int] = []
        self._crc, self._filled = 0, 0

    def update(self, data: memoryview) -> None:
        while len(data):
            take = min(len(data), BLOCK - self._filled)
            self._crc = zlib.crc32(data[:take], self._crc)
            self._filled += take
            data = data[take:]
            if self._filled == BLOCK:
                self.crcs.append(self._crc)
                self._crc, self._filled = 0, 0

    def done(self) -> list[int]:
        return self.crcs + ([self._crc] if self._filled or not self.crcs else [])


class ArrayWriter:
    """The arrays of one file being written by :func:`write_array_file_streamed`: each
    array's bytes given in order, a piece at a time (:meth:`put`), never held whole."""

    def __init__(self, fh, start: int, layout: dict[str, tuple[np.dtype, tuple, int]]) -> None:
        self._fh, self._start, self._layout = fh, start, layout
        self._crc = {n: _BlockCrc() for n in layout}
        self._written = dict.fromkeys(layout, 0)

    def put(self, name: str, piece: np.ndarray) -> None:
        """Append ``piece`` (converted to the array's dtype, C order) to array ``name``."""
        dtype, shape, offset = self._layout[name]
        view = memoryview(np.ascontiguousarray(piece, dtype=dtype)).cast("B")
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        at = self._written[name]
        if at + len(view) > nbytes:
            raise ValueError(f"array {name} takes {nbytes} bytes, {at + len(view)} were given")
        self._fh.seek(self._start + offset + at)
        self._fh.write(view)
        self._crc[name].update(view)
        self._written[name] = at + len(view)

    def specs(self) -> dict:
        out = {}
        for n, (dtype, shape, offset) in self._layout.items():
            nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
            if self._written[n] != nbytes:
                raise ValueError(f"array {n} takes {nbytes} bytes, {self._written[n]} were given")
            out[n] = {"dtype": dtype.str, "shape": list(shape), "offset": offset,
                      "crc32": self._crc[n].done()}
        return out


def write_array_file_streamed(path: str | Path, fmt: str, header: dict,
                              shapes: dict[str, tuple[np.dtype, tuple]], fill) -> None:
    """Write arrays of the given ``shapes`` (name -> ``(dtype, shape)``) as format ``fmt``
    to ``path`` atomically, their bytes given by ``fill(writer)`` (an
    :class:`ArrayWriter`) a piece at a time: the same file as :func:`write_array_file`
    (header padded with spaces to a length fixed before the arrays are written), with
    memory held to a piece whatever the arrays' size.  Raises :class:`OSError` as the
    filesystem does and what ``fill`` raises (the file is then not replaced)."""
    from edge.atomic import atomic_open

    layout, offset = {}, 0
    for n, (dtype, shape) in shapes.items():
        dtype, shape = np.dtype(dtype).newbyteorder("<"), tuple(int(x) for x in shape)
        layout[n] = (dtype, shape, offset)
        offset += -(-int(np.prod(shape, dtype=np.int64)) * dtype.itemsize // ALIGN) * ALIGN

    def text_of(specs: dict) -> bytes:
        return json.dumps({**header, "format": fmt, "block": BLOCK, "arrays": specs},
                          separators=(",", ":")).encode("utf-8", "surrogatepass")

    widest = {n: {"dtype": d.str, "shape": list(s), "offset": o,
                  "crc32": [0xFFFFFFFF] * max(1, -(-int(np.prod(s, dtype=np.int64))
                                                 * d.itemsize // BLOCK))}
              for n, (d, s, o) in layout.items()}
    length = len(text_of(widest))
    start = _data_start(length)
    with atomic_open(path, "wb") as fh:
        writer = ArrayWriter(fh, start, layout)
        fill(writer)
        text = text_of(writer.specs())
        text += b" " * (length - len(text))
        fh.seek(0)
        fh.write(MAGIC + len(text).to_bytes(8, "little") + text
                 + zlib.crc32(text).to_bytes(4, "little"))
        fh.write(b"\0" * (start - fh.tell()))
        fh.seek(start + offset)
        fh.truncate(start + offset)
