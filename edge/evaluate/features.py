"""Stages 1 and 3: descriptor samples for vocabularies, and per-frame encodings of passes.

Descriptors are never kept for whole passes (about 2000 x 136 floats per
frame); instead

- :func:`sample_descriptors` describes a seeded random choice of frames of one
  pass and keeps a random subset of each frame's descriptors, the training
  material of the vocabularies (METHODS.md: frames and descriptors drawn with
  replacement);
- :func:`encode_pass` describes every frame of one pass once and encodes it
  under every vocabulary it is given, with the NumPy twins of the device's
  ONNX encoders (:mod:`edge.graphs.encoders`: HA histogram of raw counts,
  VLAD with one global L2 normalisation).  LW_COLOR's one 144-d descriptor
  per frame is its own encoding (``none``).

Space-time methods need ``WINDOW`` frames around the encoded one; at the
ends of a pass the first and last frames are repeated.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.evaluate import cache
from edge.evaluate.dataset import PassInfo


@dataclass(frozen=True)
class VocabRef:
    """A trained vocabulary on disk: ``name`` is unique per route and method."""

    name: str
    encoding: str  # "ha" or "vlad"
    path: str  # .npy of (K, D) float32 words
    key: str


def frame_windows(n_frames: int, window: int) -> np.ndarray:
    """``(n_frames, window)`` frame indices centred on each frame, clamped to the pass."""
    half = window // 2
    idx = np.arange(n_frames)[:, None] + np.arange(-half, window - half)[None, :]
    return np.clip(idx, 0, n_frames - 1)


def _describe_all(method: str, thumbs: np.ndarray, frames: np.ndarray) -> Iterator[np.ndarray]:
    from edge.descriptors import get_method

    mod = get_method(method)
    windows = frame_windows(len(thumbs), int(mod.WINDOW))
    for i in frames:
        yield mod.describe(thumbs[windows[i]])


def _thumbnails(info: PassInfo) -> np.ndarray:
    from edge.passes import open_pass

    return open_pass(info.path).thumbnails()


def sample_path(out: Path, info: PassInfo, method: str, frames: int, per_frame: int, seed: int) -> Path:
    """Where :func:`sample_descriptors` keeps its result."""
    k = cache.key(stage="samples", pass_path=info.path, n=info.n_frames, method=method,
                  frames=frames, per_frame=per_frame, seed=seed)
    return Path(out) / "samples" / method / f"{info.pass_id}-{k}.npy"


def sample_descriptors(
    out: Path, info: PassInfo, method: str, frames: int, per_frame: int, seed: int = 0
) -> Path:
    """Random training descriptors of one pass: ``(frames * per_frame, DIM) float32``.

    ``frames`` frames are drawn with replacement (seeded by ``seed`` and the
    pass id), and ``per_frame`` descriptors with replacement from each.
    Returns the ``.npy`` path (cached).
    """
    path = sample_path(out, info, method, frames, per_frame, seed)
    if path.is_file():
        return path
    rng = np.random.default_rng([seed, *info.pass_id.encode()])
    chosen = np.sort(rng.integers(0, info.n_frames, size=frames))
    unique, counts = np.unique(chosen, return_counts=True)
    thumbs = _thumbnails(info)
    rows = []
    for desc, c in zip(_describe_all(method, thumbs, unique), counts, strict=True):
        rows.append(desc[rng.integers(0, len(desc), size=c * per_frame)])
    data = np.concatenate(rows).astype(np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.npy")
    np.save(tmp, data)
    tmp.replace(path)
    return path


def encoding_path(out: Path, info: PassInfo, method: str, vocab: VocabRef | None) -> Path:
    """Where the ``(N, E) float32`` encodings of a pass under ``vocab`` are kept."""
    if vocab is None:
        k = cache.key(stage="raw", pass_path=info.path, n=info.n_frames, method=method)
        return Path(out) / "encodings" / method / info.pass_id / f"raw-{k}.npy"
    k = cache.key(stage="enc", pass_path=info.path, n=info.n_frames, method=method, vocab=vocab.key)
    return Path(out) / "encodings" / method / info.pass_id / f"{vocab.name}-{k}.npy"


def encode_pass(
    out: Path, info: PassInfo, method: str, vocabs: list[VocabRef] | None
) -> list[Path]:
    """Encode every frame of a pass under each vocabulary (or raw, ``vocabs=None``).

    Describes each frame once; the encodings already on disk are skipped.
    Returns the ``.npy`` paths in the order of ``vocabs`` (one path when raw).
    """
    from edge.graphs.encoders import ha_encode, vlad_encode

    targets = [None] if vocabs is None else list(vocabs)
    paths = [encoding_path(out, info, method, v) for v in targets]
    todo = [(v, p) for v, p in zip(targets, paths, strict=True) if not p.is_file()]
    if not todo:
        return paths
    from edge.evaluate.vocabularies import load_words

    words = {v.name: load_words(v.path) for v, _ in todo if v is not None}
    rows: dict[str, list[np.ndarray]] = {str(p): [] for _, p in todo}
    thumbs = _thumbnails(info)
    for desc in _describe_all(method, thumbs, np.arange(info.n_frames)):
        for v, p in todo:
            if v is None:
                enc = desc.reshape(-1)
            elif v.encoding == "ha":
                enc = ha_encode(desc, words[v.name])
            else:
                enc = vlad_encode(desc, words[v.name])
            rows[str(p)].append(np.asarray(enc, dtype=np.float32))
    for _, p in todo:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.tmp.npy")
        np.save(tmp, np.stack(rows[str(p)]))
        tmp.replace(p)
    return paths
