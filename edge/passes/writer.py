"""Writing a pass: :class:`PassWriter`.

Durability (see ``docs/PASS_FORMAT.md``): data are buffered in memory and
*committed* in batches, every ``commit_frames`` frames or ``commit_interval``
seconds, whichever comes first (defaults: 15 frames, 0.5 s, so at 30 fps a
commit every half second).  A commit

1. appends the batch's JPEG bytes to ``frames.mjpeg`` and its thumbnails to
   ``thumbs.bin`` and ``fdatasync``\\ s both;
2. then inserts the batch's index rows (frames, wheel, IMU, events, meta) in
   one SQLite transaction (WAL, ``synchronous=FULL``: fsynced on commit).

A frame is committed once step 2 returns.  Killing the process or cutting
the power loses at most the uncommitted batch; bytes of a half-written
batch past the last committed frame are cut off by ``edge pass recover``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sqlite3
import time
import zlib
from pathlib import Path

import numpy as np

from edge import __version__
from edge.errors import ConfigError, InputDataError, PassError
from edge.passes import codec
from edge.passes.schema import (
    DB_NAME,
    FORMAT_VERSION,
    FRAMES_NAME,
    SCHEMA,
    SUFFIX,
    THUMB_CODECS,
    THUMBS_NAME,
    check_meta,
)
from edge.passes.store import WriterLock, finalise, fsync_dir, write_all, write_meta


class PassWriter:
    """Record one pass into a new directory ``path`` (which must end in ``.pass``).

    Parameters
    ----------
    path : the pass directory to create; it must not hold a pass already.
    meta : metadata (``site``, ``route``, ``pass_id``, ``device_profile``,
        ``width``, ``height``, ``fps``, ``intrinsics``, ``metres_per_tick``,
        ``ntp_start``, ``position_unit``, ...); ``pass_id`` defaults to the
        directory's stem, ``position_unit`` to ``"m"``.
    jpeg_quality : JPEG quality (1..100) for frames given as RGB arrays.
    thumb_codec : ``"png"`` (default; lossless, 2.5-9x smaller than raw) or
        ``"raw"`` (73,008 bytes a thumbnail; no encoding cost).
    commit_frames, commit_interval : commit after this many frames or seconds.
    durable : fsync on every commit (power-cut safe).  ``False`` keeps the
        same crash-consistency against a killed process but not a power cut;
        for generated data that can be regenerated.
    created_wall : epoch seconds of the pass's creation (default: now); a
        generator gives its simulated clock's, so a world rendered again is
        the same passes, fingerprint for fingerprint.

    Use as a context manager: leaving the block normally finalises the pass
    (ground truth computed, marked complete); leaving it by an exception
    commits what was added and leaves the pass incomplete, for
    ``edge pass recover``.  Not thread-safe: one recording loop writes.
    """

    def __init__(
        self,
        path,
        meta: dict | None = None,
        *,
        jpeg_quality: int = 90,
        thumb_codec: str = "png",
        commit_frames: int = 15,
        commit_interval: float = 0.5,
        durable: bool = True,
        created_wall: float | None = None,
    ) -> None:
        self.path = Path(path)
        if created_wall is not None and not (isinstance(created_wall, int | float)
                                             and math.isfinite(created_wall)):
            raise ConfigError(f"created_wall={created_wall!r}: expected epoch seconds")
        if self.path.suffix != SUFFIX:
            raise ConfigError(f"pass path {self.path}: must be a directory named '<name>{SUFFIX}'")
        if not (isinstance(jpeg_quality, int) and 1 <= jpeg_quality <= 100):
            raise ConfigError(f"jpeg_quality={jpeg_quality!r}: expected an integer 1..100")
        if thumb_codec not in THUMB_CODECS:
            raise ConfigError(f"thumb_codec={thumb_codec!r}: expected one of {', '.join(THUMB_CODECS)}")
        if not (isinstance(commit_frames, int) and commit_frames >= 1):
            raise ConfigError(f"commit_frames={commit_frames!r}: expected an integer >= 1")
        if not (commit_interval > 0):
            raise ConfigError(f"commit_interval={commit_interval!r}: expected seconds > 0")
        fields = check_meta(dict(meta or {}))
        fields.setdefault("pass_id", self.path.stem)
        fields.setdefault("position_unit", "m")
        fields.setdefault("software_version", f"edge {__version__}")
        if (self.path / DB_NAME).exists():
            raise PassError(f"{self.path} already holds a pass; choose another name or delete it")
        self.path.mkdir(parents=True, exist_ok=True)
        self.jpeg_quality = jpeg_quality
        self.thumb_codec = thumb_codec
        self.commit_frames = commit_frames
        self.commit_interval = float(commit_interval)
        self.durable = durable
        self._lock = WriterLock(self.path)
        self._lock.acquire()
        self._conn = sqlite3.connect(self.path / DB_NAME, isolation_level=None)
        self._conn.execute("PRAGMA journal_mode=WAL")
        self._conn.execute(f"PRAGMA synchronous={'FULL' if durable else 'OFF'}")
        self._conn.executescript(SCHEMA)
        self.meta: dict = {
            **fields,
            "format_version": FORMAT_VERSION,
            "complete": False,
            "thumb_codec": thumb_codec,
            "thumb_shape": [117, 208, 3],
            "jpeg_quality": jpeg_quality,
            "commit_frames": commit_frames,
            "created_wall": time.time() if created_wall is None else float(created_wall),
        }
        self._conn.execute("BEGIN")
        write_meta(self._conn, self.meta)
        self._conn.execute("COMMIT")
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND
        self._frames_fd = os.open(self.path / FRAMES_NAME, flags, 0o644)
        self._thumbs_fd = os.open(self.path / THUMBS_NAME, flags, 0o644)
        if durable:
            fsync_dir(self.path)
            fsync_dir(self.path.parent)
        self._n = 0
        self._committed = 0
        self._frames_end = 0
        self._thumbs_end = 0
        # data-file lengths of what is committed; a failed commit's partial bytes past
        # them are cut off before the batch is written again
        self._frames_base = 0
        self._thumbs_base = 0
        self._tail_dirty = False
        self._last_t: float | None = None
        self._last_wheel_t: float | None = None
        self._size: tuple[int, int] | None = None
        self._positions: np.ndarray | None = None
        self._reset_batch()
        self._last_commit = time.monotonic()
        self._closed = False

    # -- adding data ---------------------------------------------------------
    def add_frame(self, frame_or_image, t_mono: float, t_wall: float) -> int:
        """Append one frame; return its index (0-based).

        ``frame_or_image`` is JPEG bytes (stored as delivered) or an RGB
        ``(H, W, 3) uint8`` array (encoded at ``jpeg_quality``).  ``t_mono``
        must increase from frame to frame.  All frames of a pass have one size.
        """
        self._check_open()
        i = self._n
        t_mono, t_wall = _finite(t_mono, f"frame {i} t_mono"), _finite(t_wall, f"frame {i} t_wall")
        if self._last_t is not None and not t_mono > self._last_t:
            raise InputDataError(
                f"frame {i}: t_mono {t_mono!r} is not after the previous frame's {self._last_t!r}; "
                "frame timestamps must increase"
            )
        if isinstance(frame_or_image, bytes | bytearray | memoryview):
            jpeg = bytes(frame_or_image)
            size = codec.jpeg_size(jpeg)
            if size is None:
                raise InputDataError(f"frame {i}: the bytes given are not a JPEG (no SOF marker)")
            thumb = codec.thumbnail_from_jpeg(jpeg, size)
            if thumb is None:
                raise InputDataError(f"frame {i}: the JPEG ({len(jpeg)} bytes) does not decode")
        elif isinstance(frame_or_image, np.ndarray):
            rgb = frame_or_image
            if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3 or 0 in rgb.shape:
                raise InputDataError(
                    f"frame {i}: image of shape {rgb.shape} dtype {rgb.dtype}; "
                    "expected (H, W, 3) uint8 RGB"
                )
            from edge.frames import to_thumbnail

            rgb = np.ascontiguousarray(rgb)
            jpeg = codec.encode_jpeg(rgb, self.jpeg_quality)
            size = (rgb.shape[1], rgb.shape[0])
            thumb = to_thumbnail(rgb)
        else:
            raise InputDataError(
                f"frame {i}: got {type(frame_or_image).__name__}; expected JPEG bytes or an RGB array"
            )
        self._check_size(i, size)
        tb = codec.encode_thumbnail(thumb, self.thumb_codec)
        self._rows.append((i, t_mono, t_wall, self._frames_end, len(jpeg), zlib.crc32(jpeg),
                           self._thumbs_end, len(tb), zlib.crc32(tb)))
        self._fbuf += jpeg
        self._tbuf += tb
        self._frames_end += len(jpeg)
        self._thumbs_end += len(tb)
        self._last_t = t_mono
        self._n += 1
        self._maybe_commit()
        return i

    def add_wheel(self, t_mono: float, ticks: int) -> None:
        """Log the wheel's cumulative signed tick count ``ticks`` after an edge at ``t_mono``."""
        self._check_open()
        t_mono = _finite(t_mono, "wheel t_mono")
        try:
            whole = not isinstance(ticks, bool | str) and int(ticks) == ticks
        except (TypeError, ValueError, OverflowError):
            whole = False
        if not whole:
            raise InputDataError(f"wheel ticks={ticks!r} at t_mono {t_mono}: expected an integer")
        if self._last_wheel_t is not None and t_mono < self._last_wheel_t:
            raise InputDataError(
                f"wheel sample at t_mono {t_mono!r} is before the previous one at "
                f"{self._last_wheel_t!r}; wheel times must not decrease"
            )
        self._last_wheel_t = t_mono
        self._wheel.append((t_mono, int(ticks)))
        self._maybe_commit()

    def add_imu(self, t_mono: float, accel_xyz, gyro_xyz) -> None:
        """Log one IMU sample: acceleration (m/s^2) and angular rate (rad/s), 3 values each."""
        self._check_open()
        t_mono = _finite(t_mono, "imu t_mono")
        a, g = np.asarray(accel_xyz, dtype=np.float64), np.asarray(gyro_xyz, dtype=np.float64)
        if a.shape != (3,) or g.shape != (3,) or not (np.isfinite(a).all() and np.isfinite(g).all()):
            raise InputDataError(
                f"imu sample at t_mono {t_mono}: expected 3 finite accel and 3 finite gyro values"
            )
        self._imu.append((t_mono, *a.tolist(), *g.tolist()))
        self._maybe_commit()

    def add_event(self, t_mono: float | None, kind: str, detail="") -> None:
        """Log an event (``"clock_step"``, ``"camera_stall"``, ...); ``detail`` str or JSON value."""
        self._check_open()
        if not isinstance(kind, str) or not kind:
            raise InputDataError(f"event kind={kind!r}: expected a non-empty string")
        t = None if t_mono is None else _finite(t_mono, f"event {kind} t_mono")
        text = detail if isinstance(detail, str) else json.dumps(detail)
        self._events.append((t, kind, text))
        self._maybe_commit()

    def update_meta(self, **fields) -> None:
        """Set or change metadata fields (committed with the next batch)."""
        self._check_open()
        fields = check_meta(fields)
        self.meta.update(fields)
        self._meta.update(fields)

    def set_positions(self, positions) -> None:
        """Give every frame's ground-truth position directly (importers), in ``position_unit``.

        ``positions`` is ``(N,)`` for the N frames the pass has when it is
        finalised; it replaces positions derived from the wheel log.
        """
        self._check_open()
        p = np.asarray(positions, dtype=np.float64)
        if p.ndim != 1 or not np.isfinite(p).all():
            raise InputDataError(f"positions of shape {p.shape}: expected (N,) finite numbers")
        self._positions = p.copy()

    # -- committing and closing ----------------------------------------------
    def __len__(self) -> int:
        return self._n

    @property
    def committed(self) -> int:
        """Frames committed so far (safe against a kill or power cut)."""
        return self._committed

    def commit(self) -> None:
        """Commit everything added so far (see the module docstring)."""
        self._check_open()
        if not (self._rows or self._wheel or self._imu or self._events or self._meta):
            return
        if self._tail_dirty:  # an earlier attempt failed half-way (a full disk): start clean
            os.ftruncate(self._frames_fd, self._frames_base)
            os.ftruncate(self._thumbs_fd, self._thumbs_base)
        self._tail_dirty = True
        for name, fd, data in ((FRAMES_NAME, self._frames_fd, self._fbuf),
                               (THUMBS_NAME, self._thumbs_fd, self._tbuf)):
            try:
                write_all(fd, data)
                if self.durable and self._rows:
                    os.fdatasync(fd)
            except OSError as exc:  # name the file (a full disk, an I/O error)
                if exc.filename is not None:
                    raise
                raise OSError(exc.errno, exc.strerror, str(self.path / name)) from exc
        c = self._conn
        c.execute("BEGIN")
        try:
            c.executemany("INSERT INTO frames VALUES (?,?,?,?,?,?,?,?,?)", self._rows)
            c.executemany("INSERT INTO wheel (t_mono, ticks) VALUES (?,?)", self._wheel)
            c.executemany("INSERT INTO imu (t_mono, ax, ay, az, gx, gy, gz) VALUES (?,?,?,?,?,?,?)",
                          self._imu)
            c.executemany("INSERT INTO events (t_mono, kind, detail) VALUES (?,?,?)", self._events)
            write_meta(c, self._meta)
            c.execute("COMMIT")
        except BaseException:
            # SQLite may have rolled back already (a full disk): its error is the one to report
            with contextlib.suppress(sqlite3.Error):
                c.execute("ROLLBACK")
            raise
        self._committed = self._n
        self._frames_base, self._thumbs_base = self._frames_end, self._thumbs_end
        self._tail_dirty = False
        self._reset_batch()
        self._last_commit = time.monotonic()

    def close(self) -> None:
        """Commit and finalise: ground truth, ``complete`` = true.  Safe to call twice."""
        if self._closed:
            return
        self.commit()
        if self._positions is not None and self._positions.size != self._n:
            self._abandon()
            raise InputDataError(
                f"{self.path}: set_positions got {self._positions.size} positions but the pass "
                f"has {self._n} frames; give one position per frame"
            )
        self.meta.update(finalise(self._conn, self._positions, {}))
        self._abandon()
        if self.durable:
            fsync_dir(self.path)

    def abandon(self) -> None:
        """Commit what was added and stop without finalising (the pass stays incomplete)."""
        if self._closed:
            return
        try:
            self.commit()
        finally:
            self._abandon()

    def __enter__(self) -> PassWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()

    # -- internals ------------------------------------------------------------
    def _reset_batch(self) -> None:
        self._rows: list[tuple] = []
        self._wheel: list[tuple] = []
        self._imu: list[tuple] = []
        self._events: list[tuple] = []
        self._meta: dict = {}
        self._fbuf = bytearray()
        self._tbuf = bytearray()

    def _maybe_commit(self) -> None:
        if (len(self._rows) >= self.commit_frames
                or time.monotonic() - self._last_commit >= self.commit_interval):
            self.commit()

    def _check_open(self) -> None:
        if self._closed:
            raise PassError(f"{self.path}: the pass writer is closed; open a new pass to record")

    def _check_size(self, i: int, size: tuple[int, int]) -> None:
        if self._size is None:
            w, h = self.meta.get("width"), self.meta.get("height")
            if (w, h) != (None, None) and (w, h) != size:
                raise InputDataError(
                    f"frame {i} is {size[0]}x{size[1]} but the pass metadata says {w}x{h}; "
                    "fix the width/height given to the writer"
                )
            self._size = size
            if (w, h) == (None, None):
                self.update_meta(width=size[0], height=size[1])
        elif size != self._size:
            raise InputDataError(
                f"frame {i} is {size[0]}x{size[1]} but earlier frames are "
                f"{self._size[0]}x{self._size[1]}; all frames of a pass have one size"
            )

    def _abandon(self) -> None:
        self._closed = True
        for fd in (self._frames_fd, self._thumbs_fd):
            try:
                os.close(fd)
            except OSError:
                pass
        self._conn.close()
        self._lock.release()


def _finite(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputDataError(f"{what}={value!r}: expected a number of seconds") from None
    if not math.isfinite(v):
        raise InputDataError(f"{what}={value!r}: expected a finite number of seconds")
    return v
