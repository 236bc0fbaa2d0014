"""Finishing an interrupted pass, and checking a pass's integrity.

:func:`recover_pass` finalises a pass whose writer was killed or lost power:
SQLite replays its write-ahead log (keeping every committed batch), the
uncommitted tails of ``frames.mjpeg`` and ``thumbs.bin`` are cut off, ground
truth is computed and the pass is marked complete with ``recovered`` = true.
Running it again on a complete pass changes nothing (idempotent).

:func:`validate_pass` lists every integrity problem it finds.
"""

from __future__ import annotations

import os
import sqlite3
import zlib

import numpy as np

from edge.errors import PassError
from edge.passes import codec
from edge.passes.schema import DB_NAME, FORMAT_VERSION, FRAMES_NAME, THUMBS_NAME
from edge.passes.store import WriterLock, connect, finalise, fsync_dir, pass_dir, read_meta


def recover_pass(path) -> dict:
    """Finalise the interrupted pass at ``path``; return a report.

    Report keys: ``status`` (``"recovered"`` or ``"already complete"``),
    ``frames``, ``dropped_frames`` (index rows whose bytes never reached the
    disk, possible only for passes written with ``durable=False``),
    ``truncated_bytes`` (uncommitted tail cut off), ``gt_source``.

    Raises :class:`~edge.errors.PassError` if a writer is still running on
    the pass, or if the database itself is unreadable.
    """
    directory = pass_dir(path)
    db = directory / DB_NAME
    lock = WriterLock(directory)
    lock.acquire()
    try:
        conn = connect(db, readonly=False)
        try:
            meta = read_meta(conn, db)
            if meta.get("format_version") != FORMAT_VERSION:
                raise PassError(f"{db}: pass format version {meta.get('format_version')!r} "
                                f"is not {FORMAT_VERSION}; use a matching edge release")
            n = conn.execute("SELECT count(*) FROM frames").fetchone()[0]
            if meta.get("complete"):
                if conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal":
                    try:  # finalised while a reader was open: make it one file now
                        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
                        conn.execute("PRAGMA journal_mode=DELETE")
                    except sqlite3.OperationalError:
                        pass
                return {"status": "already complete", "frames": n, "dropped_frames": 0,
                        "truncated_bytes": 0, "gt_source": meta.get("gt_source")}
            dropped, truncated = _trim(conn, directory)
            conn.execute("INSERT INTO events (t_mono, kind, detail) VALUES (NULL, 'recovered', ?)",
                         (f"dropped_frames={dropped} truncated_bytes={truncated}",))
            fields = finalise(conn, None, {"recovered": True})
        finally:
            conn.close()
        fsync_dir(directory)
    finally:
        lock.release()
    return {"status": "recovered", "frames": fields["frames"], "dropped_frames": dropped,
            "truncated_bytes": truncated, "gt_source": fields["gt_source"]}


def _trim(conn, directory) -> tuple[int, int]:
    """Drop index rows past the data files' ends; cut the files to the committed length."""
    sizes = {name: os.path.getsize(directory / name) if (directory / name).exists() else 0
             for name in (FRAMES_NAME, THUMBS_NAME)}
    rows = conn.execute(
        "SELECT idx FROM frames WHERE offset + length > ? OR thumb_offset + thumb_length > ? "
        "ORDER BY idx LIMIT 1", (sizes[FRAMES_NAME], sizes[THUMBS_NAME])).fetchone()
    dropped = 0
    if rows is not None:
        first_bad = rows[0]
        dropped = conn.execute("SELECT count(*) FROM frames WHERE idx >= ?", (first_bad,)).fetchone()[0]
        conn.execute("DELETE FROM frames WHERE idx >= ?", (first_bad,))
    ends = conn.execute("SELECT coalesce(max(offset + length), 0), "
                        "coalesce(max(thumb_offset + thumb_length), 0) FROM frames").fetchone()
    truncated = 0
    for name, end in zip((FRAMES_NAME, THUMBS_NAME), ends, strict=True):
        path = directory / name
        with open(path, "ab") as fh:
            size = fh.seek(0, os.SEEK_END)
            if size > end:
                fh.truncate(end)
                truncated += size - end
            fh.flush()
            os.fsync(fh.fileno())
    return dropped, truncated


def validate_pass(path, progress_desc: str | None = None) -> list[str]:
    """Check the pass at ``path``; return the problems found (empty when it is sound).

    Checks: SQLite ``PRAGMA quick_check``; the pass is complete; frame
    ``t_mono`` strictly increasing and ``t_wall`` finite; wheel times not
    decreasing; every frame's JPEG matches its CRC and decodes; every
    thumbnail is present, matches its CRC and has shape ``(117, 208, 3)``;
    one finite ground-truth position per frame.
    """
    from edge.passes.reader import PassReader
    from edge.progress import progress

    problems: list[str] = []
    reader = PassReader(path)
    try:
        check = reader._conn.execute("PRAGMA quick_check").fetchall()
        if [r[0] for r in check] != ["ok"]:
            problems.append(f"{reader.path / DB_NAME}: quick_check: "
                            + "; ".join(r[0] for r in check[:5]))
        if not reader.complete:
            problems.append(f"{reader.path} is incomplete (interrupted recording); "
                            "run `edge pass recover` on it")
        t, tw = reader.times(), reader.wall_times()
        if t.size > 1 and np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0)) + 1
            problems.append(f"frame {i}: t_mono {float(t[i])!r} is not after frame {i - 1}'s "
                            f"{float(t[i - 1])!r}")
        if not np.isfinite(tw).all():
            problems.append("some frames have a non-finite t_wall")
        wt, _ = reader.wheel()
        if wt.size > 1 and np.any(np.diff(wt) < 0):
            problems.append(f"wheel sample {int(np.argmax(np.diff(wt) < 0)) + 1}: time goes backwards")
        size = (reader.meta.get("width"), reader.meta.get("height"))
        bad_frames, bad_thumbs = [], []
        items = range(len(reader))
        if progress_desc:
            items = progress(items, total=len(reader), desc=progress_desc, unit="frame")
        for i in items:
            try:
                jpeg = reader.jpeg(i)
                got = codec.jpeg_size(jpeg)
                if got is None or (None not in size and got != size):
                    raise PassError("size")
                if codec.decode_jpeg(jpeg, codec.reduction_for(*got)) is None:
                    raise PassError("decode")
            except PassError:
                bad_frames.append(i)
            off, length, crc = (int(v) for v in reader._idx[i, 3:])
            data = os.pread(reader._thumbs, length, off)
            if zlib.crc32(data) != crc or codec.decode_thumbnail(data, reader.thumb_codec) is None:
                bad_thumbs.append(i)
        if bad_frames:
            problems.append(f"{len(bad_frames)} frame(s) corrupt or not decodable in "
                            f"{reader.path / FRAMES_NAME}, first: frame {bad_frames[0]}")
        if bad_thumbs:
            problems.append(f"{len(bad_thumbs)} thumbnail(s) missing or corrupt in "
                            f"{reader.path / THUMBS_NAME}, first: frame {bad_thumbs[0]}")
        try:
            pos = reader.positions()
            if not np.isfinite(pos).all():
                problems.append("ground truth holds non-finite positions")
        except PassError as exc:
            problems.append(str(exc))
    finally:
        reader.close()
    return problems
