"""The recorded pass: one walk of one route by one device.

A pass holds its frames (JPEG as recorded, plus a 208 x 117 thumbnail each),
each frame's monotonic and wall-clock time, the wheel log, optional IMU
samples, events, metadata and the ground-truth position of every frame.
Storage: a directory ``<name>.pass/`` (``docs/PASS_FORMAT.md``).

>>> with PassWriter("walk.pass", {"route": "C1", "metres_per_tick": 0.1}) as w:  # doctest: +SKIP
...     w.add_frame(jpeg_bytes, t_mono, t_wall)
...     w.add_wheel(t_mono, ticks)
>>> p = open_pass("walk.pass"); p.thumbnails().shape  # doctest: +SKIP
(N, 117, 208, 3)
"""

from edge.passes.fingerprint import pass_fingerprint
from edge.passes.reader import PassReader, find_passes, open_pass
from edge.passes.writer import PassWriter

__all__ = ["PassReader", "PassWriter", "find_passes", "open_pass", "pass_fingerprint"]
