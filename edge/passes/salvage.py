"""Reading a pass's rows straight from database pages, without SQLite's b-tree.

When ``pass.sqlite`` or its WAL is damaged, SQLite either refuses the file or
(for a WAL) silently drops every commit after the damage.  :func:`salvage_rows`
instead parses every *leaf page* of every trusted page version it is given
(pages of the database file, and WAL frames whose checksums verify) and
collects the rows they hold, whatever the state of the interior pages that
should point at them.  The tables of a pass have distinct row shapes, so a
row's table is known from the row itself:

=============  ==============================================================
frames         9 values: NULL (the idx is the rowid), 2 numbers, 6 integers
imu            8 values: NULL, 7 numbers
wheel          3 values: NULL, a number, an integer
events         4 values: NULL, a number or NULL, 2 texts
meta           2 values: 2 texts (key, JSON value)
ground_truth   2 values: NULL, a number
=============  ==============================================================

Rows in these tables are only ever added while a pass is recorded (``meta``
values are updated in place), so any version of a row is a committed
version of it; of several, the one from the latest page version wins.
Callers still verify every frame row against the CRCs of its bytes.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field

_LEAF_TABLE = 0x0D


@dataclass
class Rows:
    """A pass's rows, by table, as read from a database (by SQL or by salvage)."""

    meta: dict = field(default_factory=dict)            # key -> decoded JSON value
    frames: dict = field(default_factory=dict)          # idx -> (t_mono, t_wall, off, len, crc, toff, tlen, tcrc)
    wheel: dict = field(default_factory=dict)           # id -> (t_mono, ticks)
    imu: dict = field(default_factory=dict)             # id -> (t, ax, ay, az, gx, gy, gz)
    events: dict = field(default_factory=dict)          # id -> (t_mono | None, kind, detail)
    ground_truth: dict = field(default_factory=dict)    # idx -> position
    bad_meta: list = field(default_factory=list)        # keys whose value is not JSON
    first_seen: dict = field(default_factory=dict)      # (table, key) -> earliest page version


def _num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def frame_row(values) -> tuple | None:
    """``values[1:]`` of a frames row as a clean tuple, or ``None`` if it is not a sound one."""
    if len(values) != 8:
        return None
    t, tw, off, length, crc, toff, tlen, tcrc = values
    if not (_num(t) and _num(tw) and all(_int(x) for x in (off, length, crc, toff, tlen, tcrc))):
        return None
    if off < 0 or length <= 0 or toff < 0 or tlen <= 0 or not (0 <= crc < 2**32 and 0 <= tcrc < 2**32):
        return None
    return (float(t), float(tw), off, length, crc, toff, tlen, tcrc)


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    v = 0
    for k in range(8):
        b = buf[i + k]
        v = (v << 7) | (b & 0x7F)
        if b < 0x80:
            return v, i + k + 1
    return (v << 8) | buf[i + 8], i + 9


def _record(payload: bytes) -> list | None:
    """Decode an SQLite record; ``None`` if it is malformed."""
    try:
        hlen, i = _varint(payload, 0)
        if hlen > len(payload) or hlen < 1:
            return None
        types = []
        while i < hlen:
            t, i = _varint(payload, i)
            types.append(t)
        if i != hlen:
            return None
        out, p = [], hlen
        for t in types:
            if t == 0:
                out.append(None)
            elif 1 <= t <= 6:
                n = (1, 2, 3, 4, 6, 8)[t - 1]
                if p + n > len(payload):
                    return None
                out.append(int.from_bytes(payload[p:p + n], "big", signed=True))
                p += n
            elif t == 7:
                if p + 8 > len(payload):
                    return None
                out.append(struct.unpack(">d", payload[p:p + 8])[0])
                p += 8
            elif t in (8, 9):
                out.append(t - 8)
            elif t >= 12:
                n = (t - 12) // 2
                if p + n > len(payload):
                    return None
                raw = payload[p:p + n]
                p += n
                if t % 2:
                    out.append(raw.decode("utf-8"))
                else:
                    out.append(bytes(raw))
            else:
                return None
        if p != len(payload):
            return None
        return out
    except (IndexError, UnicodeDecodeError, struct.error):
        return None


def leaf_cells(page: bytes, pgno: int, usable: int, lookup) -> list[tuple[int, list]]:
    """``(rowid, values)`` of every cell of a table leaf page (``[]`` for any other page).

    ``lookup(pgno)`` returns the bytes of an overflow page (or ``None``).
    """
    base = 100 if pgno == 1 else 0
    if len(page) < base + 8 or page[base] != _LEAF_TABLE:
        return []
    ncells = int.from_bytes(page[base + 3:base + 5], "big")
    if base + 8 + 2 * ncells > len(page):
        return []
    max_local = usable - 35
    min_local = ((usable - 12) * 32 // 255) - 23
    out = []
    for c in range(ncells):
        ptr = int.from_bytes(page[base + 8 + 2 * c:base + 10 + 2 * c], "big")
        if not base + 8 <= ptr < usable:
            continue
        try:
            size, i = _varint(page, ptr)
            rowid, i = _varint(page, i)
        except IndexError:
            continue
        if rowid >= 1 << 63:
            rowid -= 1 << 64
        if size <= max_local:
            payload = page[i:i + size]
            if len(payload) != size or i + size > usable:
                continue
        else:
            k = min_local + (size - min_local) % (usable - 4)
            local = k if k <= max_local else min_local
            if i + local + 4 > usable:
                continue
            parts = [page[i:i + local]]
            got = local
            nxt = int.from_bytes(page[i + local:i + local + 4], "big")
            seen = set()
            while got < size and nxt and nxt not in seen:
                seen.add(nxt)
                ov = lookup(nxt)
                if ov is None or len(ov) < 4:
                    break
                take = min(size - got, usable - 4)
                parts.append(ov[4:4 + take])
                got += take
                nxt = int.from_bytes(ov[:4], "big")
            payload = b"".join(parts)
            if len(payload) != size:
                continue
        values = _record(payload)
        if values is not None:
            out.append((rowid, values))
    return out


def classify(rows: Rows, rowid: int, values: list, order: int, seen: dict) -> None:
    """File one decoded cell into ``rows`` by its shape; later ``order`` wins."""
    n = len(values)
    table = key = value = None
    if n == 9 and values[0] is None:
        row = frame_row(values[1:])
        if row is not None:
            table, key, value = "frames", rowid, row
    elif n == 8 and values[0] is None and all(_num(v) for v in values[1:]):
        table, key, value = "imu", rowid, tuple(float(v) for v in values[1:])
    elif n == 3 and values[0] is None and _num(values[1]) and _int(values[2]):
        table, key, value = "wheel", rowid, (float(values[1]), values[2])
    elif (n == 4 and values[0] is None and (values[1] is None or _num(values[1]))
          and isinstance(values[2], str) and isinstance(values[3], str)):
        t = None if values[1] is None else float(values[1])
        table, key, value = "events", rowid, (t, values[2], values[3])
    elif n == 2 and isinstance(values[0], str) and isinstance(values[1], str):
        table, key, value = "meta", values[0], values[1]
    elif n == 2 and values[0] is None and _num(values[1]):
        table, key, value = "ground_truth", rowid, float(values[1])
    if table is None:
        return
    first = rows.first_seen.get((table, key))
    if first is None or order < first:
        rows.first_seen[(table, key)] = order
    if seen.get((table, key), -2) > order:
        return
    seen[(table, key)] = order
    getattr(rows, table)[key] = value


def salvage_rows(versions: list[tuple[int, int, bytes]], page_size: int, reserved: int = 0) -> Rows:
    """Rows of every table leaf page in ``versions`` = ``[(order, pgno, page bytes), ...]``.

    ``order`` ranks page versions (the database file's pages below every WAL
    frame, WAL frames by position); a row found in several versions takes the
    value of the latest.  ``meta`` values are JSON-decoded; keys whose value
    is not JSON are listed in ``bad_meta``.
    """
    usable = page_size - reserved
    latest: dict[int, tuple[int, bytes]] = {}
    for order, pgno, page in versions:
        if pgno not in latest or latest[pgno][0] <= order:
            latest[pgno] = (order, page)

    def lookup(p: int):
        hit = latest.get(p)
        return None if hit is None else hit[1]

    rows = Rows()
    seen: dict = {}
    raw_meta = rows.meta
    for order, pgno, page in sorted(versions, key=lambda v: v[0]):
        for rowid, values in leaf_cells(page, pgno, usable, lookup):
            classify(rows, rowid, values, order, seen)
    decoded = {}
    for key, text in raw_meta.items():
        try:
            decoded[key] = json.loads(text)
        except ValueError:
            rows.bad_meta.append(key)
    rows.meta = decoded
    return rows


def db_pages(data: bytes, page_size: int) -> list[tuple[int, int, bytes]]:
    """The database file's pages as ``(order=-1, pgno, bytes)`` versions."""
    return [(-1, k // page_size + 1, data[k:k + page_size])
            for k in range(0, len(data) - page_size + 1, page_size)]


def db_page_size(data: bytes) -> int | None:
    """The page size in a database file's header, or ``None`` when the header is not SQLite's."""
    if len(data) < 100 or data[:16] != b"SQLite format 3\x00":
        return None
    n = int.from_bytes(data[16:18], "big")
    n = 65536 if n == 1 else n
    return n if 512 <= n <= 65536 and n & (n - 1) == 0 else None
