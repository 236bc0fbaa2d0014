"""The on-device runtime: onnxruntime sessions and the frame encoder.

Imports only NumPy, onnxruntime and the standard library (plus edge's own
stdlib/NumPy modules), so it runs on a device without ``onnx``.

- :func:`make_session` is the one factory of every onnxruntime session in
  edge: CPU provider, ``threads`` intra-op threads, one inter-op thread,
  no busy-wait spinning by default (the device's cores are shared with
  capture), and one warm-up run at load so the first real frame is not slow.
- :func:`load_encoder` verifies a model artifact (sha256 manifest, no external
  data, no custom operators: :mod:`edge.graphs.artifact`) and wraps it as an
  :class:`Encoder`.
- :class:`StreamEncoder`, :func:`encode_frames` and :func:`encode_pass` (from
  :mod:`edge.graphs.stream`) turn streams and passes into one encoding per frame.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from edge.errors import InputDataError, ModelError
from edge.frames import THUMB_SHAPE
from edge.graphs.artifact import read_verified

#: ``optimisation`` names -> onnxruntime GraphOptimizationLevel attribute names.
OPTIMISATION_LEVELS = {
    "disable": "ORT_DISABLE_ALL",
    "basic": "ORT_ENABLE_BASIC",
    "extended": "ORT_ENABLE_EXTENDED",
    "all": "ORT_ENABLE_ALL",
}
_DTYPES = {
    "tensor(float)": np.float32,
    "tensor(uint8)": np.uint8,
    "tensor(int64)": np.int64,
    "tensor(int32)": np.int32,
    "tensor(double)": np.float64,
    "tensor(bool)": np.bool_,
}


def make_session(path_or_bytes, threads: int = 1, optimisation: str = "all", warmup: bool = True,
                 spinning: bool = False):
    """Create an onnxruntime ``InferenceSession`` the way edge always does.

    Parameters
    ----------
    path_or_bytes : a model path or the serialised model bytes.
    threads : intra-op threads (>= 1).
    optimisation : ``"disable"``, ``"basic"``, ``"extended"`` or ``"all"``.
    warmup : run the model once on zero inputs (symbolic dimensions set to 1).
    spinning : let idle worker threads busy-wait (lower latency, burns CPU).

    Raises ModelError (naming the model) when onnxruntime cannot load it.
    """
    import onnxruntime as ort

    from edge.errors import ConfigError

    if int(threads) < 1:
        raise ConfigError(f"threads must be at least 1, got {threads}")
    if optimisation not in OPTIMISATION_LEVELS:
        raise ConfigError(
            f"unknown optimisation level {optimisation!r}; choose one of {', '.join(OPTIMISATION_LEVELS)}"
        )
    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = getattr(ort.GraphOptimizationLevel, OPTIMISATION_LEVELS[optimisation])
    so.log_severity_level = 3
    if not spinning:
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    source = path_or_bytes if isinstance(path_or_bytes, bytes | bytearray) else str(path_or_bytes)
    name = "<model bytes>" if isinstance(source, bytes | bytearray) else source
    try:
        session = ort.InferenceSession(source, so, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise ModelError(f"onnxruntime cannot load model {name}: {exc}") from None
    if warmup and session.get_inputs():  # a ring model's inputs all have defaults: its Encoder warms it
        feeds = {}
        for arg in session.get_inputs():
            shape = [d if isinstance(d, int) and d > 0 else 1 for d in arg.shape]
            feeds[arg.name] = np.zeros(shape, dtype=_DTYPES.get(arg.type, np.float32))
        session.run(None, feeds)
    return session


def _parse_meta(raw: dict, name: str) -> dict:
    if "edge.method" not in raw:
        raise ModelError(
            f"{name} is not an edge encoder graph (no 'edge.method' metadata); build it with "
            "'edge graph build'"
        )
    try:
        return {
            "format": raw.get("edge.format"),
            "method": raw["edge.method"],
            "encoding": raw["edge.encoding"],
            "scoring": raw["edge.scoring"],
            "window": int(raw["edge.window"]),
            "dim": int(raw["edge.dim"]),
            "descriptor_dim": int(raw["edge.descriptor_dim"]),
            "words": int(raw.get("edge.words", "0")),
            "params": json.loads(raw.get("edge.params", "{}")),
            "vocabulary": json.loads(raw.get("edge.vocabulary", "null")),
            "count_zero": raw.get("edge.count_zero", "false") == "true",
            "temporal_pad": raw.get("edge.temporal_pad", "replicate"),
            "software_version": raw.get("edge.software_version"),
            "ring": json.loads(raw["edge.ring"]) if "edge.ring" in raw else None,
        }
    except (KeyError, ValueError) as exc:
        raise ModelError(f"{name} has incomplete or malformed edge metadata ({exc}); rebuild it") from None


class Encoder:
    """A loaded frames-to-encoding graph.

    Attributes
    ----------
    meta : dict of the graph's edge metadata (method, encoding, scoring,
        window, dim, descriptor_dim, words, params, vocabulary provenance, ...).
    path : the model file, or None when made from bytes.

    A *ring* model (``meta["ring"]`` not None, :mod:`edge.graphs.ring_build`)
    has two halves: :meth:`channels` (one window position's channel map) and
    :meth:`encode_ring` (the encoding from a ring of maps); :meth:`encode` of a
    whole window runs both, and :class:`edge.graphs.stream.StreamEncoder`
    keeps the ring so that each frame's maps are computed once.
    """

    def __init__(self, session, meta: dict, path: Path | None = None) -> None:
        self.session = session
        self.meta = meta
        self.path = path
        self.ring = meta.get("ring")
        self._input = "frames" if self.ring else session.get_inputs()[0].name
        self._shape = (self.window, *THUMB_SHAPE)

    method = property(lambda self: self.meta["method"], doc="descriptor method name")
    encoding = property(lambda self: self.meta["encoding"], doc='"ha", "vlad" or "none"')
    scoring = property(lambda self: self.meta["scoring"], doc='"chi2", "hellinger" or "euclidean"')
    window = property(lambda self: self.meta["window"], doc="frames per encoding (centre one encoded)")
    dim = property(lambda self: self.meta["dim"], doc="encoding length E")
    vocabulary = property(lambda self: self.meta["vocabulary"], doc="vocabulary provenance or None")
    temporal_pad = property(lambda self: self.meta["temporal_pad"],
                            doc='window filling at stream ends: "replicate" or "symmetric"')

    def encode(self, frames: np.ndarray) -> np.ndarray:
        """Encode the centre frame of ``frames``.

        Parameters
        ----------
        frames : ``(WINDOW, 117, 208, 3) uint8`` RGB thumbnails (for a window
            of 1 a single ``(117, 208, 3)`` thumbnail is accepted too).

        Returns
        -------
        ``(E,) float32`` encoding (E = :attr:`dim`).
        """
        frames = np.asarray(frames)
        if self.window == 1 and frames.shape == THUMB_SHAPE:
            frames = frames[None]
        if frames.shape != self._shape or frames.dtype != np.uint8:
            raise InputDataError(
                f"{self.method} encoder takes frames of shape {self._shape} uint8, got "
                f"{frames.shape} {frames.dtype}; make thumbnails with edge.frames.to_thumbnail"
            )
        if self.ring:
            from edge.graphs.ring import ChannelRing

            return ChannelRing(self).encode(range(self.window), lambda i: frames[i])
        return self.session.run(None, {self._input: np.ascontiguousarray(frames)})[0]

    def channels(self, frames: np.ndarray) -> np.ndarray:
        """A ring model's per-frame half: ``(F, 117, 208, 3) uint8`` -> ``(C, h, w) float32``.

        ``F = ring["span"]`` consecutive window frames ``j .. j + F - 1`` give the
        channel map of window position ``j`` (:mod:`edge.graphs.ring_build`).
        """
        return self.session.run(["channels"], {"frames": np.ascontiguousarray(frames)})[0]

    def encode_ring(self, ring: np.ndarray, slots: np.ndarray) -> np.ndarray:
        """A ring model's window half: ``ring (S, C, h, w)``, one-hot ``slots (R, S)`` -> ``(E,)``."""
        return self.session.run(["encoding"], {"ring": ring, "slots": slots})[0]

    def warm(self) -> None:
        """Run a ring model's two halves once on zeros (the first real frame is not slow)."""
        if self.ring:
            self.encode(np.zeros(self._shape, np.uint8))

    def __repr__(self) -> str:
        return (f"Encoder({self.method}/{self.encoding}, window={self.window}, dim={self.dim}, "
                f"scoring={self.scoring})")


def load_encoder(path, threads: int = 1, optimisation: str = "all", warmup: bool = True) -> Encoder:
    """Verify and load the model artifact at ``path`` (and ``path.json``).

    Raises ModelError naming the file when the manifest is missing, the hash
    differs, the model carries external data or custom operators, or its
    metadata differs from the manifest's or is not an edge encoder's.
    """
    path = Path(path)
    data, manifest = read_verified(path)
    session = make_session(data, threads=threads, optimisation=optimisation, warmup=warmup)
    raw = dict(session.get_modelmeta().custom_metadata_map)
    if raw != manifest.get("metadata"):
        raise ModelError(f"{path}: the model's metadata differs from its manifest's; rebuild it")
    meta = _parse_meta(raw, str(path))
    names = [o.name for o in session.get_outputs()]
    want = ["channels", "encoding"] if meta["ring"] else ["encoding"]
    if names != want:
        raise ModelError(f"{path}: an encoder{' ring' if meta['ring'] else ''} has outputs "
                         f"{want}, found {names}; rebuild it with 'edge graph build'")
    encoder = Encoder(session, meta, path)
    if warmup:
        encoder.warm()
    return encoder


def __getattr__(name: str):
    # The stream helpers live in edge.graphs.stream; they are reachable from here too.
    if name in ("StreamEncoder", "encode_frames", "encode_pass", "window_indices"):
        from edge.graphs import stream

        return getattr(stream, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
