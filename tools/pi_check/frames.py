"""Replay the first frames of a pass through edge's live pipeline; write what each frame gave.

Runs where ``edge`` is installed with its runtime dependencies only (numpy,
OpenCV, onnxruntime): on the host and inside an emulated Raspberry Pi OS
root, so the two can be compared (:mod:`pi_check.compare`).  It is a
standalone script::

    python frames.py --pass C1_P03.pass --model model.onnx --index site.sqlite --frames 20 --out DIR

The frames go through :class:`edge.localize.pipeline.Localizer` (the stream
encoder, the exact query and the temporal filter, as ``edge replay`` and
``edge localize`` run them, one onnxruntime thread).  ``DIR/replay.json``
gets, per frame, the best match (pass, frame, route, position, score), the
top five matches and the filtered estimate; ``DIR/encodings.npy`` the
``(frames, E)`` float32 encodings the query saw; and the versions of Python,
NumPy, OpenCV, onnxruntime and edge that produced them.  With
``--descriptors GRAPH`` (a descriptor graph alone: thumbnail in, ``(N, D)``
float32 descriptors out), ``DIR/descriptors.npy`` also gets the descriptors of
the first ``--descriptor-frames`` frames.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path


class RecordingMatcher:
    """A matcher that keeps every query's encoding and answer, and otherwise is ``inner``."""

    def __init__(self, inner) -> None:
        self._inner = inner
        self.queries: list = []

    def query(self, q, *args, **kwargs):
        result = self._inner.query(q, *args, **kwargs)
        self.queries.append((q.copy(), result))
        return result

    def __getattr__(self, name):
        return getattr(self._inner, name)


def _match(m) -> dict:
    return {"pass_id": m.pass_id, "frame_idx": int(m.frame_idx), "route": m.route,
            "position_m": float(m.position_m), "score": float(m.score)}


def versions() -> dict:
    import cv2
    import numpy
    import onnxruntime

    import edge

    return {"machine": platform.machine(), "python": sys.version.split()[0],
            "numpy": numpy.__version__, "opencv": cv2.__version__,
            "onnxruntime": onnxruntime.__version__,
            "edge": getattr(edge, "__version__", "?"), "edge_path": str(Path(edge.__file__).parent)}


def replay_frames(pass_path: Path, model: Path, index: Path, frames: int) -> tuple[dict, object]:
    """The per-frame record and the ``(frames, E)`` encodings of the first ``frames`` frames."""
    import numpy as np

    from edge.localize.pipeline import Localizer
    from edge.passes import open_pass
    from edge.vocab.model import ensure_not_trained_on

    loc = Localizer.from_index(index, model, use_filter=True, query="exact")
    recorder = RecordingMatcher(loc.matcher)
    loc.matcher = recorder
    with open_pass(pass_path) as reader:
        pass_id = str(reader.meta.get("pass_id") or pass_path.stem)
        ensure_not_trained_on(loc.encoder, pass_id)
        n = min(frames, len(reader))
        thumbs = reader.thumbnails(np.arange(n))
        times = reader.times()[:n]
        truth = reader.positions()[:n]
    estimates, seconds = [], []
    for thumb, t in zip(thumbs, times, strict=True):
        t0 = time.perf_counter()
        estimates += loc.push(thumb, float(t))
        seconds.append(time.perf_counter() - t0)
    estimates += loc.flush()
    if len(estimates) != n or len(recorder.queries) != n:
        raise RuntimeError(f"{n} frames gave {len(estimates)} estimates and "
                           f"{len(recorder.queries)} queries")
    estimates.sort(key=lambda e: e.frame)
    rows = []
    for i, (est, (_, res)) in enumerate(zip(estimates, recorder.queries, strict=True)):
        rows.append({"frame": i, "truth_m": float(truth[i]), "best": _match(res.matches[0]),
                     "top5": [_match(m) for m in res.matches[:5]],
                     "filtered": {"route": est.route, "position_m": float(est.position_m)},
                     "seconds": round(seconds[i], 3)})
    encodings = np.stack([q for q, _ in recorder.queries]).astype(np.float32)
    record = {"pass": pass_id, "frames": n, "model": str(model), "index": str(index),
              "versions": versions(), "seconds_per_frame": float(np.mean(seconds)),
              "rows": rows}
    return record, encodings


def describe_frames(pass_path: Path, graph: Path, frames: int):
    """``(frames, N, D)`` float32 descriptors of the first ``frames`` frames by ``graph``."""
    import numpy as np

    from edge.graphs.runtime import make_session
    from edge.passes import open_pass

    session = make_session(graph, threads=1)
    name = session.get_inputs()[0].name
    with open_pass(pass_path) as reader:
        thumbs = reader.thumbnails(np.arange(min(frames, len(reader))))
    return np.stack([session.run(None, {name: np.ascontiguousarray(t[None])})[0] for t in thumbs])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pass", dest="pass_path", type=Path, required=True)
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--index", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--descriptors", type=Path, help="a descriptor graph to run as well")
    parser.add_argument("--descriptor-frames", type=int, default=3)
    args = parser.parse_args(argv)
    import numpy as np

    record, encodings = replay_frames(args.pass_path, args.model, args.index, args.frames)
    args.out.mkdir(parents=True, exist_ok=True)
    np.save(args.out / "encodings.npy", encodings)
    if args.descriptors:
        np.save(args.out / "descriptors.npy",
                describe_frames(args.pass_path, args.descriptors, args.descriptor_frames))
    (args.out / "replay.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"{record['frames']} frames of {record['pass']} on {record['versions']['machine']}: "
          f"{record['seconds_per_frame']:.2f} s a frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
