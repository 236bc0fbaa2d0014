"""Capture benchmarks: CPU of ``edge record`` at 30 fps 1280x720, and the edge rates the wheel paths keep.

1. A real recording through :class:`edge.capture.recorder.Recorder` (file
   camera paced at 30 fps on the system clock, durable pass writer, mock GPIO
   wheel, status line, checks): CPU seconds (``time.process_time``, all
   threads) per wall second, i.e. the fraction of one core.  Sources: a
   folder of 1280x720 JPEGs and an MJPG video (an MJPG camera's case: JPEG
   bytes kept, thumbnails from a reduced decode), and an MPEG-4 video (each
   frame decoded and JPEG-encoded).
2. The GPIO quadrature path (gpiozero MockFactory pins -> callbacks ->
   decoder) driven as fast as Python can toggle the pins: edges per second,
   and whether any edge was lost.
3. The serial bridge's frame decoder: messages per second.
"""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path

import numpy as np


def _frames(folder: Path, n: int, w: int = 1280, h: int = 720) -> None:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    base = cv2.resize(rng.integers(0, 255, (h // 8, w // 8, 3), dtype=np.uint8), (w, h),
                      interpolation=cv2.INTER_CUBIC)
    for i in range(n):
        img = np.roll(base, 12 * i, axis=1)
        noise = rng.normal(0, 4, img.shape)
        img = np.clip(img + noise, 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"{i + 1:05d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 85])


def _video(folder: Path, path: Path, fourcc: str = "MJPG") -> None:
    import cv2

    files = sorted(folder.glob("*.jpg"))
    first = cv2.imread(str(files[0]))
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30.0, (first.shape[1], first.shape[0]))
    for f in files:
        vw.write(cv2.imread(str(f)))
    vw.release()


def _record(work: Path, source: Path, seconds: float) -> dict:
    from edge.capture.config import from_dict
    from edge.capture.recorder import Recorder
    from edge.passes import open_pass

    out = work / f"passes-{source.name}"
    shutil.rmtree(out, ignore_errors=True)
    cfg = from_dict({
        "output": {"dir": str(out), "route": "B1"},
        "camera": {"backend": "file", "path": str(source), "fps": 30.0, "pace": True, "loop": True,
                   "reader": "thread"},
        "wheel": {"backend": "gpio", "pin_factory": "mock", "metres_per_tick": 0.1},
        "checks": {"ntp": "off", "wheel_idle": "off"},
        "control": {"max_seconds": seconds},
    })
    rec = Recorder(cfg, out=io.StringIO())
    cpu0, wall0 = time.process_time(), time.perf_counter()
    (path,) = rec.run()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    p = open_pass(path)
    return {"frames": len(p), "wall_s": wall, "cpu_s": cpu,
            "MB": sum(f.stat().st_size for f in path.iterdir()) / 1e6}


def _gpio_rate(edges: int, glitch_s: float) -> tuple[float, int]:
    from gpiozero.pins.mock import MockFactory

    from edge.hardware.clock import SystemClock
    from edge.hardware.wheel_gpio import GpioWheel

    factory = MockFactory()
    wheel = GpioWheel(17, 18, pin_factory=factory, clock=SystemClock(), pull="down", glitch_s=glitch_s)
    wheel.start()
    a, b = factory.pin(17), factory.pin(18)
    seq = [(b, True), (a, True), (b, False), (a, False)]  # forward, x4
    t0 = time.perf_counter()
    for k in range(edges):
        pin, level = seq[k & 3]
        pin.drive_high() if level else pin.drive_low()
    dt = time.perf_counter() - t0
    wheel.stop()
    got = sum(1 for _ in wheel.poll())
    return edges / dt, edges - got


def _decoder_rate(n: int) -> float:
    from edge.hardware.serial_proto import EDGE, FrameDecoder, Message, encode

    stream = b"".join(encode(Message(EDGE, k, 1_000_000 + 1000 * k, k)) for k in range(n))
    dec = FrameDecoder()
    t0 = time.perf_counter()
    msgs = []
    for i in range(0, len(stream), 4096):
        msgs += dec.feed(stream[i : i + 4096])
    dt = time.perf_counter() - t0
    assert len(msgs) == n
    return n / dt


def run(work: Path) -> None:
    import cv2

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    folder = work / "frames720p"
    if not (folder / "00060.jpg").is_file():
        _frames(folder, 60)
    video = work / "walk720p.avi"
    if not video.is_file():
        _video(folder, video)
    mpeg4 = work / "walk720p.mp4"
    if not mpeg4.is_file():
        _video(folder, mpeg4, "mp4v")
    seconds = 10.0
    print(f"recording 1280x720 at 30 fps for {seconds:g} s, paced on the system clock "
          f"(OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads)")
    with open("/proc/loadavg") as f:
        load = f.read().split()[0]
    print(f"(load average {load} on {os.cpu_count()} cores: wall-clock rates suffer when the machine is shared;"
          " CPU per frame does not)")
    print(f"{'source':<22}{'frames':>8}{'wall s':>8}{'cpu s':>8}{'core %':>8}{'ms/frame':>10}"
          f"{'% @30fps':>10}{'pass MB':>9}")
    sources = (("JPEG folder", folder), ("MJPG video (packets)", video), ("MPEG-4 video (decoded)", mpeg4))
    for name, src in sources:
        r = _record(work, src, seconds)
        per = 1e3 * r["cpu_s"] / max(1, r["frames"])
        print(f"{name:<22}{r['frames']:>8}{r['wall_s']:>8.2f}{r['cpu_s']:>8.2f}"
              f"{100 * r['cpu_s'] / r['wall_s']:>7.1f}%{per:>10.2f}{per * 3:>9.1f}%{r['MB']:>9.1f}")
    print("\nGPIO quadrature path (gpiozero MockFactory, pins toggled as fast as possible)")
    print(f"{'glitch window':<22}{'edges':>8}{'edges/s':>12}{'lost':>6}")
    for glitch in (0.0, 200e-6):
        rate, lost = _gpio_rate(200_000, glitch)
        print(f"{glitch * 1e6:>9.0f} us{'':<10}{200_000:>8}{rate:>12.0f}{lost:>6}")
    print(f"\nserial bridge frame decoder: {_decoder_rate(50_000):,.0f} messages/s")
