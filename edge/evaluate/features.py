"""Stages 1 and 3: descriptor samples for vocabularies, and per-frame encodings of passes.

Descriptors are never kept for whole passes (about 2000 x 136 floats per
frame); instead

- :func:`sample_descriptors` describes a seeded random choice of frames of one
  pass and keeps a random subset of each frame's descriptors, the training
  material of the vocabularies (docs/METHOD.md: frames and descriptors drawn with
  replacement);
- :func:`encode_pass` describes every frame of one pass once and encodes it
  under every vocabulary it is given (:class:`edge.evaluate.encode.MultiEncoder`,
  the device's encoder definitions: HA histogram of raw counts, VLAD with one
  global L2 normalisation).  LW_COLOR's one 144-d descriptor
  per frame is its own encoding (``none``).

Descriptors come from the device's ONNX descriptor graphs by default
(:class:`Describer`; the NumPy reference with ``backend="reference"``).
Space-time methods need ``WINDOW`` frames around the encoded one; at the
ends of a pass the window is padded exactly as on the device
(:func:`frame_windows`).
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path

import numpy as np

from edge.atomic import atomic_path
from edge.evaluate import cache
from edge.evaluate.dataset import PassInfo
from edge.evaluate.vocabularies import VocabRef, load_words


@lru_cache(maxsize=64)
def _word_cells(path: str, cells: int, seed: int, spill: float = 0.0, samples: tuple = ()):
    from edge.vocab.cells import word_cells
    from edge.vocab.model import Vocabulary

    descriptors = (np.concatenate([np.load(p) for p in samples]).astype(np.float32)
                   if samples and spill else None)
    return word_cells(Vocabulary.load(path), cells=cells, seed=seed, spill=spill,
                      descriptors=descriptors)


#: How descriptors are computed: the device's ONNX graphs (``edge.graphs.desc_<name>``,
#: equal to the reference within float tolerance and 5-30x faster) or the NumPy reference.
BACKENDS = ("onnx", "reference")


def frame_windows(n_frames: int, window: int, method: str) -> np.ndarray:
    """``(n_frames, window)`` frame indices centred on each frame, padded as on the device.

    The padding at the pass's ends is the method's
    (:func:`edge.graphs.build.temporal_pad_for`, via
    :func:`edge.descriptors.temporal.window_indices`).
    """
    from edge.descriptors.temporal import window_indices
    from edge.graphs.build import temporal_pad_for

    mode = temporal_pad_for(method)
    return np.stack([window_indices(n_frames, i, window, mode) for i in range(n_frames)])


class Describer:
    """``describer(frames (WINDOW, 117, 208, 3) uint8) -> (N, DIM) float32`` for one method.

    ``backend="onnx"`` runs the method's descriptor graph in onnxruntime with
    one thread; ``"reference"`` calls ``edge.descriptors.<method>.describe``.
    """

    def __init__(self, method: str, backend: str = "onnx") -> None:
        from edge.descriptors import get_method
        from edge.errors import ConfigError

        if backend not in BACKENDS:
            raise ConfigError(f"unknown descriptor backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        self.method = method
        self.module = get_method(method)
        self.window = int(self.module.WINDOW)
        self._session = None
        if backend == "onnx":
            from edge.graphs.build import descriptor_graph
            from edge.graphs.runtime import make_session

            self._session = make_session(descriptor_graph(method).SerializeToString(), threads=1)
            self._input = self._session.get_inputs()[0].name

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        if self._session is None:
            return self.module.describe(frames)
        return self._session.run(None, {self._input: np.ascontiguousarray(frames)})[0]


@lru_cache(maxsize=8)
def describer(method: str, backend: str = "onnx") -> Describer:
    """The :class:`Describer` of ``method``, built once per process (graph building costs)."""
    return Describer(method, backend)


def _describe_all(method: str, thumbs: np.ndarray, frames: np.ndarray,
                  backend: str = "onnx") -> Iterator[np.ndarray]:
    describe = describer(method, backend)
    windows = frame_windows(len(thumbs), describe.window, method)
    for i in frames:
        yield describe(thumbs[windows[i]])


def _thumbnails(info: PassInfo) -> np.ndarray:
    from edge.passes import open_pass

    return open_pass(info.path).thumbnails()


def sample_path(out: Path, info: PassInfo, method: str, frames: int, per_frame: int, seed: int,
                backend: str = "onnx") -> Path:
    """Where :func:`sample_descriptors` keeps its result."""
    k = cache.key(stage="samples", pass_key=info.fingerprint, n=info.n_frames, method=method,
                  frames=frames, per_frame=per_frame, seed=seed, backend=backend)
    return Path(out) / "samples" / method / f"{info.pass_id}-{k}.npy"


def sample_descriptors(
    out: Path, info: PassInfo, method: str, frames: int, per_frame: int, seed: int = 0,
    backend: str = "onnx",
) -> Path:
    """Random training descriptors of one pass: ``(frames * per_frame, DIM) float32``.

    ``frames`` frames are drawn with replacement (seeded by ``seed`` and the
    pass id), and ``per_frame`` descriptors with replacement from each.
    Returns the ``.npy`` path (cached).
    """
    path = sample_path(out, info, method, frames, per_frame, seed, backend)
    if path.is_file():
        return path
    rng = np.random.default_rng([seed, *info.pass_id.encode()])
    chosen = np.sort(rng.integers(0, info.n_frames, size=frames))
    unique, counts = np.unique(chosen, return_counts=True)
    thumbs = _thumbnails(info)
    rows = []
    for desc, c in zip(_describe_all(method, thumbs, unique, backend), counts, strict=True):
        rows.append(desc[rng.integers(0, len(desc), size=c * per_frame)])
    data = np.concatenate(rows).astype(np.float32)
    with atomic_path(path) as tmp:
        np.save(tmp, data)
    return path


def encoding_path(out: Path, info: PassInfo, method: str, vocab: VocabRef | None,
                  backend: str = "onnx", stride: int = 1) -> Path:
    """Where the ``(ceil(N / stride), E) float32`` encodings of a pass under ``vocab`` are kept."""
    if vocab is None:
        k = cache.key(stage="raw", pass_key=info.fingerprint, n=info.n_frames, method=method,
                      backend=backend, stride=stride)
        return Path(out) / "encodings" / method / info.pass_id / f"raw-{k}.npy"
    k = cache.key(stage="enc", pass_key=info.fingerprint, n=info.n_frames, method=method,
                  vocab=vocab.key, backend=backend, stride=stride)
    return Path(out) / "encodings" / method / info.pass_id / f"{vocab.name}-{k}.npy"


def encode_pass(
    out: Path, info: PassInfo, method: str, vocabs: list[VocabRef] | None,
    backend: str = "onnx", stride: int = 1,
) -> list[Path]:
    """Encode every ``stride``-th frame of a pass under each vocabulary (or raw, ``vocabs=None``).

    Describes each of those frames once (space-time windows still read the
    pass's consecutive frames); the encodings already on disk are skipped.
    Returns the ``.npy`` paths in the order of ``vocabs`` (one path when raw).
    """
    from edge.evaluate.encode import MultiEncoder

    targets = [None] if vocabs is None else list(vocabs)
    paths = [encoding_path(out, info, method, v, backend, stride) for v in targets]
    todo = [(v, p) for v, p in zip(targets, paths, strict=True) if not p.is_file()]
    if not todo:
        return paths
    coded = [(v, p) for v, p in todo if v is not None and v.encoding != "ha_cells"]
    celled = [(_word_cells(v.path, v.cells, v.cells_seed, v.spill, v.samples), p) for v, p in todo
              if v is not None and v.encoding == "ha_cells"]
    encoder = MultiEncoder([(v.encoding, load_words(v.path)) for v, _ in coded])
    rows: dict[str, list[np.ndarray]] = {str(p): [] for _, p in todo}
    thumbs = _thumbnails(info)
    for desc in _describe_all(method, thumbs, np.arange(0, info.n_frames, stride), backend):
        if coded:
            for (_, p), enc in zip(coded, encoder(desc), strict=True):
                rows[str(p)].append(enc)
        for cells, p in celled:
            rows[str(p)].append(cells.encode(desc))
        if len(coded) + len(celled) < len(todo):
            rows[str(next(p for v, p in todo if v is None))].append(
                np.asarray(desc, dtype=np.float32).reshape(-1))
    for _, p in todo:
        with atomic_path(p) as tmp:
            np.save(tmp, np.stack(rows[str(p)]))
    return paths
