"""Checking a pass: :func:`validate_pass` (``edge pass validate``)."""

from __future__ import annotations

import os
import zlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from edge.errors import InputDataError, PassError
from edge.passes import codec
from edge.passes.schema import DB_NAME, FRAMES_NAME, THUMBS_NAME

#: Relative tolerance when comparing stored ground truth with the wheel log's.
GT_RTOL = 1e-9
_BLOCK = 8 << 20  # bytes read at once from the data files


def validate_pass(path, progress_desc: str | None = None) -> list[str]:
    """Check the pass at ``path``; return the problems found (empty when it is sound).

    Checks: SQLite ``PRAGMA integrity_check``; the pass is complete; meta
    ``frames`` equals the number of frame rows; frame ``t_mono`` strictly
    increasing and ``t_wall`` finite; wheel times not decreasing; every
    frame's JPEG matches its CRC, has the pass's size and decodes; every
    thumbnail is present, matches its CRC and has shape ``(117, 208, 3)``;
    one finite ground-truth position per frame; and, when the ground truth
    came from the wheel (``gt_source = "wheel"``), that it equals the
    positions recomputed from the wheel log and ``metres_per_tick`` (relative
    tolerance :data:`GT_RTOL`; the first differing frame is named).

    Raises :class:`~edge.errors.PassError` when the pass cannot be opened at
    all (no database, not SQLite, unknown format version, a truncated or
    missing data file).
    """
    from edge.passes.reader import PassReader
    from edge.progress import progress

    problems: list[str] = []
    reader = PassReader(path)
    try:
        db = reader.path / DB_NAME
        check = [r[0] for r in reader._conn.execute("PRAGMA integrity_check").fetchall()]
        if check != ["ok"]:
            problems.append(f"{db}: integrity_check: " + "; ".join(check[:5])
                            + ("; ..." if len(check) > 5 else "")
                            + "; run `edge pass recover` to rebuild it from its intact rows")
        if not reader.complete:
            problems.append(f"{reader.path} is incomplete (interrupted recording); "
                            "run `edge pass recover` on it")
        n = len(reader)
        stated = reader.meta.get("frames")
        if reader.complete and stated != n:
            problems.append(f"{db}: meta frames = {stated!r} but table frames has {n} rows; "
                            "the pass is damaged (run `edge pass recover`)")
        t, tw = reader.times(), reader.wall_times()
        if t.size > 1 and np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0)) + 1
            problems.append(f"frame {i}: t_mono {float(t[i])!r} is not after frame {i - 1}'s "
                            f"{float(t[i - 1])!r}")
        if not np.isfinite(tw).all():
            problems.append("some frames have a non-finite t_wall")
        wt, wk = reader.wheel()
        if wt.size > 1 and np.any(np.diff(wt) < 0):
            problems.append(f"wheel sample {int(np.argmax(np.diff(wt) < 0)) + 1}: time goes backwards")
        bad_frames, bad_thumbs = _check_bytes(reader, progress_desc and progress, progress_desc)
        if bad_frames:
            problems.append(f"{len(bad_frames)} frame(s) corrupt or not decodable in "
                            f"{reader.path / FRAMES_NAME}, first: frame {bad_frames[0]}")
        if bad_thumbs:
            problems.append(f"{len(bad_thumbs)} thumbnail(s) missing or corrupt in "
                            f"{reader.path / THUMBS_NAME}, first: frame {bad_thumbs[0]}")
        try:
            pos = reader.positions()
        except PassError as exc:
            problems.append(str(exc))
        else:
            if not np.isfinite(pos).all():
                problems.append("ground truth holds non-finite positions")
            elif reader.meta.get("gt_source") == "wheel":
                problems.extend(_check_wheel_gt(reader, t, pos, wt, wk))
    finally:
        reader.close()
    return problems


def _check_wheel_gt(reader, t, pos, wt, wk) -> list[str]:
    from edge.passes.groundtruth import positions_from_wheel

    db = reader.path / DB_NAME
    mpt = reader.meta.get("metres_per_tick")
    try:
        expected = positions_from_wheel(t, wt, wk, mpt)
    except (InputDataError, TypeError) as exc:
        return [f"{db}: gt_source is 'wheel' but the ground truth cannot be recomputed from "
                f"the wheel log ({exc})"]
    bad = ~np.isclose(pos, expected, rtol=GT_RTOL, atol=0.0) & (pos != expected)
    if not bad.any():
        return []
    i = int(np.argmax(bad))
    return [f"{db}: ground truth of frame {i} is {float(pos[i])!r} but the wheel log gives "
            f"{float(expected[i])!r} ({int(bad.sum())} frame(s) differ); the stored ground "
            "truth is damaged (run `edge pass recover` to recompute it)"]


def _check_bytes(reader, progress, desc) -> tuple[list[int], list[int]]:
    """Indices of frames whose JPEG, resp. thumbnail, is missing, corrupt or does not decode."""
    n = len(reader)
    size = (reader.meta.get("width"), reader.meta.get("height"))
    idx = reader._idx
    thumb_codec = reader.thumb_codec

    def check(item):
        i, jpeg, data = item
        _off, length, crc, _toff, tlen, tcrc = (int(v) for v in idx[i])
        frame_ok = len(jpeg) == length and zlib.crc32(jpeg) == crc and _decodes(jpeg, size)
        thumb_ok = (len(data) == tlen and zlib.crc32(data) == tcrc
                    and codec.decode_thumbnail(data, thumb_codec) is not None)
        return i, frame_ok, thumb_ok

    bad_frames, bad_thumbs = [], []
    # decoding dominates and OpenCV releases the GIL: check frames on a few threads
    with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1))) as pool:
        results = (r for block in _frames_in_blocks(reader) for r in pool.map(check, block))
        if progress:
            results = progress(results, total=n, desc=desc, unit="frame")
        for i, frame_ok, thumb_ok in results:
            if not frame_ok:
                bad_frames.append(i)
            if not thumb_ok:
                bad_thumbs.append(i)
    return bad_frames, bad_thumbs


def _frames_in_blocks(reader):
    """Lists of ``(i, jpeg bytes, thumbnail bytes)``, one list per block of frames read at once."""
    idx = reader._idx
    for block in _runs(idx[:, 0], idx[:, 1]):
        first, last = block[0], block[-1]
        off0 = int(idx[first, 0])
        fdata = os.pread(reader._frames, int(idx[last, 0] + idx[last, 1]) - off0, off0)
        t0 = int(idx[first:last + 1, 3].min())
        t1 = int((idx[first:last + 1, 3] + idx[first:last + 1, 4]).max())
        tdata = os.pread(reader._thumbs, t1 - t0, t0)
        items = []
        for i in block:
            off, length, _crc, toff, tlen, _tcrc = (int(v) for v in idx[i])
            items.append((i, fdata[off - off0:off - off0 + length], tdata[toff - t0:toff - t0 + tlen]))
        yield items


def _decodes(jpeg: bytes, size) -> bool:
    got = codec.jpeg_size(jpeg)
    if got is None or (None not in size and got != size):
        return False
    return codec.decode_jpeg(jpeg, codec.reduction_for(*got)) is not None


def _runs(offsets: np.ndarray, lengths: np.ndarray):
    """Frame indices in blocks of consecutive frames spanning at most ``_BLOCK`` bytes of JPEG."""
    n = offsets.size
    start = 0
    while start < n:
        stop = start + 1
        base = int(offsets[start])
        while (stop < n and offsets[stop] >= offsets[stop - 1]
               and int(offsets[stop] + lengths[stop]) - base <= _BLOCK):
            stop += 1
        yield list(range(start, stop))
        start = stop
