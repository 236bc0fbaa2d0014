"""Finishing an interrupted pass and repairing a damaged one, without losing data.

:func:`recover_pass` (``edge pass recover``) never changes a file before it
has a verified replacement, and keeps what it replaces:

1. It takes the writer lock and reads the pass without changing it: the
   database and its write-ahead log are copied and opened as copies (so
   SQLite's WAL replay and checkpoint happen on the copy), or, when the WAL
   or the database is damaged, their rows are *salvaged* page by page
   (:mod:`edge.passes.wal`, :mod:`edge.passes.salvage`) instead of letting
   SQLite drop everything after the first bad WAL frame.
2. It keeps the longest run of index rows ``0..P-1`` (times strictly
   increasing), and of those every frame whose JPEG and thumbnail bytes
   match their CRC-32s; a frame whose bytes are missing or corrupt is lost,
   the others are renumbered ``0..K-1`` in order.  Ground truth is computed
   from the wheel log at the kept frames' times (or, for given positions,
   the kept frames' positions are kept).
3. It builds a new ``pass.sqlite`` beside the old one and verifies it
   (``integrity_check``, indices ``0..K-1``, every kept frame's CRCs, meta
   and format version, ground truth).  Only then it copies each file it will
   change to ``<name>.orig`` (``.orig.1``, ... if that exists; for the data
   files only the tail it cuts off, as ``<name>.tail.orig``), and replaces
   the originals.  A journal (``recover.journal``) lists the copies while
   files are being replaced, so an interrupted recovery is rolled back by
   the next one.

The report says what was kept and what was not; ``exit_status`` is 0 when
every committed frame is intact, 3 when the pass could be recovered only in
part (or damage was found and repaired).  When nothing usable can be
produced it raises :class:`~edge.errors.PassError` and changes nothing.

:func:`edge.passes.validate.validate_pass` (``edge pass validate``) lists
every problem it finds.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import sqlite3
import tempfile
import zlib
from pathlib import Path

import numpy as np

from edge.atomic import atomic_path, write_text
from edge.errors import PassError
from edge.passes.salvage import Rows, db_page_size, db_pages, frame_row, salvage_rows
from edge.passes.schema import DB_NAME, FORMAT_VERSION, FRAMES_NAME, SCHEMA, THUMBS_NAME
from edge.passes.store import WriterLock, finalise, fsync_dir, pass_dir, write_meta
from edge.passes.wal import parse_wal, read_shm_header

#: Exit status of ``edge pass recover`` when the pass was recovered only in part.
EXIT_PARTIAL = 3
JOURNAL_NAME = "recover.journal"
WAL_SUFFIX, SHM_SUFFIX = "-wal", "-shm"


def recover_pass(path) -> dict:
    """Finalise an interrupted pass, or repair a damaged one, at ``path``; return a report.

    Report keys:

    - ``status``: ``"recovered"`` (an interrupted pass, now complete, nothing
      lost), ``"recovered in part"`` (an interrupted pass with damage),
      ``"repaired"`` (a complete pass that did not validate, rebuilt from
      its intact frames) or ``"already complete"`` (a sound complete pass;
      nothing lost, nothing to do);
    - ``exit_status``: 0, or :data:`EXIT_PARTIAL` (3) when anything
      committed was or may have been lost, or damage was found;
    - ``frames`` kept, ``dropped_frames`` (lost), ``lost_frames`` (their
      original indices, where known), ``truncated_bytes`` (cut off the data
      files), ``kept_files`` (the ``.orig`` copies made), ``damage`` (what
      was found wrong), ``notes`` (what else was done), ``gt_source``.

    Raises :class:`~edge.errors.PassError` if a writer is still running on
    the pass, or if no usable pass can be produced (then no file is changed).
    """
    directory = pass_dir(path)
    lock = WriterLock(directory)
    lock.acquire()
    try:
        notes = []
        if (directory / JOURNAL_NAME).exists():
            _roll_back(directory)
            notes.append(f"an interrupted earlier recovery was rolled back ({JOURNAL_NAME})")
        for stale in directory.glob(".recover-*"):
            shutil.rmtree(stale, ignore_errors=True)
        work = _work_dir(directory)
        try:
            report = _Recovery(directory, work).run()
        except (OSError, sqlite3.Error) as exc:
            full = _out_of_space(directory, exc)
            if full is not None:
                raise full from exc
            raise
        finally:
            shutil.rmtree(work, ignore_errors=True)
        report["notes"] = notes + report["notes"]
        return report
    finally:
        lock.release()


# -- the recovery ---------------------------------------------------------------


class _Recovery:
    def __init__(self, directory: Path, work: Path) -> None:
        self.dir = directory
        self.work = work
        self.db = directory / DB_NAME
        self.wal = directory / (DB_NAME + WAL_SUFFIX)
        self.shm = directory / (DB_NAME + SHM_SUFFIX)
        self.damage: list[str] = []   # what was found wrong (exit status 3)
        self.notes: list[str] = []    # what was done that is not damage
        self.rows_lost = False        # index rows of committed frames may be lost
        self.rowless = 0              # whole frames in the data files' tails without a row
        self.salvaged = False         # rows were read page by page, not by SQLite
        self.regen: dict[int, bytes] = {}  # frame -> thumbnail made again from its JPEG
        self.tx_commits: list[int] = []   # WAL commit frame ends of the transactions used
        self.tx_damaged: set[int] = set()  # transactions (by their end frame) with damage

    # ---- reading ---------------------------------------------------------
    def read_rows(self) -> Rows:
        db_bytes = self.db.read_bytes()
        wal_bytes = self.wal.read_bytes() if self.wal.exists() else b""
        shm_bytes = self.shm.read_bytes() if self.shm.exists() else b""
        page_size = db_page_size(db_bytes)
        if page_size is None:
            self.damage.append(f"{self.db}: the database header is damaged or not SQLite's")
        wal = parse_wal(wal_bytes, page_size) if wal_bytes else None
        wal_damaged = False
        self.commit_end = -1
        if wal is not None:
            self.commit_end = wal.last_commit
            n = len(wal.frames)
            if not wal.header_ok and (n or wal.size > 32):
                self.damage.append(f"{self.wal}: header damaged ({wal.header_problem}); "
                                   f"its {n} frame(s) were read with the salts they carry")
                wal_damaged = True
            if wal.damaged:
                self.damage.append(
                    f"{self.wal}: {len(wal.damaged)} of its {n} frame(s) fail their checksum "
                    f"(first: frame {wal.damaged[0]}); the intact frames after them were kept")
                wal_damaged = True
            torn = [k for k in wal.damaged_after_commit if wal.frames[k].commit]
            if torn:
                self.rows_lost = True
                self.damage.append(
                    f"{self.wal}: frame {torn[0]} after the last intact commit is damaged and "
                    "marks a commit; that batch is lost")
                wal_damaged = True
            shm = read_shm_header(shm_bytes) if shm_bytes else None
            if shm is not None and shm.salts == wal.salts and shm.max_frame > wal.last_commit + 1:
                held = min(shm.max_frame, len(wal.frames))
                self.damage.append(
                    f"{self.wal}: its index ({self.shm.name}) names {shm.max_frame} committed "
                    f"frames but the last intact commit is frame {wal.last_commit}: the log was "
                    + ("truncated; the commits past its end are lost" if held < shm.max_frame
                       else "damaged; the intact frames of the later commits were kept"))
                if held == shm.max_frame:  # the whole log is there: its intact frames count
                    self.commit_end = held - 1
                self.rows_lost = True
                wal_damaged = True
            if wal.partial_bytes and not wal_damaged:
                self.notes.append(f"{self.wal}: the last {wal.partial_bytes} bytes are a "
                                  "frame that was never completed (uncommitted)")
        if not wal_damaged and page_size is not None:
            rows = self._rows_by_sqlite(db_bytes, wal_bytes)
            if rows is not None:
                return rows
        size = page_size or (wal.page_size if wal is not None else 4096)
        reserved = db_bytes[20] if page_size is not None else 0
        versions = db_pages(db_bytes, size)
        if wal is not None:
            end = self.commit_end
            versions += [(f.index, f.pgno, wal.page(wal_bytes, f)) for f in wal.frames
                         if f.intact and f.index <= end]
        self.salvaged = True
        self._transactions(wal)
        self.notes.append("rows were salvaged page by page from the database"
                          + (" and its WAL" if wal is not None else ""))
        return salvage_rows(versions, size, reserved)

    def _transactions(self, wal) -> None:
        """The WAL's transactions up to ``commit_end`` and which of them hold a damaged frame."""
        if wal is None:
            return
        start = 0
        for f in wal.frames[:self.commit_end + 1]:
            if (f.intact and f.commit) or f.index == self.commit_end:
                if any(not g.intact for g in wal.frames[start:f.index + 1]):
                    self.tx_damaged.add(f.index)
                self.tx_commits.append(f.index)
                start = f.index + 1

    def _tx(self, order: int) -> int:
        """The transaction (its last frame) that wrote a page version; -1 for the database file."""
        import bisect

        if order < 0 or not self.tx_commits:
            return -1
        return self.tx_commits[min(bisect.bisect_left(self.tx_commits, order),
                                   len(self.tx_commits) - 1)]

    def _rows_by_sqlite(self, db_bytes: bytes, wal_bytes: bytes) -> Rows | None:
        """Rows read by SQLite from a copy (which replays the WAL copy), or ``None`` if damaged."""
        image = self.work / "image.sqlite"
        image.write_bytes(db_bytes)
        if wal_bytes:
            (self.work / ("image.sqlite" + WAL_SUFFIX)).write_bytes(wal_bytes)
        try:
            conn = sqlite3.connect(image, isolation_level=None)
            try:
                check = [r[0] for r in conn.execute("PRAGMA integrity_check").fetchall()]
                if check != ["ok"]:
                    self.damage.append(f"{self.db}: integrity_check: " + "; ".join(check[:3]))
                    return None
                rows = Rows()
                for key, value in conn.execute("SELECT key, value FROM meta"):
                    try:
                        rows.meta[key] = json.loads(value)
                    except (TypeError, ValueError):
                        rows.bad_meta.append(key)
                for r in conn.execute("SELECT * FROM frames ORDER BY idx"):
                    row = frame_row(tuple(r[1:]))
                    if row is not None and isinstance(r[0], int):
                        rows.frames[r[0]] = row
                rows.wheel = {r[0]: (r[1], r[2]) for r in
                              conn.execute("SELECT id, t_mono, ticks FROM wheel ORDER BY id")}
                rows.imu = {r[0]: tuple(r[1:]) for r in
                            conn.execute("SELECT * FROM imu ORDER BY id")}
                rows.events = {r[0]: tuple(r[1:]) for r in
                               conn.execute("SELECT id, t_mono, kind, detail FROM events ORDER BY id")}
                rows.ground_truth = {r[0]: r[1] for r in
                                     conn.execute("SELECT idx, position FROM ground_truth")}
                return rows
            finally:
                conn.close()
        except sqlite3.DatabaseError as exc:
            self.damage.append(f"{self.db}: SQLite cannot read it ({exc})")
            return None

    # ---- deciding ----------------------------------------------------------
    def run(self) -> dict:
        rows = self.read_rows()
        meta = dict(rows.meta)
        if rows.bad_meta:
            self.damage.append(f"{self.db}: meta values of {', '.join(sorted(rows.bad_meta))} "
                               "are not JSON; they were dropped")
        version = meta.get("format_version")
        if version is None:
            if not rows.frames:
                raise PassError(
                    f"{self.db}: neither the pass's metadata nor any frame row can be read "
                    "from the database or its WAL; nothing usable can be recovered "
                    "(no file was changed)")
            self.damage.append(
                f"{self.db}: the meta rows (format_version, route, metres_per_tick, ...) are "
                f"unreadable although {len(rows.frames)} frame row(s) survive; a minimal "
                "meta was rebuilt from the frames (no ground truth without metres_per_tick)")
            meta = self._rebuild_meta(rows)
        elif version != FORMAT_VERSION:
            raise PassError(f"{self.db}: pass format version {version!r} is not "
                            f"{FORMAT_VERSION}; use a matching edge release (no file was changed)")
        complete = meta.get("complete") is True
        if complete and meta.get("frames") != len(rows.frames):
            self.damage.append(f"{self.db}: meta frames = {meta.get('frames')!r} but "
                               f"{len(rows.frames)} frame rows were read")
        kept, lost = self._select_frames(rows, complete, meta)
        wheel = self._select_wheel(rows)
        wheel_rows = wheel if wheel is not None else [(i, *v) for i, v in sorted(rows.wheel.items())]
        if kept and (wheel is not None or self.rows_lost or self.tx_damaged):
            # a frame after the last readable wheel sample takes that sample's count; if
            # committed wheel samples after it may be lost (wheel rows cut, a truncated log,
            # a damaged transaction at or after the one that wrote that sample), its position
            # could be wrong: drop such frames
            t_end = wheel_rows[-1][1] if wheel_rows else -math.inf
            tx_w = (self._tx(rows.first_seen.get(("wheel", wheel_rows[-1][0]), -1))
                    if wheel_rows else -2)
            maybe_lost = (wheel is not None or self.rows_lost
                          or any(tx >= tx_w for tx in self.tx_damaged))
            late = [k for k in kept if rows.frames[k][0] > t_end] if maybe_lost else []
            if late:
                self.damage.append(
                    f"{len(late)} frame(s) after the last readable wheel sample (from frame "
                    f"{late[0]}) were dropped: their wheel rows may be lost, so their ground "
                    "truth could be wrong")
                kept = [k for k in kept if rows.frames[k][0] <= t_end]
                lost = sorted(set(lost) | set(late))
        if not kept and (rows.frames or self.damage):
            have = (f"none of its {len(rows.frames)} frame row(s) could be kept"
                    if rows.frames else "no frame row can be read")
            raise PassError(
                f"{self.dir}: {have} ({'; '.join(self.damage)}); nothing usable can be "
                "recovered (no file was changed)")
        gt_positions = None
        if complete and meta.get("gt_source") == "given":
            if all(k in rows.ground_truth for k in kept):
                gt_positions = np.array([rows.ground_truth[k] for k in kept], dtype=np.float64)
            else:
                self.damage.append("the given ground-truth positions of some kept frames are "
                                   "unreadable; the pass has no ground truth now")
        if complete and meta.get("gt_source") == "wheel":
            self._check_stored_gt(rows, kept, wheel_rows, meta)
        has_wal = self.wal.exists() and self.wal.stat().st_size > 0
        if complete and not self.damage and not lost and not has_wal:
            return self._report("already complete", kept, lost, 0, [], meta.get("gt_source"))
        return self._rebuild(rows, meta, complete, kept, lost, wheel_rows, gt_positions)

    def _rebuild_meta(self, rows: Rows) -> dict:
        from edge.passes import codec

        meta = {"format_version": FORMAT_VERSION, "complete": False, "position_unit": "m",
                "pass_id": self.dir.stem, "meta_lost": True}
        first = rows.frames.get(0)
        if first is not None:
            with open(self.dir / THUMBS_NAME, "rb") as fh:
                fh.seek(first[5])
                head = fh.read(8)
            meta["thumb_codec"] = "png" if head.startswith(b"\x89PNG") else "raw"
            meta["thumb_shape"] = [117, 208, 3]
            with open(self.dir / FRAMES_NAME, "rb") as fh:
                fh.seek(first[2])
                size = codec.jpeg_size(fh.read(first[3]))
            if size is not None:
                meta["width"], meta["height"] = size
        return meta

    def _select_frames(self, rows: Rows, complete: bool, meta: dict) -> tuple[list[int], list[int]]:
        """(kept original indices, lost original indices), checking each frame's bytes."""
        frames = rows.frames
        p = 0
        while p in frames and (p == 0 or frames[p][0] > frames[p - 1][0]):
            p += 1
        lost = []
        beyond = [k for k in frames if k >= p]
        if beyond:
            top = max(beyond)
            lost = list(range(p, top + 1))
            why = ("missing" if p not in frames else
                   f"its time {frames[p][0]!r} is not after frame {p - 1}'s")
            self.damage.append(
                f"frame rows {p}..{top} were dropped: row {p} is {why}, so only rows "
                f"0..{p - 1} are a verified run")
        sizes = {}
        fds = {}
        for name in (FRAMES_NAME, THUMBS_NAME):
            try:
                fds[name] = os.open(self.dir / name, os.O_RDONLY)
                sizes[name] = os.fstat(fds[name]).st_size
            except FileNotFoundError:
                sizes[name] = -1
                if p:
                    self.damage.append(f"{self.dir / name} is missing")
        kept, missing, corrupt = [], [], []
        thumb_codec = meta.get("thumb_codec", "raw")
        try:
            for k in range(p):
                _t, _tw, off, length, crc, toff, tlen, tcrc = frames[k]
                if sizes[FRAMES_NAME] < off + length:
                    missing.append(k)
                    continue
                jpeg = os.pread(fds[FRAMES_NAME], length, off)
                if zlib.crc32(jpeg) != crc:
                    corrupt.append(k)
                    continue
                if (sizes[THUMBS_NAME] < toff + tlen
                        or zlib.crc32(os.pread(fds[THUMBS_NAME], tlen, toff)) != tcrc):
                    thumb = _thumbnail_of(jpeg, thumb_codec)  # derived data: make it again
                    if thumb is None:
                        corrupt.append(k)
                        continue
                    self.regen[k] = thumb
                kept.append(k)
        finally:
            for fd in fds.values():
                os.close(fd)
        if self.regen:
            first = min(self.regen)
            self.damage.append(
                f"the thumbnails of {len(self.regen)} frame(s) (first: frame {first}) are "
                f"missing or corrupt in {THUMBS_NAME}; they were made again from the frames' "
                "intact JPEGs and appended to it")
        if missing:
            self.damage.append(
                f"{len(missing)} frame(s) have no bytes in the data files (first: frame "
                f"{missing[0]}); {'truncated or missing files' if complete else 'never written'}")
        if corrupt:
            self.damage.append(f"{len(corrupt)} frame(s) fail their CRC-32 (first: frame "
                               f"{corrupt[0]}): their bytes are corrupt")
        return kept, sorted(set(lost) | set(missing) | set(corrupt))

    def _select_wheel(self, rows: Rows) -> list | None:
        """The wheel rows as ``[(id, t, ticks)]`` when some were lost (cut at the loss), else ``None``."""
        ids = sorted(rows.wheel)
        good = []
        for n, i in enumerate(ids, start=1):
            t, ticks = rows.wheel[i]
            if i != n or (good and t < good[-1][1]):
                break
            good.append((i, t, ticks))
        if len(good) == len(ids):
            return None
        self.damage.append(f"wheel rows after id {len(good)} were dropped "
                           f"({len(ids) - len(good)} row(s) after a missing or out-of-order one)")
        return good

    def _check_stored_gt(self, rows, kept, wheel_rows, meta) -> None:
        from edge.passes.groundtruth import positions_from_wheel

        mpt = meta.get("metres_per_tick")
        if not (wheel_rows and mpt and kept):
            return
        w = np.array([(t, k) for _i, t, k in wheel_rows], dtype=np.float64)
        t = np.array([rows.frames[k][0] for k in kept])
        expected = positions_from_wheel(t, w[:, 0], w[:, 1], mpt)
        stored = np.array([rows.ground_truth.get(k, np.nan) for k in kept], dtype=np.float64)
        bad = ~np.isclose(stored, expected, rtol=1e-9, atol=1e-12)
        if bad.any():
            i = int(np.argmax(bad))
            self.damage.append(f"stored ground truth of frame {kept[i]} ({stored[i]!r}) is not "
                               f"the wheel log's {float(expected[i])!r}; recomputed from the wheel log")

    # ---- building and replacing ------------------------------------------
    def _rebuild(self, rows, meta, complete, kept, lost, wheel_rows, gt_positions) -> dict:
        ends = [0, 0]
        for k in kept:
            f = rows.frames[k]
            ends[0] = max(ends[0], f[2] + f[3])
            if k not in self.regen:
                ends[1] = max(ends[1], f[5] + f[6])
        cuts = {}
        if not complete:  # an interrupted pass: cut the data files' uncommitted tails
            for name, end in zip((FRAMES_NAME, THUMBS_NAME), ends, strict=True):
                path = self.dir / name
                if path.exists() and path.stat().st_size > end:
                    cuts[name] = (end, path.stat().st_size)
        self._tail_estimate(rows, meta, kept, cuts)
        thumbs = self.dir / THUMBS_NAME
        size_now = thumbs.stat().st_size if thumbs.exists() else -1
        base = cuts[THUMBS_NAME][0] if THUMBS_NAME in cuts else max(size_now, 0)
        pending = bytearray()
        for k in kept:  # regenerated thumbnails go to the end of thumbs.bin
            if k in self.regen:
                data = self.regen[k]
                f = rows.frames[k]
                rows.frames[k] = (*f[:5], base + len(pending), len(data), zlib.crc32(data))
                pending += data
        if pending:
            ends[1] = max(ends[1], base + len(pending))
        truncated = sum(size - end for end, size in cuts.values())
        if complete and not self.damage and not lost:
            status = "already complete"
        elif complete:
            status = "repaired"
        else:
            status = "recovered in part" if self.damage or lost else "recovered"
        kept_files: list[str] = []
        journal = self.dir / JOURNAL_NAME
        journal_written = False
        try:
            with atomic_path(self.db) as tmp:
                gt = self._write_db(tmp, rows, meta, complete, status, kept, lost, wheel_rows,
                                    gt_positions, truncated)
                self._verify(tmp, kept, ends, (base, bytes(pending)))
                entries = self._keep_originals(cuts, kept_files)
                if pending and THUMBS_NAME not in cuts:
                    entries["tails"].append([THUMBS_NAME, base, size_now, None])
                write_text(journal, json.dumps(entries, indent=1))
                journal_written = True
                for p in (self.wal, self.shm):
                    if p.exists():
                        p.unlink()
                for name, (end, _size) in cuts.items():
                    with open(self.dir / name, "r+b") as fh:
                        fh.truncate(end)
                        os.fsync(fh.fileno())
                if pending:
                    with open(thumbs, "r+b" if thumbs.exists() else "wb") as fh:
                        fh.truncate(base)
                        fh.seek(base)
                        fh.write(pending)
                        fh.flush()
                        os.fsync(fh.fileno())
        except BaseException:
            if journal_written:
                _roll_back(self.dir)
            raise
        fsync_dir(self.dir)
        journal.unlink()
        fsync_dir(self.dir)
        return self._report(status, kept, lost, truncated, kept_files, gt)

    def _tail_estimate(self, rows, meta, kept, cuts) -> None:
        """Say how many frames' bytes lie past the last kept frame, and flag lost commits."""
        if THUMBS_NAME not in cuts:
            return
        end, size = cuts[THUMBS_NAME]
        with open(self.dir / THUMBS_NAME, "rb") as fh:
            fh.seek(end)
            tail = fh.read(size - end)
        n = count_thumbnails(tail, meta.get("thumb_codec", "raw"))
        beyond_rows = n - sum(1 for f in rows.frames.values() if f[5] >= end)
        batch = meta.get("commit_frames")
        self.rowless = max(0, beyond_rows)
        if isinstance(batch, int) and beyond_rows > batch:
            self.damage.append(
                f"the data files hold {beyond_rows} whole frame(s) without an index row past the "
                f"last kept one, more than one uncommitted batch ({batch}): index rows of "
                f"committed frames were lost; their bytes are kept in the .tail.orig files")
        elif beyond_rows > 0 and self.rows_lost:
            self.damage.append(
                f"the data files hold {beyond_rows} whole frame(s) without an index row past "
                "the last kept one: committed frames whose rows were lost, or the uncommitted "
                "batch; their bytes are kept in the .tail.orig files")
        elif beyond_rows > 0:
            self.notes.append(f"{beyond_rows} frame(s) past the last committed one were never "
                              "committed; their bytes were cut off")

    def _write_db(self, tmp, rows, meta, complete, status, kept, lost, wheel_rows,
                  gt_positions, truncated) -> None:
        conn = sqlite3.connect(tmp, isolation_level=None)
        try:
            conn.executescript(SCHEMA)
            conn.execute("BEGIN")
            write_meta(conn, meta)
            conn.executemany("INSERT INTO frames VALUES (?,?,?,?,?,?,?,?,?)",
                             [(n, *rows.frames[k]) for n, k in enumerate(kept)])
            conn.executemany("INSERT INTO wheel (id, t_mono, ticks) VALUES (?,?,?)",
                             wheel_rows)
            conn.executemany("INSERT INTO imu VALUES (?,?,?,?,?,?,?,?)",
                             [(i, *v) for i, v in sorted(rows.imu.items())])
            conn.executemany("INSERT INTO events (id, t_mono, kind, detail) VALUES (?,?,?,?)",
                             [(i, *v) for i, v in sorted(rows.events.items())])
            if complete and status == "already complete":
                conn.executemany("INSERT INTO ground_truth VALUES (?, ?)",
                                 [(n, rows.ground_truth[k]) for n, k in enumerate(kept)
                                  if k in rows.ground_truth])
            detail = (f"dropped_frames={len(lost)} truncated_bytes={truncated}"
                      + (f" lost_frames={frame_ranges(lost)}" if lost else ""))
            if status != "already complete":
                conn.execute("INSERT INTO events (t_mono, kind, detail) VALUES (NULL, ?, ?)",
                             ("repaired" if complete else "recovered", detail))
            conn.execute("COMMIT")
            if status != "already complete":
                extra = {"repaired": True} if complete else {"recovered": True}
                if lost:
                    extra["lost_frames"] = lost
                if complete and meta.get("gt_source") == "given" and gt_positions is None:
                    conn.execute("DELETE FROM ground_truth")
                meta = {**meta, **finalise(conn, gt_positions, extra)}
            conn.execute("PRAGMA journal_mode=DELETE")
        finally:
            conn.close()
        return meta.get("gt_source")

    def _verify(self, tmp, kept, ends, pending) -> None:
        """Check the new database before anything is replaced; raise PassError if unsound."""
        conn = sqlite3.connect(f"{Path(tmp).resolve().as_uri()}?mode=ro", uri=True)
        try:
            problems = []
            check = [r[0] for r in conn.execute("PRAGMA integrity_check").fetchall()]
            if check != ["ok"]:
                problems.append("integrity_check: " + "; ".join(check[:3]))
            meta = {k: json.loads(v) for k, v in conn.execute("SELECT key, value FROM meta")}
            if meta.get("format_version") != FORMAT_VERSION or meta.get("complete") is not True:
                problems.append("meta lacks format_version/complete")
            got = conn.execute("SELECT * FROM frames ORDER BY idx").fetchall()
            if [r[0] for r in got] != list(range(len(kept))) or meta.get("frames") != len(kept):
                problems.append("frame indices are not 0..K-1")
            thumbs = self.dir / THUMBS_NAME
            with open(self.dir / FRAMES_NAME, "rb") if kept else _nothing() as fj, \
                    open(thumbs, "rb") if kept and thumbs.exists() else _nothing() as ft:
                for r in got:
                    for fh, off, length, crc, end in ((fj, r[3], r[4], r[5], ends[0]),
                                                      (ft, r[6], r[7], r[8], ends[1])):
                        if fh is ft and pending[1] and off >= pending[0]:
                            data = pending[1][off - pending[0]:off - pending[0] + length]
                        else:
                            fh.seek(off)
                            data = fh.read(length)
                        if zlib.crc32(data) != crc or off + length > end:
                            problems.append(f"frame {r[0]}: bytes do not match their CRC")
                            break
            gt = conn.execute("SELECT count(*) FROM ground_truth").fetchone()[0]
            if meta.get("gt_source") in ("wheel", "given") and gt != len(kept):
                problems.append(f"ground truth has {gt} rows for {len(kept)} frames")
            if problems:
                raise PassError(f"{self.dir}: the recovered database did not verify "
                                f"({'; '.join(problems[:3])}); no file was changed")
        finally:
            conn.close()

    def _keep_originals(self, cuts: dict, kept_files: list) -> dict:
        """Keep what will change as ``.orig`` files (fsynced); return the journal's entries.

        The database, its WAL and its index are kept as hard links to the
        originals (they are replaced or removed, never written in place), so
        keeping them costs no space; on a filesystem without hard links they
        are copied.
        """
        entries = {"copies": [], "tails": []}
        for live in (self.db, self.wal, self.shm):
            if live.exists():
                orig = _unique(live.with_name(live.name + ".orig"))
                _keep_synced(live, orig)
                entries["copies"].append([live.name, orig.name])
                kept_files.append(orig.name)
        for name, (end, size) in cuts.items():
            orig = _unique(self.dir / f"{name}.tail.orig")
            with open(self.dir / name, "rb") as src, open(orig, "wb") as dst:
                src.seek(end)
                shutil.copyfileobj(src, dst)
                dst.flush()
                os.fsync(dst.fileno())
            entries["tails"].append([name, end, size, orig.name])
            kept_files.append(orig.name)
        fsync_dir(self.dir)
        return entries

    def _report(self, status, kept, lost, truncated, kept_files, gt) -> dict:
        partial = bool(self.damage or lost)
        return {"status": status, "exit_status": EXIT_PARTIAL if partial else 0,
                "frames": len(kept), "dropped_frames": len(lost), "lost_frames": lost,
                "truncated_bytes": truncated, "frames_without_rows": self.rowless,
                "kept_files": kept_files,
                "damage": list(self.damage), "notes": list(self.notes), "gt_source": gt}


# -- helpers ----------------------------------------------------------------------


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def frame_ranges(indices: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5,9"``."""
    out, start = [], None
    for i, k in enumerate(indices):
        if start is None:
            start = k
        if i + 1 == len(indices) or indices[i + 1] != k + 1:
            out.append(str(start) if start == k else f"{start}-{k}")
            start = None
    return ",".join(out)


def _unique(path: Path) -> Path:
    """``path`` if it does not exist, else ``path.1``, ``path.2``, ..."""
    if not path.exists():
        return path
    n = 1
    while path.with_name(f"{path.name}.{n}").exists():
        n += 1
    return path.with_name(f"{path.name}.{n}")


def _keep_synced(src: Path, dst: Path) -> None:
    """``dst`` holds ``src``'s bytes, on the disk: a hard link where the filesystem has them."""
    try:
        os.link(src, dst)
    except OSError as exc:
        if exc.errno in (errno.EEXIST, errno.ENOENT, errno.ENOSPC, errno.EROFS, errno.EACCES):
            raise
        _copy_synced(src, dst)
        return
    fd = os.open(dst, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _work_dir(directory: Path) -> Path:
    """Where the database and its WAL are copied to be read by SQLite: the system's
    temporary folder (off the pass's filesystem, which may be full), else the pass.
    The folder's name carries this process's id; folders of recoveries that were
    killed (their process is gone) are removed first."""
    from edge.atomic import pid_alive

    prefix = f"edge-recover-{os.getpid()}-"
    for stale in Path(tempfile.gettempdir()).glob("edge-recover-*"):
        pid = stale.name.split("-")[2] if stale.name.count("-") >= 3 else ""
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(stale, ignore_errors=True)
    try:
        return Path(tempfile.mkdtemp(prefix=prefix))
    except OSError:
        return Path(tempfile.mkdtemp(prefix=".recover-", dir=directory))


def space_needed(directory: Path) -> int:
    """About how many bytes ``edge pass recover`` writes on the pass's filesystem: the new
    ``pass.sqlite`` (at most the database and its WAL together) and the journal."""
    total = 64 * 1024
    for name in (DB_NAME, DB_NAME + WAL_SUFFIX):
        try:
            total += (directory / name).stat().st_size
        except OSError:
            pass
    return total


def _out_of_space(directory: Path, exc: BaseException) -> PassError | None:
    """A :class:`PassError` saying how much space recovery needs, if ``exc`` is a full disk."""
    full = (isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)) or (
        isinstance(exc, sqlite3.Error) and (
            (getattr(exc, "sqlite_errorcode", 0) or 0) & 0xFF == 13 or "disk is full" in str(exc)))
    if not full:
        return None
    try:
        st = os.statvfs(directory)
        free = f"{st.f_bavail * st.f_frsize / 1024:.0f} kB are free"
    except OSError:
        free = "the free space is unknown"
    return PassError(
        f"{directory}: the disk is full ({exc.strerror if isinstance(exc, OSError) else exc}); "
        f"edge pass recover needs about {space_needed(directory) / 1024:.0f} kB free on the "
        f"pass's filesystem (a new {DB_NAME} is written beside the old one, which is kept), "
        f"{free}; free some space (df -h) and run again ("
        + ("the next run restores the originals first, from " + JOURNAL_NAME
           if (directory / JOURNAL_NAME).exists() else "no file was changed") + ")")


def _copy_synced(src: Path, dst: Path) -> None:
    with open(src, "rb") as fi, open(dst, "xb") as fo:
        shutil.copyfileobj(fi, fo)
        fo.flush()
        os.fsync(fo.fileno())


def _roll_back(directory: Path) -> None:
    """Undo a recovery interrupted while it replaced files (from ``recover.journal``)."""
    journal = directory / JOURNAL_NAME
    try:
        entries = json.loads(journal.read_text())
        copies, tails = entries["copies"], entries["tails"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise PassError(f"{journal}: an interrupted recovery left a journal that cannot be "
                        f"read ({exc}); restore the files from their .orig copies by hand, "
                        "then delete it") from None
    for live, orig in copies:  # pass.sqlite first, then its -wal and -shm
        with atomic_path(directory / live) as tmp:
            shutil.copyfile(directory / orig, tmp)
    for name, end, size, orig in tails:  # cut tails (orig) and appended thumbnails (None)
        path = directory / name
        if size < 0:  # the file was made by the recovery
            if path.exists():
                path.unlink()
        elif path.stat().st_size != size:
            with open(path, "r+b") as fh:
                fh.truncate(end)
                if orig is not None:
                    fh.seek(end)
                    with open(directory / orig, "rb") as src:
                        shutil.copyfileobj(src, fh)
                fh.flush()
                os.fsync(fh.fileno())
    fsync_dir(directory)
    journal.unlink()


def _thumbnail_of(jpeg: bytes, thumb_codec: str) -> bytes | None:
    """A frame's thumbnail bytes made from its JPEG, as the writer makes them; ``None`` if it
    does not decode."""
    from edge.passes import codec

    size = codec.jpeg_size(jpeg)
    thumb = None if size is None else codec.thumbnail_from_jpeg(jpeg, size)
    return None if thumb is None else codec.encode_thumbnail(thumb, thumb_codec)


def count_thumbnails(data: bytes, thumb_codec: str) -> int:
    """How many whole thumbnails ``data`` (a run of ``thumbs.bin``) holds."""
    from edge.passes.codec import THUMB_BYTES

    if thumb_codec == "raw":
        return len(data) // THUMB_BYTES
    n, i = 0, 0
    while data.startswith(b"\x89PNG\r\n\x1a\n", i):
        i += 8
        while i + 8 <= len(data):
            length = int.from_bytes(data[i:i + 4], "big")
            kind = data[i + 4:i + 8]
            i += 12 + length
            if kind == b"IEND":
                break
        else:
            return n
        if i > len(data):
            return n
        n += 1
    return n
