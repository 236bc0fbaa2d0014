"""The on-disk layout of a pass: file names, SQLite schema and metadata rules.

A pass is a directory ``<name>.pass/`` (see ``docs/PASS_FORMAT.md``)::

    pass.sqlite     metadata, frame index, wheel log, IMU, events, ground truth
    frames.mjpeg    the frames' JPEG bytes as delivered, concatenated (append-only)
    thumbs.bin      one 208 x 117 RGB thumbnail per frame (append-only)
    writer.lock     held (flock) by the one process writing the pass

Frame ``i``'s JPEG is ``frames.mjpeg[offset : offset + length]`` with
``offset``/``length`` from table ``frames``; likewise its thumbnail in
``thumbs.bin``.  Bytes past the last committed frame are an uncommitted tail
that :func:`edge.passes.recover.recover_pass` cuts off.
"""

from __future__ import annotations

import json
import math
import re

from edge.errors import ConfigError

#: Version of the layout; readers refuse passes with a different major version.
FORMAT_VERSION = 1

DB_NAME = "pass.sqlite"
FRAMES_NAME = "frames.mjpeg"
THUMBS_NAME = "thumbs.bin"
LOCK_NAME = "writer.lock"
SUFFIX = ".pass"

#: Thumbnail codecs: ``raw`` = 117*208*3 bytes of RGB rows; ``png`` = a PNG file (RGB).
THUMB_CODECS = ("raw", "png")

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL            -- JSON
);
CREATE TABLE IF NOT EXISTS frames (
    idx          INTEGER PRIMARY KEY,   -- 0-based frame index
    t_mono       REAL NOT NULL,         -- CLOCK_MONOTONIC seconds
    t_wall       REAL NOT NULL,         -- epoch seconds (UTC)
    offset       INTEGER NOT NULL,      -- byte offset in frames.mjpeg
    length       INTEGER NOT NULL,      -- JPEG length, bytes
    crc32        INTEGER NOT NULL,      -- zlib.crc32 of the JPEG bytes
    thumb_offset INTEGER NOT NULL,      -- byte offset in thumbs.bin
    thumb_length INTEGER NOT NULL,
    thumb_crc32  INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS wheel (
    id     INTEGER PRIMARY KEY,
    t_mono REAL NOT NULL,               -- edge time, CLOCK_MONOTONIC seconds
    ticks  INTEGER NOT NULL             -- cumulative signed tick count after the edge
);
CREATE TABLE IF NOT EXISTS imu (
    id     INTEGER PRIMARY KEY,
    t_mono REAL NOT NULL,
    ax REAL NOT NULL, ay REAL NOT NULL, az REAL NOT NULL,   -- m/s^2
    gx REAL NOT NULL, gy REAL NOT NULL, gz REAL NOT NULL    -- rad/s
);
CREATE TABLE IF NOT EXISTS events (
    id     INTEGER PRIMARY KEY,
    t_mono REAL,                        -- NULL when not tied to the recording's clock
    kind   TEXT NOT NULL,
    detail TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS ground_truth (
    idx      INTEGER PRIMARY KEY,       -- frame index
    position REAL NOT NULL              -- along the route, in meta.position_unit (metres)
);
"""

#: Keys the writer owns; users may not set them.
RESERVED_META = frozenset(
    {"format_version", "complete", "recovered", "repaired", "lost_frames", "meta_lost",
     "frames", "thumb_shape", "gt_source", "thumb_codec", "jpeg_quality", "created_wall",
     "commit_frames"}
)

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_POSITIVE_INT = ("width", "height")
_POSITIVE_FLOAT = ("fps", "metres_per_tick")
_STRINGS = ("site", "route", "pass_id", "device_profile", "software_version", "timestamps")


def check_meta(fields: dict, *, allow_reserved: bool = False) -> dict:
    """Validate metadata fields; return them as a plain dict of JSON values.

    Unknown keys are allowed (importers and the synthetic world add their own),
    but must be identifiers with JSON-serialisable values.  Known keys are
    type-checked: ``width``/``height`` positive ints, ``fps``/``metres_per_tick``
    positive finite numbers, ``position_unit`` ``"m"`` or ``"frame"``,
    ``thumb_codec`` one of :data:`THUMB_CODECS`.

    Raises :class:`~edge.errors.ConfigError` naming the key and value.
    """
    out = {}
    for key, value in fields.items():
        if not isinstance(key, str) or not _NAME.match(key):
            raise ConfigError(f"pass metadata key {key!r} is not an identifier; use letters, digits and _")
        if key in RESERVED_META and not allow_reserved:
            raise ConfigError(f"pass metadata key {key!r} is set by the pass writer itself; do not pass it")
        if value is not None:
            if key in _POSITIVE_INT and (isinstance(value, bool) or not isinstance(value, int) or value <= 0):
                raise ConfigError(f"pass metadata {key}={value!r}: expected a positive integer")
            if key in _POSITIVE_FLOAT:
                if isinstance(value, bool) or not isinstance(value, int | float) or not (
                    math.isfinite(value) and value > 0
                ):
                    raise ConfigError(f"pass metadata {key}={value!r}: expected a positive number")
            if key in _STRINGS and not isinstance(value, str):
                raise ConfigError(f"pass metadata {key}={value!r}: expected a string")
            if key == "position_unit" and value not in ("m", "frame"):
                raise ConfigError(f"pass metadata position_unit={value!r}: expected 'm' or 'frame'")
            if key == "thumb_codec" and value not in THUMB_CODECS:
                raise ConfigError(
                    f"pass metadata thumb_codec={value!r}: expected one of {', '.join(THUMB_CODECS)}"
                )
        try:
            text = json.dumps(value, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"pass metadata {key}={value!r} cannot be stored as JSON ({exc}); "
                "use strings, numbers, lists or dicts"
            ) from None
        out[key] = json.loads(text)
    return out
