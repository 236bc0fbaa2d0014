"""Import passes of the RSM dataset (Rivera-Rubio et al. 2015; docs/METHOD.md, "The RSM dataset's layout").

Input layout::

    ROOT/C<c>/videos/<p>/frames_resized_w208p/00001.jpg ...
    ROOT/ground_truth_C<c>_P<p>.csv      (or ROOT/C<c>/ground_truth_C<c>_P<p>.csv)

The CSV has header ``Filename,position`` and one row per frame, position in
centimetres along the corridor.  Each pass becomes ``OUT/C<c>/C<c>_P<pp>.pass``
with positions in metres and the JPEG bytes unchanged.

RSM has no per-frame timestamps: ``t_mono`` = frame index / ``fps`` (nominal
30 fps; the videos were 24-30 fps) and ``t_wall`` the same; meta
``timestamps`` says so.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from edge.errors import InputDataError
from edge.importers.common import IMAGE_SUFFIXES, check_fps, check_order, load_frame, write_pass
from edge.importers.csvfile import number, read_table
from edge.routes import pass_name, route_name

_CSV = re.compile(r"^ground_truth_C(\d+)_P(\d+)\.csv$")


def find_rsm_passes(root: Path) -> list[tuple[int, int, Path]]:
    """``(corridor, pass, csv_path)`` for every ground-truth CSV at ``root`` or in ``root/C<c>/``."""
    found: dict[tuple[int, int], Path] = {}
    for csv in sorted(root.glob("ground_truth_C*_P*.csv")) + sorted(root.glob("C*/ground_truth_C*_P*.csv")):
        m = _CSV.match(csv.name)
        if m and (int(m.group(1)), int(m.group(2))) not in found:
            if csv.parent != root and csv.parent.name != f"C{int(m.group(1))}":  # the RSM layout
                continue
            found[(int(m.group(1)), int(m.group(2)))] = csv
    return [(c, p, path) for (c, p), path in sorted(found.items())]


def read_rsm_csv(csv: Path) -> list[tuple[int, str, float]]:
    """Rows ``(line_number, filename, position_cm)`` of an RSM ground-truth CSV."""
    _, rows = read_table(csv, ("Filename", "position"))
    if not rows:
        raise InputDataError(f"{csv}: no rows; expected one row per frame")
    out, seen = [], {}
    for line_no, row in rows:
        name = row["Filename"]
        if not name or "/" in name or "\\" in name:
            raise InputDataError(f"{csv}:{line_no}: Filename {name!r} is not a frame file name")
        if name in seen:
            raise InputDataError(f"{csv}:{line_no}: {name} is listed again (first on line {seen[name]})")
        seen[name] = line_no
        out.append((line_no, name, number(csv, line_no, "position", row["position"])))
    return out


def frames_dir(root: Path, corridor: int, pass_no: int) -> Path:
    """``root/C<c>/videos/<p>/frames_resized_w208p``."""
    return root / route_name(corridor) / "videos" / str(pass_no) / "frames_resized_w208p"


def _check_number(what: str, value: int) -> int:
    from edge.errors import ConfigError

    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{what} {value!r}: RSM corridors and passes are numbered from 1")
    return value


def import_rsm_pass(root, corridor: int, pass_no: int, out, *, csv: Path | None = None,
                    fps: float = 30.0, device_profile: str | None = None,
                    strict: bool = False) -> Path:
    """Import one RSM pass; return the new pass directory ``out/C<c>/C<c>_P<pp>.pass``.

    Ground truth that goes backwards is imported with a warning, or refused
    with ``strict``.
    """
    root, out, fps = Path(root), Path(out), check_fps(fps)
    corridor, pass_no = _check_number("--corridor", corridor), _check_number("--pass", pass_no)
    if csv is None:
        candidates = [root / f"ground_truth_C{corridor}_P{pass_no}.csv",
                      root / route_name(corridor) / f"ground_truth_C{corridor}_P{pass_no}.csv"]
        csv = next((c for c in candidates if c.is_file()), None)
        if csv is None:
            raise InputDataError(f"ground truth of corridor {corridor} pass {pass_no} not found: "
                                 f"looked for {candidates[0]} and {candidates[1]}")
    rows = read_rsm_csv(csv)
    folder = frames_dir(root, corridor, pass_no)
    if not folder.is_dir():
        raise InputDataError(f"{folder}: frames folder of corridor {corridor} pass {pass_no} not found")
    present = {p.name for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES}
    for line_no, name, _ in rows:
        if name not in present:
            raise InputDataError(f"{csv}:{line_no}: frame {name} is not in {folder}")
    extra = sorted(present - {name for _, name, _ in rows})
    if extra:
        raise InputDataError(f"{folder}: {len(extra)} frame(s) have no row in {csv}, first: {extra[0]}")
    pass_id = pass_name(corridor, pass_no)
    meta = {
        "site": "rsm", "route": route_name(corridor), "pass_id": pass_id, "fps": fps,
        "device_profile": device_profile, "position_unit": "m",
        "timestamps": f"synthesized: frame index / {fps:g} fps (RSM has no per-frame times)",
        "source": "rsm", "source_frames": str(folder), "source_ground_truth": str(csv),
    }
    positions = np.array([cm for _, _, cm in rows], dtype=np.float64) / 100.0
    check_order(positions * 100.0, lambda i: f"{csv}:{rows[i][0]}", f"{csv}", "cm", strict)
    frames = ((load_frame(folder / name), i / fps, i / fps, folder / name)
              for i, (_, name, _) in enumerate(rows))
    return write_pass(out / route_name(corridor) / f"{pass_id}.pass", meta, frames, positions,
                      total=len(rows), desc=pass_id)


def import_rsm(root, out, *, corridor: int | None = None, pass_no: int | None = None,
               fps: float = 30.0, device_profile: str | None = None,
               strict: bool = False) -> list[Path]:
    """Import every RSM pass under ``root`` (or those of ``corridor`` / ``pass_no``)."""
    root = Path(root)
    check_fps(fps)
    if corridor is not None:
        _check_number("--corridor", corridor)
    if pass_no is not None:
        _check_number("--pass", pass_no)
    if not root.is_dir():
        raise InputDataError(f"{root}: RSM dataset folder not found")
    if corridor is not None and pass_no is not None:
        return [import_rsm_pass(root, corridor, pass_no, out, fps=fps, device_profile=device_profile,
                                strict=strict)]
    todo = [(c, p, csv) for c, p, csv in find_rsm_passes(root)
            if (corridor is None or c == corridor) and (pass_no is None or p == pass_no)]
    if not todo:
        raise InputDataError(f"{root}: no ground_truth_C<c>_P<p>.csv (at the root or in C<c>/) "
                             "matching the corridor/pass asked for")
    return [import_rsm_pass(root, c, p, out, csv=csv, fps=fps, device_profile=device_profile,
                            strict=strict)
            for c, p, csv in todo]
