"""Import an image-sequence traversal (one folder of images per traversal).

Place-recognition datasets (Nordland, ...) give each traversal of a route as
a folder of images, with ground truth as *frame correspondences* between
traversals.  Two forms are read:

- identity (default): image ``k`` (in natural file-name order) of every
  traversal shows the same place, so frame ``k``'s position is ``k`` with
  ``position_unit = "frame"``;
- a CSV ``Filename,position`` with one row per image, ``position`` in
  ``unit`` (``"frame"``: an index into the reference traversal; ``"m"``: metres).

There are no per-frame timestamps: ``t_mono`` = index / ``fps``; meta
``timestamps`` says so.  JPEG files are stored unchanged; other formats
(PNG, ...) are encoded as JPEG at ``jpeg_quality``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.errors import ConfigError, InputDataError
from edge.importers.common import (
    check_fps,
    check_order,
    check_pass_name,
    list_images,
    load_frame,
    write_pass,
)
from edge.importers.csvfile import number, read_table


def read_correspondences(csv: Path, images: list[Path], strict: bool = False,
                         unit: str = "") -> np.ndarray:
    """``(N,)`` positions of ``images`` from a ``Filename,position`` CSV (one row per image).

    Positions that go backwards (in the images' order) are read with a
    warning, or refused with ``strict``.
    """
    _, rows = read_table(csv, ("Filename", "position"))
    by_name: dict[str, tuple[int, float]] = {}
    names = {p.name for p in images}
    for line_no, row in rows:
        name = row["Filename"]
        if name in by_name:
            raise InputDataError(f"{csv}:{line_no}: {name} is listed again "
                                 f"(first on line {by_name[name][0]})")
        if name not in names:
            raise InputDataError(f"{csv}:{line_no}: {name} is not an image of {images[0].parent}")
        by_name[name] = (line_no, number(csv, line_no, "position", row["position"]))
    missing = [p.name for p in images if p.name not in by_name]
    if missing:
        raise InputDataError(f"{csv}: no row for {len(missing)} image(s) of {images[0].parent}, "
                             f"first: {missing[0]}")
    positions = np.array([by_name[p.name][1] for p in images], dtype=np.float64)
    check_order(positions, lambda i: f"{csv}:{by_name[images[i].name][0]} ({images[i].name})",
                str(csv), {"m": "m", "frame": "frames"}.get(unit, unit), strict)
    return positions


def import_sequence(folder, out, *, correspondences=None, unit: str = "frame",
                    fps: float = 30.0, site: str | None = None, route: str | None = None,
                    pass_id: str | None = None, jpeg_quality: int = 95,
                    strict: bool = False) -> Path:
    """Import the images in ``folder`` as the pass ``out/<pass_id>.pass``; return its path.

    ``pass_id`` defaults to the folder's name and ``route`` to its parent's
    (``nordland/summer`` -> route ``nordland``, pass ``summer``); both must be
    safe names (letters, digits, ``_``, ``-``, ``.``).  Ground truth that goes
    backwards is imported with a warning, or refused with ``strict``.
    """
    folder, out, fps = Path(folder), Path(out), check_fps(fps)
    if unit not in ("frame", "m"):
        raise ConfigError(f"unit={unit!r}: expected 'frame' or 'm'")
    if pass_id is not None:
        check_pass_name("--pass-id", pass_id, "name the pass, e.g. --pass-id summer")
    if route is not None:
        check_pass_name("--route", route, "name the route, e.g. --route nordland")
    images = list_images(folder)
    pass_id = pass_id or check_pass_name(
        f"pass id (the folder's name, {folder.resolve()})", folder.resolve().name,
        "give --pass-id")
    route = route or check_pass_name(
        f"route (the folder's parent's name, {folder.resolve().parent})",
        folder.resolve().parent.name, "give --route")
    if correspondences is None:
        if unit != "frame":
            raise ConfigError("identity correspondence counts frames: use unit 'frame' "
                              "or give a correspondence CSV")
        positions = np.arange(len(images), dtype=np.float64)
        gt = "identity: frame k of every traversal shows the same place"
    else:
        positions = read_correspondences(Path(correspondences), images, strict, unit)
        gt = f"correspondences from {correspondences}"
    meta = {
        "site": site, "route": route, "pass_id": pass_id,
        "fps": fps, "position_unit": unit, "source": "sequence", "source_frames": str(folder),
        "correspondence": gt,
        "timestamps": f"synthesized: frame index / {fps:g} fps (the sequence has no times)",
    }
    frames = ((load_frame(p), i / fps, i / fps, p) for i, p in enumerate(images))
    return write_pass(out / f"{pass_id}.pass", meta, frames, positions, total=len(images),
                      jpeg_quality=jpeg_quality, desc=pass_id)
