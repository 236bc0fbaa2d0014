"""Toy corridor passes for the fast-path tests: a textured strip walked by a camera.

``strip(length_m, seed)`` is a ``(117, W, 3) uint8`` texture of a corridor
wall (``PPM`` pixels a metre); ``write_pass(root, texture, k)`` records pass
``C1_Pkk`` along it (4 frames a second, about 1.2 m a second, wheel
positions with a +-5 % scale error) and returns its directory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

PPM = 24  # strip pixels per metre


def strip(length_m: float, seed: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    w = int(length_m * PPM) + 216
    base = rng.uniform(0, 255, size=(30, w // 6 + 1, 3)).astype(np.float32)
    img = cv2.resize(base, (w, 117), interpolation=cv2.INTER_CUBIC)
    for _ in range(int(length_m * 6)):
        x0, y0 = int(rng.uniform(0, w - 20)), int(rng.uniform(5, 100))
        img[y0:y0 + int(rng.uniform(3, 15)), x0:x0 + int(rng.uniform(3, 20))] = rng.uniform(0, 255, 3)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_pass(root: Path, texture, k: int, length_m: float = 12.0, fps: float = 4.0) -> Path:
    from edge.passes import PassWriter

    rng = np.random.default_rng(k)
    n = int(length_m / 1.2 * fps)
    pos = np.minimum(np.arange(n) * 1.2 / fps * rng.uniform(0.95, 1.05), length_m)
    path = root / f"C1_P{k:02d}.pass"
    meta = {"route": "C1", "site": "toy", "device_profile": "handheld", "fps": fps}
    with PassWriter(path, meta, durable=False, thumb_codec="raw") as w:
        for i in range(n):
            x = int(pos[i] * PPM)
            crop = texture[:, x:x + 208].astype(np.float32) * rng.uniform(0.85, 1.15)
            crop += rng.normal(0, 5, crop.shape)
            w.add_frame(np.clip(crop, 0, 255).astype(np.uint8), 10.0 + i / fps, 1.7e9 + i / fps)
        w.set_positions(pos)
    return path
