"""Reading a pass: :func:`open_pass` returns a :class:`PassReader`.

A reader sees the frames committed when it was opened (a pass still being
recorded, or interrupted, can be read; ``complete`` says which).  Every
frame's JPEG and thumbnail bytes are checked against their CRC-32.
"""

from __future__ import annotations

import os
import sqlite3
import zlib
from pathlib import Path

import numpy as np

from edge.errors import ConfigError, PassError
from edge.frames import THUMB_SHAPE
from edge.passes import codec
from edge.passes.schema import DB_NAME, FORMAT_VERSION, FRAMES_NAME, SUFFIX, THUMBS_NAME
from edge.passes.store import connect, pass_dir, read_meta


class PassReader:
    """One recorded pass, read-only.  Use :func:`open_pass`.

    Attributes
    ----------
    path : the pass directory.
    meta : dict of the pass's metadata (see ``docs/PASS_FORMAT.md``).
    """

    def __init__(self, path) -> None:
        self.path = pass_dir(path)
        self._db = self.path / DB_NAME
        self._conn = connect(self._db, readonly=True)
        try:
            self.meta = read_meta(self._conn, self._db)
            version = self.meta.get("format_version")
            if version != FORMAT_VERSION:
                raise PassError(
                    f"{self._db}: pass format version {version!r}, this edge reads "
                    f"version {FORMAT_VERSION}; use a matching edge release"
                )
            try:
                rows = self._conn.execute(
                    "SELECT idx, t_mono, t_wall, offset, length, crc32, thumb_offset, "
                    "thumb_length, thumb_crc32 FROM frames ORDER BY idx"
                ).fetchall()
            except sqlite3.DatabaseError as exc:
                raise PassError(f"{self._db}: cannot read table frames ({exc})") from None
            a = np.array(rows, dtype=np.float64).reshape(-1, 9)
            if a.shape[0] and not np.array_equal(a[:, 0], np.arange(a.shape[0])):
                raise PassError(f"{self._db}: frame indices are not 0..N-1; the pass is corrupt")
            self._t = a[:, 1].copy()
            self._tw = a[:, 2].copy()
            self._idx = np.array([r[3:] for r in rows], dtype=np.int64).reshape(-1, 6)
            self._frames = self._open_data(FRAMES_NAME, self._idx[:, 0], self._idx[:, 1])
            self._thumbs = self._open_data(THUMBS_NAME, self._idx[:, 3], self._idx[:, 4])
        except BaseException:
            self.close()
            raise
        self.thumb_codec = self.meta.get("thumb_codec", "raw")

    def _open_data(self, name: str, offsets: np.ndarray, lengths: np.ndarray) -> int:
        path = self.path / name
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            raise PassError(f"{path} is missing; the pass is damaged") from None
        need = int((offsets + lengths).max()) if offsets.size else 0
        size = os.fstat(fd).st_size
        if size < need:
            os.close(fd)
            raise PassError(
                f"{path} is truncated: {size} bytes, but its committed frames need {need}; "
                "the pass is damaged; `edge pass recover` rebuilds it from its intact frames "
                "(keeping the original files as .orig)"
            )
        return fd

    # -- sizes, times, metadata ----------------------------------------------
    def __len__(self) -> int:
        return int(self._t.size)

    def __repr__(self) -> str:
        return f"PassReader({str(self.path)!r}, frames={len(self)}, complete={self.complete})"

    @property
    def complete(self) -> bool:
        """True once the pass was finalised (by its writer or by ``edge pass recover``)."""
        return bool(self.meta.get("complete"))

    def times(self) -> np.ndarray:
        """``(N,) float64`` frame times, CLOCK_MONOTONIC seconds."""
        return self._t.copy()

    def wall_times(self) -> np.ndarray:
        """``(N,) float64`` frame times, epoch seconds (UTC)."""
        return self._tw.copy()

    def frame_crcs(self) -> np.ndarray:
        """``(N, 2) int64``: each frame's JPEG CRC-32 and thumbnail CRC-32 (from the index rows)."""
        return self._idx[:, [2, 5]].copy()

    # -- pixels ---------------------------------------------------------------
    def jpeg(self, i: int) -> bytes:
        """Frame ``i``'s JPEG bytes exactly as recorded."""
        i = self._check_index(i)
        off, length, crc = (int(v) for v in self._idx[i, :3])
        data = os.pread(self._frames, length, off)
        if len(data) != length or zlib.crc32(data) != crc:
            raise PassError(
                f"{self.path / FRAMES_NAME}: frame {i} is corrupt (CRC mismatch); "
                "the pass is damaged (`edge pass recover` rebuilds it from its intact frames)"
            )
        return data

    def image(self, i: int) -> np.ndarray:
        """Frame ``i`` at full resolution, ``(height, width, 3) uint8`` RGB."""
        rgb = codec.decode_jpeg(self.jpeg(i))
        if rgb is None:
            raise PassError(f"{self.path / FRAMES_NAME}: frame {i} does not decode as JPEG")
        return rgb

    def thumbnails(self, indices=None) -> np.ndarray:
        """``(n, 117, 208, 3) uint8`` RGB thumbnails of frames ``indices`` (default: all).

        Read from ``thumbs.bin``; no full-resolution frame is decoded.
        """
        if indices is None:
            idx = np.arange(len(self))
        else:
            idx = np.atleast_1d(np.asarray(indices))
            if idx.size == 0:
                idx = idx.astype(np.int64)
            if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
                raise ConfigError(f"thumbnail indices of shape {idx.shape} dtype {idx.dtype}: "
                                  "expected a 1-d sequence of integers")
            if idx.size:
                self._check_index(int(idx.min()))
                self._check_index(int(idx.max()))
                idx = idx % len(self)
        out = np.empty((idx.size, *THUMB_SHAPE), np.uint8)
        start = 0
        while start < idx.size:  # read runs of consecutive frames (up to 256) in one call
            stop = start + 1
            while (stop < idx.size and idx[stop] == idx[stop - 1] + 1 and stop - start < 256
                   and self._idx[idx[stop], 3] >= self._idx[idx[stop - 1], 3]):
                stop += 1
            first, last = int(idx[start]), int(idx[stop - 1])
            off0 = int(self._idx[first, 3])
            end = int(self._idx[last, 3] + self._idx[last, 4])
            block = os.pread(self._thumbs, end - off0, off0)
            for k, i in enumerate(range(first, last + 1)):
                off, length, crc = (int(v) for v in self._idx[i, 3:])
                data = block[off - off0: off - off0 + length]
                thumb = None
                if len(data) == length and zlib.crc32(data) == crc:
                    thumb = codec.decode_thumbnail(data, self.thumb_codec)
                if thumb is None:
                    raise PassError(f"{self.path / THUMBS_NAME}: thumbnail of frame {i} is corrupt "
                                    "(CRC mismatch or bad size); the pass is damaged")
                out[start + k] = thumb
            start = stop
        return out

    # -- ground truth and sensor logs ----------------------------------------
    def positions(self) -> np.ndarray:
        """``(N,) float64`` ground-truth positions along the route, in ``meta["position_unit"]``."""
        rows = self._query("SELECT idx, position FROM ground_truth ORDER BY idx", "ground_truth")
        if not rows:
            why = ("it is incomplete: run `edge pass recover` on it" if not self.complete
                   else "it has no wheel log with metres_per_tick and no given positions")
            raise PassError(f"{self.path} has no ground truth: {why}")
        a = np.array(rows, dtype=np.float64)
        if a.shape[0] != len(self) or not np.array_equal(a[:, 0], np.arange(len(self))):
            raise PassError(f"{self._db}: ground truth has {a.shape[0]} rows for {len(self)} "
                            "frames; the pass is corrupt")
        return a[:, 1].copy()

    def wheel(self) -> tuple[np.ndarray, np.ndarray]:
        """The wheel log: ``t_mono (M,) float64`` seconds, ``ticks (M,) int64`` cumulative."""
        rows = self._query("SELECT t_mono, ticks FROM wheel ORDER BY id", "wheel")
        t = np.array([r[0] for r in rows], dtype=np.float64)
        return t, np.array([r[1] for r in rows], dtype=np.int64)

    def imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """IMU samples: ``t_mono (K,)``, ``accel (K, 3)`` m/s^2, ``gyro (K, 3)`` rad/s."""
        rows = self._query("SELECT t_mono, ax, ay, az, gx, gy, gz FROM imu ORDER BY id", "imu")
        a = np.array(rows, dtype=np.float64).reshape(-1, 7)
        return a[:, 0].copy(), a[:, 1:4].copy(), a[:, 4:7].copy()

    def events(self) -> list[tuple[float | None, str, str]]:
        """Logged events as ``(t_mono, kind, detail)``, in order."""
        return [tuple(r) for r in self._query(
            "SELECT t_mono, kind, detail FROM events ORDER BY id", "events")]

    def _query(self, sql: str, table: str) -> list:
        """All rows of ``sql``; a table SQLite cannot read is a :class:`PassError` naming it."""
        try:
            return self._conn.execute(sql).fetchall()
        except sqlite3.DatabaseError as exc:
            raise PassError(f"{self._db}: cannot read table {table} ({exc}); the pass is "
                            "corrupt") from None

    # -- lifetime -------------------------------------------------------------
    def close(self) -> None:
        """Release the files; safe to call twice."""
        for name in ("_frames", "_thumbs"):
            fd = getattr(self, name, None)
            if fd is not None:
                os.close(fd)
                setattr(self, name, None)
        if getattr(self, "_conn", None) is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> PassReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def _check_index(self, i) -> int:
        n = len(self)
        if isinstance(i, bool) or not isinstance(i, int | np.integer) or not -n <= i < n:
            raise ConfigError(f"frame index {i!r} is out of range for {self.path} ({n} frames)")
        return int(i) % n


def open_pass(path) -> PassReader:
    """Open the pass directory ``path`` for reading (raises :class:`~edge.errors.PassError`)."""
    return PassReader(path)


def find_passes(root) -> list[Path]:
    """Sorted pass directories (``*.pass`` holding ``pass.sqlite``) at or under ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise PassError(f"cannot search {root} for passes: it is not a directory")
    if root.suffix == SUFFIX and (root / DB_NAME).is_file():
        return [root]
    return sorted(p for p in root.rglob(f"*{SUFFIX}") if p.is_dir() and (p / DB_NAME).is_file())
