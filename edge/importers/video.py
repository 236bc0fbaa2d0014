"""Import a video file with a CSV of per-frame positions or timestamps.

The CSV has a header and one row per video frame, in order, with columns

- ``frame`` (optional): the 0-based frame number, checked against the row's place;
- ``t`` (optional): the frame's time in seconds (strictly increasing);
- ``position`` (optional): the frame's position along the route in metres.

Ground truth is ``position`` where given.  Otherwise it comes from a wheel
log CSV (``t,ticks``: cumulative ticks at times on the same clock as the
frames) with ``metres_per_tick``, interpolated at the frame times
(:func:`edge.passes.groundtruth.positions_from_wheel`).  Frame times are
``t`` where given, else frame number / the video's nominal frame rate
(``CAP_PROP_FPS``, 30 if the file does not say).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.errors import ConfigError, InputDataError
from edge.importers.common import check_order, check_pass_name, write_pass
from edge.importers.csvfile import increasing, number, read_table


def read_frame_table(csv: Path, strict: bool = False) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(t (N,) or None, position (N,) or None)`` from a per-frame CSV.

    Positions that go backwards are read with a warning, or refused with ``strict``.
    """
    header, rows = read_table(csv, (), ("frame", "t", "position"))
    if "t" not in header and "position" not in header:
        raise InputDataError(f"{csv}:1: header {','.join(header)!r} has neither a 't' nor a "
                             "'position' column; give at least one")
    if not rows:
        raise InputDataError(f"{csv}: no rows; expected one row per video frame")
    cols: dict[str, list[tuple[int, float]]] = {c: [] for c in header}
    for k, (line_no, row) in enumerate(rows):
        for c in header:
            cols[c].append((line_no, number(csv, line_no, c, row[c])))
        if "frame" in header and cols["frame"][-1][1] != k:
            raise InputDataError(f"{csv}:{line_no}: frame {row['frame']!r}, expected {k} "
                                 "(one row per frame, in order, from 0)")
    if "t" in cols:
        increasing(csv, cols["t"], "t", strict=True)
    t = np.array([v for _, v in cols["t"]]) if "t" in cols else None
    pos = np.array([v for _, v in cols["position"]]) if "position" in cols else None
    if pos is not None:
        check_order(pos, lambda i: f"{csv}:{cols['position'][i][0]}", str(csv), "m", strict)
    return t, pos


def read_wheel_csv(csv: Path, strict: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(t (M,), ticks (M,))`` from a ``t,ticks`` wheel log CSV.

    Ticks that go backwards (the wheel rolled back) are read with a warning,
    or refused with ``strict``.
    """
    _, rows = read_table(csv, ("t", "ticks"))
    if not rows:
        raise InputDataError(f"{csv}: no rows; expected one row per wheel edge")
    t = [(ln, number(csv, ln, "t", r["t"])) for ln, r in rows]
    ticks = []
    for ln, r in rows:
        v = number(csv, ln, "ticks", r["ticks"])
        if v != int(v):
            raise InputDataError(f"{csv}:{ln}: ticks {r['ticks']!r} is not an integer")
        ticks.append(v)
    increasing(csv, t, "t", strict=False)
    check_order(np.array(ticks), lambda i: f"{csv}:{rows[i][0]}", f"{csv} (ticks)", "ticks", strict)
    return np.array([v for _, v in t]), np.array(ticks)


def _video_frames(video: Path):
    import cv2

    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise InputDataError(f"{video}: cannot open it as a video (missing file or unknown format)")
    fps = cap.get(cv2.CAP_PROP_FPS)
    fps = fps if fps and np.isfinite(fps) and fps > 0 else 30.0
    try:
        k = 0
        while True:
            ok, bgr = cap.read()
            if not ok:
                return
            yield k, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), k / fps
            k += 1
    finally:
        cap.release()


def import_video(video, csv, out, *, wheel=None, metres_per_tick: float | None = None,
                 site: str | None = None, route: str | None = None, pass_id: str | None = None,
                 jpeg_quality: int = 90, strict: bool = False) -> Path:
    """Import ``video`` with its per-frame ``csv`` as ``out/<pass_id>.pass``; return its path.

    ``pass_id`` defaults to the video file's stem; it and ``route`` must be
    safe names.  Ground truth (positions or wheel ticks) that goes backwards
    is imported with a warning, or refused with ``strict``.
    """
    video, csv, out = Path(video), Path(csv), Path(out)
    if pass_id is not None:
        check_pass_name("--pass-id", pass_id, "name the pass, e.g. --pass-id C1_P01")
    if route is not None:
        check_pass_name("--route", route, "name the route, e.g. --route C1")
    if metres_per_tick is not None and not (np.isfinite(metres_per_tick) and metres_per_tick > 0):
        raise ConfigError(f"--metres-per-tick {metres_per_tick:g}: give the wheel's calibration, "
                          "a finite number above 0 (edge wheel calibrate measures it)")
    if not (isinstance(jpeg_quality, int) and 1 <= jpeg_quality <= 100):
        raise ConfigError(f"--quality {jpeg_quality!r}: give a JPEG quality from 1 to 100")
    if not video.is_file():
        raise InputDataError(f"{video}: video file not found")
    pass_id = pass_id or check_pass_name(f"pass id (the video's file stem, {video.name})",
                                         video.stem, "give --pass-id")
    t_csv, pos = read_frame_table(csv, strict)
    if pos is None and wheel is None:
        raise InputDataError(f"{csv} has no 'position' column: give positions, or a wheel log "
                             "(--wheel) with --metres-per-tick")
    if pos is None and metres_per_tick is None:
        raise ConfigError("a wheel log needs --metres-per-tick (the wheel's calibration)")
    wheel_log = read_wheel_csv(Path(wheel), strict) if wheel is not None else None
    n_rows = (t_csv if t_csv is not None else pos).size

    def frames():
        count = 0
        for k, rgb, t_video in _video_frames(video):
            if k >= n_rows:
                raise InputDataError(f"{csv}: {n_rows} rows, but {video} has more frames; "
                                     "give one row per frame")
            t = float(t_csv[k]) if t_csv is not None else t_video
            count += 1
            yield rgb, t, t, f"{video} frame {k}"
        if count != n_rows:
            raise InputDataError(f"{csv}: {n_rows} rows, but {video} has {count} frames; "
                                 "give one row per frame")

    meta = {
        "site": site, "route": route, "pass_id": pass_id, "position_unit": "m",
        "metres_per_tick": metres_per_tick, "source": "video", "source_video": str(video),
        "source_csv": str(csv),
        "timestamps": (f"from {csv} column t" if t_csv is not None
                       else "synthesized: frame number / the video's nominal fps"),
    }
    return write_pass(out / f"{pass_id}.pass", meta, frames(), pos, wheel=wheel_log,
                      total=n_rows, jpeg_quality=jpeg_quality, desc=pass_id)
