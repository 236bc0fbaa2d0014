"""A contact sheet of a synthetic site: two passes of one route at the same positions.

One row per pass (by default the route's first hand-held and first head-worn
pass), one column per position (evenly spaced along the route); each tile is
the frame whose ground-truth position is nearest, labelled with the pass and
the position.  Two tiles in one column show one place seen twice.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.errors import ConfigError, PassError


def contact_sheet(passes, columns: int = 6) -> np.ndarray:
    """``(rows * 129, columns * 208, 3) uint8`` RGB: thumbnails of ``passes`` at ``columns`` shared positions."""
    import cv2

    from edge.passes import open_pass

    readers = [open_pass(p) for p in passes]
    try:
        gts = [r.positions() for r in readers]
        lo = max(float(g.min()) for g in gts)
        hi = min(float(g.max()) for g in gts)
        spots = np.linspace(lo + 0.05 * (hi - lo), lo + 0.95 * (hi - lo), columns)
        rows = []
        for r, g in zip(readers, gts, strict=True):
            idx = [int(np.argmin(np.abs(g - s))) for s in spots]
            thumbs = r.thumbnails(idx)
            tiles = []
            for k, th in enumerate(thumbs):
                tile = np.zeros((129, 208, 3), np.uint8)
                tile[:117] = th
                label = f"{r.meta.get('pass_id', '?')} {r.meta.get('device_profile', '')} {g[idx[k]]:.1f} m"
                cv2.putText(tile, label, (3, 126), cv2.FONT_HERSHEY_PLAIN, 0.7, (255, 255, 255), 1)
                tiles.append(tile)
            rows.append(np.concatenate(tiles, 1))
        return np.concatenate(rows, 0)
    finally:
        for r in readers:
            r.close()


def preview(out, route: str = "C1", passes: tuple[str, ...] | None = None, columns: int = 6,
            path=None) -> Path:
    """Write the contact sheet of ``route`` in the site at ``out`` as a PNG; return its path.

    ``passes`` are pass ids (default: the route's first hand-held and first
    head-worn pass); ``path`` defaults to ``out/preview_<route>.png``.
    """
    import cv2

    from edge.passes import find_passes, open_pass

    root = Path(out) / "passes" / route
    found = find_passes(root) if root.is_dir() else []
    if not found:
        raise PassError(f"no passes of route {route!r} under {root}; run edge synth first")
    if passes is None:
        chosen, seen = [], set()
        for p in found:
            with open_pass(p) as r:
                prof = r.meta.get("device_profile")
            if prof not in seen:
                seen.add(prof)
                chosen.append(p)
        if len(chosen) < 2:
            chosen = found[:2]
    else:
        by_id = {Path(p).stem: p for p in found}
        missing = [q for q in passes if q not in by_id]
        if missing:
            raise ConfigError(f"preview passes {missing}: not found under {root}; have {sorted(by_id)}")
        chosen = [by_id[q] for q in passes]
    sheet = contact_sheet(chosen, columns)
    target = Path(path) if path is not None else Path(out) / f"preview_{route}.png"
    if not cv2.imwrite(str(target), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise PassError(f"could not write the preview image {target}")
    return target
