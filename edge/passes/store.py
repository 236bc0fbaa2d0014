"""Low-level pieces shared by the writer, the reader and recovery.

Opening the pass's SQLite file, the writer's lock, durable appends, and
*finalisation* (ground truth, ``complete`` flag, switch to a single file),
which both :class:`~edge.passes.writer.PassWriter` and
:func:`~edge.passes.recover.recover_pass` perform.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import sqlite3
from pathlib import Path

import numpy as np

from edge.errors import PassError
from edge.passes.groundtruth import positions_from_wheel
from edge.passes.schema import DB_NAME, LOCK_NAME


def pass_dir(path) -> Path:
    """The pass directory for ``path`` (the directory itself or its ``pass.sqlite``)."""
    p = Path(path)
    if p.name == DB_NAME and p.is_file():
        p = p.parent
    if not p.exists():
        raise PassError(f"no pass at {p}: the directory does not exist; check the path")
    if not p.is_dir():
        raise PassError(f"{p} is not a pass: expected a directory '<name>.pass'")
    if not (p / DB_NAME).is_file():
        raise PassError(f"{p} is not a pass: {DB_NAME} is missing from it")
    return p


def check_wal(db: Path) -> None:
    """Refuse to let SQLite open ``db`` when its WAL is damaged (raise PassError).

    SQLite replays a WAL only up to the first frame whose checksum fails, and
    a database file of 0 bytes makes it delete the WAL outright, even for a
    read-only connection: a reader would see part of the committed frames, or
    destroy them.  Only ``edge pass recover`` (which works on copies) may
    then touch the files.  A damaged or incomplete frame after the last
    commit (a batch being written) is not damage.
    """
    from edge.passes.salvage import db_page_size
    from edge.passes.wal import parse_wal, read_shm_header

    wal = db.with_name(db.name + "-wal")
    shm = db.with_name(db.name + "-shm")
    try:
        shm_bytes = shm.read_bytes()[:96] if shm.exists() else b""  # first: it only grows behind
        wal_bytes = wal.read_bytes()
    except FileNotFoundError:
        return
    if not wal_bytes:
        return
    with open(db, "rb") as fh:
        head = fh.read(100)
    fix = (f"run `edge pass recover {db.parent}` (it salvages the committed frames and keeps "
           "the original files as .orig)")
    page_size = db_page_size(head)
    if page_size is None:
        raise PassError(f"{db}: {len(head)} bytes, not an SQLite header, but its WAL holds "
                        f"{len(wal_bytes)} bytes of committed data; opening it would discard "
                        f"them: {fix}")
    info = parse_wal(wal_bytes, page_size)
    problem = None
    if not info.header_ok and info.frames:
        problem = f"its header is damaged ({info.header_problem})"
    elif info.damaged:
        problem = (f"{len(info.damaged)} frame(s) before its last commit fail their checksum "
                   f"(first: frame {info.damaged[0]})")
    else:
        hdr = read_shm_header(shm_bytes) if shm_bytes else None
        if hdr is not None and hdr.salts == info.salts and hdr.max_frame > len(info.frames):
            problem = (f"its index names {hdr.max_frame} committed frames but it holds "
                       f"{len(info.frames)}: it was truncated")
    if problem:
        raise PassError(f"{wal}: {problem}; SQLite would see only part of the committed "
                        f"frames: {fix}")


def connect(db: Path, *, readonly: bool) -> sqlite3.Connection:
    """Open ``db``; read-only if asked (falling back to read-write to replay a WAL).

    A read-only open first checks the WAL (:func:`check_wal`).
    """
    if readonly:
        check_wal(db)
    try:
        if readonly:
            try:
                conn = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True,
                                       isolation_level=None)
                conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
                return conn
            except sqlite3.OperationalError:
                pass  # an unfinished WAL without its -shm: needs write access to replay
        conn = sqlite3.connect(db, isolation_level=None)
        conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
        return conn
    except sqlite3.DatabaseError as exc:
        raise PassError(
            f"{db}: not a readable pass database ({exc}); the file is corrupt or not a pass"
        ) from None


def read_meta(conn: sqlite3.Connection, db: Path) -> dict:
    """The ``meta`` table as a dict of decoded JSON values."""
    try:
        rows = conn.execute("SELECT key, value FROM meta").fetchall()
    except sqlite3.DatabaseError as exc:
        raise PassError(f"{db}: cannot read table meta ({exc}); the pass is corrupt") from None
    try:
        return {k: json.loads(v) for k, v in rows}
    except (TypeError, ValueError) as exc:
        raise PassError(f"{db}: table meta holds a value that is not JSON ({exc})") from None


def write_meta(conn: sqlite3.Connection, fields: dict) -> None:
    """Upsert ``fields`` (already validated) into ``meta`` (caller commits)."""
    conn.executemany(
        "INSERT INTO meta (key, value) VALUES (?, ?) "
        "ON CONFLICT(key) DO UPDATE SET value = excluded.value",
        [(k, json.dumps(v)) for k, v in fields.items()],
    )


class WriterLock:
    """An exclusive ``flock`` on ``writer.lock``: one writer (or recovery) at a time.

    The kernel drops the lock when the process dies, even by SIGKILL.
    """

    def __init__(self, directory: Path) -> None:
        self.path = directory / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise PassError(
                f"{self.path.parent} is being written by another running process; "
                "stop that recorder first"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def write_all(fd: int, data: bytes | bytearray) -> None:
    """``os.write`` until every byte of ``data`` is written."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def fsync_dir(directory: Path) -> None:
    """fsync a directory so the files created in it survive a power cut."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def finalise(conn: sqlite3.Connection, positions: np.ndarray | None, extra_meta: dict) -> dict:
    """Compute ground truth, mark the pass complete, and make ``pass.sqlite`` one file.

    ``conn`` is in autocommit mode (``isolation_level=None``).

    ``positions`` (given by an importer) wins over the wheel log.  Otherwise
    positions come from :func:`positions_from_wheel` when the pass has wheel
    samples and ``metres_per_tick``; else the pass has no ground truth
    (``gt_source`` = ``"none"``) and ``edge pass validate`` reports it.

    Returns the meta fields written.
    """
    meta = {k: json.loads(v) for k, v in conn.execute("SELECT key, value FROM meta")}
    frame_t = np.array([r[0] for r in conn.execute("SELECT t_mono FROM frames ORDER BY idx")],
                       dtype=np.float64)
    n = frame_t.size
    gt_source = "none"
    if positions is not None:
        gt_source = "given"
    else:
        wheel = conn.execute("SELECT t_mono, ticks FROM wheel ORDER BY id").fetchall()
        mpt = meta.get("metres_per_tick")
        if wheel and mpt and n:
            w = np.array(wheel, dtype=np.float64)
            positions = positions_from_wheel(frame_t, w[:, 0], w[:, 1], mpt)
            gt_source = "wheel"
    fields = {"frames": n, "gt_source": gt_source, "complete": True, **extra_meta}
    conn.execute("BEGIN")
    try:
        if positions is not None:
            conn.execute("DELETE FROM ground_truth")
            conn.executemany(
                "INSERT INTO ground_truth (idx, position) VALUES (?, ?)",
                enumerate(np.asarray(positions, dtype=np.float64).tolist()),
            )
        write_meta(conn, fields)
        conn.execute("COMMIT")
    except BaseException:
        # SQLite may have rolled back already (a full disk): its error is the one to report
        with contextlib.suppress(sqlite3.Error):
            conn.execute("ROLLBACK")
        raise
    try:  # one self-contained file; needs a moment without readers, else stays WAL (still valid)
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        conn.execute("PRAGMA journal_mode=DELETE")
    except sqlite3.OperationalError:
        pass
    return fields
