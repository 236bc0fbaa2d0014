"""Reading SQLite's write-ahead log without SQLite, for salvage.

SQLite, when it opens a database, replays the WAL (``pass.sqlite-wal``) up to
the first frame whose checksum fails and ignores the rest; a checkpoint then
discards it.  A flipped byte early in the log would so lose every later
commit.  :func:`parse_wal` reads the log itself
(https://www.sqlite.org/fileformat2.html#walformat) and checks every frame
on its own: frame ``j`` is *intact* when its salts match the header's and
its checksum, seeded with the checksum stored in frame ``j-1`` (the header's
for the first frame), matches the one it stores.  A damaged frame therefore
costs only its own page, not the frames after it.

Layout: a 32-byte header (magic ``0x377f0682`` / ``0x377f0683``, version,
page size, checkpoint sequence, salt-1, salt-2, checksum-1, checksum-2, all
big-endian), then frames of a 24-byte header (page number, database size in
pages after a commit, non-zero only for a commit's last frame, salt-1,
salt-2, checksum-1, checksum-2) and one page.

:func:`read_shm_header` reads the WAL index (``pass.sqlite-shm``) header,
which names the last committed frame SQLite knew of (``mxFrame``): a WAL with
fewer intact frames than that has lost committed frames (a truncated log).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

MAGIC_LE = 0x377F0682  # checksums over little-endian words
MAGIC_BE = 0x377F0683  # checksums over big-endian words
HEADER = 32
FRAME_HEADER = 24
_MASK = 0xFFFFFFFF


def checksum(data: bytes, big_endian: bool, s0: int = 0, s1: int = 0) -> tuple[int, int]:
    """SQLite's WAL checksum of ``data`` (a multiple of 8 bytes), seeded with ``(s0, s1)``."""
    words = struct.unpack(f"{'>' if big_endian else '<'}{len(data) // 4}I", data)
    it = iter(words)
    for x0, x1 in zip(it, it, strict=True):
        s0 = (s0 + x0 + s1) & _MASK
        s1 = (s1 + x1 + s0) & _MASK
    return s0, s1


@dataclass
class WalFrame:
    """One frame of the log: ``index`` (0-based), the page it holds, and whether it is intact."""

    index: int
    offset: int          # byte offset of the frame header in the file
    pgno: int
    commit: int          # database size in pages after the commit, 0 if not a commit frame
    salts_ok: bool
    cksum_ok: bool

    @property
    def intact(self) -> bool:
        return self.salts_ok and self.cksum_ok and self.pgno > 0


@dataclass
class WalInfo:
    """What :func:`parse_wal` found."""

    size: int
    page_size: int
    big_endian: bool
    salts: tuple[int, int]
    header_ok: bool                      # magic, version, page size and header checksum
    header_problem: str = ""
    frames: list[WalFrame] = field(default_factory=list)  # up to the last with matching salts
    partial_bytes: int = 0               # bytes of an incomplete frame at the end

    @property
    def last_commit(self) -> int:
        """Index of the last intact commit frame, or -1."""
        for f in reversed(self.frames):
            if f.intact and f.commit:
                return f.index
        return -1

    @property
    def clean_commit(self) -> int:
        """Index of the last commit frame before the first damaged frame (what SQLite replays), or -1."""
        last = -1
        if not self.header_ok:
            return last
        for f in self.frames:
            if not f.intact:
                break
            if f.commit:
                last = f.index
        return last

    @property
    def damaged(self) -> list[int]:
        """Indices of damaged frames at or before the last intact commit frame."""
        end = self.last_commit
        return [f.index for f in self.frames if f.index <= end and not f.intact]

    @property
    def damaged_after_commit(self) -> list[int]:
        """Damaged frames past the last intact commit (a torn write, or a lost commit)."""
        end = self.last_commit
        return [f.index for f in self.frames if f.index > end and not f.intact]

    def page(self, data: bytes, frame: WalFrame) -> bytes:
        start = frame.offset + FRAME_HEADER
        return data[start:start + self.page_size]


def _valid_page_size(n: int) -> bool:
    return 512 <= n <= 65536 and n & (n - 1) == 0


def parse_wal(data: bytes, db_page_size: int | None = None) -> WalInfo:
    """Parse a WAL file's bytes; never raises on damage (it is reported in the result).

    When the header is damaged, the page size falls back to ``db_page_size``
    (from the database file's header), the byte order to the one the magic is
    closest to, and the salts to those most frames carry; the first frame's
    checksum is then checked against the header's stored checksum as it is.
    """
    size = len(data)
    if size < HEADER:
        return WalInfo(size, db_page_size or 4096, False, (0, 0), False,
                       f"{size} bytes, shorter than the 32-byte header", [], size)
    magic, version, page_size, _seq, salt1, salt2, c1, c2 = struct.unpack(">8I", data[:HEADER])
    problems = []
    if magic not in (MAGIC_LE, MAGIC_BE):
        problems.append(f"bad magic 0x{magic:08x}")
        big_endian = (magic & 1) == 1 if (magic & ~1) == MAGIC_LE else False
    else:
        big_endian = magic == MAGIC_BE
    if version != 3007000:
        problems.append(f"version {version}")
    if not _valid_page_size(page_size):
        problems.append(f"page size {page_size}")
        page_size = db_page_size if db_page_size and _valid_page_size(db_page_size) else 4096
    if not problems and checksum(data[:24], big_endian) != (c1, c2):
        problems.append("header checksum mismatch")
    frame_size = FRAME_HEADER + page_size
    count = (size - HEADER) // frame_size
    partial = (size - HEADER) - count * frame_size
    headers = [struct.unpack_from(">6I", data, HEADER + k * frame_size) for k in range(count)]
    salts = (salt1, salt2)
    if problems and headers:  # trust the salts most frames agree on
        votes: dict[tuple[int, int], int] = {}
        for h in headers:
            votes[(h[2], h[3])] = votes.get((h[2], h[3]), 0) + 1
        best = max(votes.items(), key=lambda kv: kv[1])
        if best[1] > 1 or (salt1, salt2) not in votes:
            salts = best[0]
    info = WalInfo(size, page_size, big_endian, salts, not problems, "; ".join(problems),
                   [], partial)
    last_match = max((k for k, h in enumerate(headers) if (h[2], h[3]) == salts), default=-1)
    prev = (c1, c2)
    for k in range(last_match + 1):
        pgno, commit, s1, s2, k1, k2 = headers[k]
        off = HEADER + k * frame_size
        got = checksum(data[off:off + 8], big_endian, *prev)
        got = checksum(data[off + FRAME_HEADER:off + frame_size], big_endian, *got)
        info.frames.append(WalFrame(k, off, pgno, commit, (s1, s2) == salts, got == (k1, k2)))
        prev = (k1, k2)
    if last_match + 1 < count:  # frames of an earlier generation of the log: not part of it
        info.partial_bytes = 0
    return info


@dataclass
class ShmHeader:
    """The WAL index header: the last committed frame SQLite knew of, and the log's salts."""

    max_frame: int
    n_page: int
    salts: tuple[int, int]
    page_size: int


def read_shm_header(data: bytes) -> ShmHeader | None:
    """The first valid copy of the WAL-index header in ``-shm`` bytes, or ``None``.

    The header (48 bytes, twice at offsets 0 and 48, in the machine's byte
    order) carries its own checksum; a copy that does not match it is ignored.
    """
    for base in (0, 48):
        for order in ("<", ">"):
            if len(data) < base + 48:
                return None
            version, _u, _change, is_init, big_cksum, szpage, mx, npage, _f1, _f2, s1, s2, k1, k2 = \
                struct.unpack_from(f"{order}3I2BH8I", data, base)
            if version != 3007000 or not is_init:
                continue
            # the header checksum covers its first 40 bytes, in native order
            if checksum(data[base:base + 40], order == ">") != (k1, k2):
                continue
            page_size = 65536 if szpage == 1 else szpage
            # salts are stored as they appear in the WAL header bytes (big-endian on disk)
            raw = data[base + 32:base + 40]
            salts = struct.unpack(">2I", raw)
            del big_cksum
            return ShmHeader(mx, npage, salts, page_size)
    return None
