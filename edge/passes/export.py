"""Export a pass in the RSM dataset's layout (docs/METHOD.md, "The RSM dataset's layout").

Writes, under ``out``::

    C<c>/videos/<p>/frames_resized_w208p/00001.jpg, 00002.jpg, ...
    ground_truth_C<c>_P<p>.csv        header ``Filename,position``, centimetres, 2 decimals

Frames are the 208 x 117 thumbnails as JPEG; a pass whose frames already are
208 x 117 JPEGs (an imported RSM pass) has its JPEG bytes copied unchanged,
so importing and exporting RSM data round-trips byte for byte.

Every file is written atomically (:mod:`edge.atomic`): an interrupted export
leaves whole files only, never a truncated one; the CSV is written last.
"""

from __future__ import annotations

from pathlib import Path

from edge.atomic import write_bytes, write_text
from edge.errors import ConfigError
from edge.frames import THUMB_H, THUMB_W
from edge.routes import pass_number, route_number


def rsm_numbers(meta: dict) -> tuple[int | None, int | None]:
    """Corridor and pass numbers from meta ``route`` (``"C2"``) and ``pass_id`` (``"C2_P05"``)."""
    return route_number(meta.get("route")), pass_number(meta.get("pass_id"))


def export_rsm(reader, out, corridor: int | None = None, pass_no: int | None = None,
               quality: int = 95) -> Path:
    """Write pass ``reader`` (a :class:`~edge.passes.PassReader`) in RSM layout; return the CSV path.

    ``corridor``/``pass_no`` default to the numbers in the pass's ``route`` and
    ``pass_id``.  Positions are written in centimetres; a pass whose
    ``position_unit`` is ``"frame"`` cannot be exported (RSM positions are lengths).
    """
    from edge.passes import codec

    c0, p0 = rsm_numbers(reader.meta)
    corridor = c0 if corridor is None else corridor
    pass_no = p0 if pass_no is None else pass_no
    if corridor is None or pass_no is None:
        raise ConfigError(
            f"{reader.path}: cannot tell the RSM corridor/pass numbers from route="
            f"{reader.meta.get('route')!r} pass_id={reader.meta.get('pass_id')!r}; "
            "give --corridor and --pass"
        )
    for name, v in (("corridor", corridor), ("pass", pass_no)):
        if not (isinstance(v, int) and v >= 0):
            raise ConfigError(f"{name}={v!r}: expected a non-negative integer")
    if reader.meta.get("position_unit", "m") != "m":
        raise ConfigError(
            f"{reader.path}: positions are in {reader.meta.get('position_unit')!r}, "
            "not metres; the RSM layout needs lengths"
        )
    positions_cm = reader.positions() * 100.0
    out = Path(out)
    frames_dir = out / f"C{corridor}" / "videos" / str(pass_no) / "frames_resized_w208p"
    if frames_dir.exists() and any(frames_dir.iterdir()):
        raise ConfigError(f"{frames_dir} already holds files; remove it or choose another --out")
    frames_dir.mkdir(parents=True, exist_ok=True)
    as_is = (reader.meta.get("width"), reader.meta.get("height")) == (THUMB_W, THUMB_H)
    lines = ["Filename,position"]
    for i in range(len(reader)):
        name = f"{i + 1:05d}.jpg"
        if as_is:
            data = reader.jpeg(i)
        else:
            data = codec.encode_jpeg(reader.thumbnails([i])[0], quality)
        write_bytes(frames_dir / name, data)
        lines.append(f"{name},{positions_cm[i]:.2f}")
    csv = out / f"ground_truth_C{corridor}_P{pass_no}.csv"
    write_text(csv, "\n".join(lines) + "\n")
    return csv
