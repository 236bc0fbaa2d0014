"""Pass storage: frames written per second, bytes per frame, thumbnail read speed.

Writes passes into ``work`` (so the figures are those of the disk ``work``
is on; on a Pi, point it at the SD card) from camera-like synthetic images:
smooth structure with edges and sensor noise, JPEG-encoded as an MJPG
camera would deliver them.  Figures are single-threaded, durable commits
(fsync every batch) unless marked otherwise.
"""

from __future__ import annotations

import os
import platform
import shutil
import time
from pathlib import Path

import numpy as np


def _scene(rng, h: int, w: int) -> np.ndarray:
    import cv2

    x = np.arange(w, dtype=np.float32)
    img = np.empty((h, w, 3), np.float32)
    img[:] = (0.5 + 0.3 * np.sin(x / (w / 13.0)))[None, :, None] * np.array([180, 165, 130])
    for _ in range(40):
        x0, y0 = rng.integers(0, w), rng.integers(0, h)
        ww, hh = rng.integers(w // 60, w // 4), rng.integers(h // 30, h // 2)
        img[y0:y0 + hh, x0:x0 + ww] = img[y0:y0 + hh, x0:x0 + ww] * 0.5 + rng.uniform(0, 255, 3) * 0.5
    img = cv2.GaussianBlur(img, (0, 0), 1.5) + rng.normal(0, 4, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _frames(rng, n: int, h: int, w: int) -> list[np.ndarray]:
    base = [_scene(rng, h, w) for _ in range(8)]
    return [np.roll(base[k % 8], 7 * k, axis=1) for k in range(n)]


def _write(path: Path, payloads, **kw) -> tuple[float, dict]:
    from edge.passes import PassWriter

    if path.exists():
        shutil.rmtree(path)
    start = time.perf_counter()
    with PassWriter(path, {"route": "bench", "metres_per_tick": 0.01}, **kw) as w:
        for k, payload in enumerate(payloads):
            w.add_wheel(k / 30.0, k)
            w.add_frame(payload, k / 30.0, 1.7e9 + k / 30.0)
    seconds = time.perf_counter() - start
    sizes = {f: os.path.getsize(path / f) for f in ("frames.mjpeg", "thumbs.bin", "pass.sqlite")}
    return seconds, sizes


def run(work: Path) -> None:
    from edge.passes import codec, open_pass

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"{os.cpu_count()} cpus, python {platform.python_version()}; disk of {work.resolve()}")
    print("load average at start: {:.2f} {:.2f} {:.2f} (figures scale with it)".format(*os.getloadavg()))
    print("images: synthetic camera-like scenes (structure + edges + sensor noise)\n")

    n_hd = 150
    hd = _frames(rng, n_hd, 720, 1280)
    hd_jpeg = [codec.encode_jpeg(img, 90) for img in hd]
    reps = 20
    t0 = time.perf_counter()
    for j in hd_jpeg[:reps]:
        codec.decode_jpeg(j)
    full_ms = (time.perf_counter() - t0) / reps * 1e3
    t0 = time.perf_counter()
    for j in hd_jpeg[:reps]:
        codec.thumbnail_from_jpeg(j, (1280, 720))
    reduced_ms = (time.perf_counter() - t0) / reps * 1e3
    print(f"1280x720 JPEG q90: {np.mean([len(j) for j in hd_jpeg]) / 1e3:.1f} kB; full decode "
          f"{full_ms:.2f} ms, thumbnail via 1/4-scale decode {reduced_ms:.2f} ms\n")

    n_small = 600
    small = _frames(rng, n_small, 117, 208)
    cases = [
        ("1280x720 JPEG bytes", hd_jpeg, dict(thumb_codec="png")),
        ("1280x720 JPEG bytes", hd_jpeg, dict(thumb_codec="raw")),
        ("1280x720 JPEG bytes, no fsync", hd_jpeg, dict(thumb_codec="png", durable=False)),
        ("208x117 RGB array (q90)", small, dict(thumb_codec="png")),
        ("208x117 RGB array (q90)", small, dict(thumb_codec="raw")),
        ("208x117 RGB array, no fsync", small, dict(thumb_codec="png", durable=False)),
    ]
    print(f"{'input':<32} {'thumbs':<6} {'frames/s':>9} {'JPEG B/fr':>10} {'thumb B/fr':>10} "
          f"{'index B/fr':>10} {'thumb read/s':>12}")
    for k, (label, payloads, kw) in enumerate(cases):
        path = work / f"case{k}.pass"
        seconds, sizes = _write(path, payloads, **kw)
        n = len(payloads)
        with open_pass(path) as p:
            t0 = time.perf_counter()
            p.thumbnails()
            read_rate = n / (time.perf_counter() - t0)
        print(f"{label:<32} {kw['thumb_codec']:<6} {n / seconds:9.1f} "
              f"{sizes['frames.mjpeg'] / n:10.0f} {sizes['thumbs.bin'] / n:10.0f} "
              f"{sizes['pass.sqlite'] / n:10.0f} {read_rate:12.0f}")
        shutil.rmtree(path)
    print("\nA recorder needs 30 frames/s at 1280x720; commits every 15 frames or 0.5 s.")
