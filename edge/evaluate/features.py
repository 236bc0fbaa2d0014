"""Stages 1 and 3: descriptor samples for vocabularies, and per-frame encodings of passes.

Descriptors are never kept for whole passes (about 2000 x 136 floats per
frame); instead

- :func:`sample_descriptors` draws one pass's training material of the
  vocabularies with :func:`edge.vocab.train.sample_pass`, exactly as
  ``edge vocab train`` draws it (docs/METHOD.md: frames and descriptors drawn
  with replacement, seeded by the seed and the pass id);
- :func:`encode_pass` describes every frame of one pass once and encodes it
  under every vocabulary it is given with the device's own encoder graphs
  (:func:`edge.graphs.encoders.encoder_model`, the second half of the model
  ``edge graph build`` makes; the fast path's word cells with
  :func:`edge.graphs.cells.cells_model`), so its encodings are the ones
  ``edge index add`` stores.  LW_COLOR's one 144-d descriptor per frame is
  its own encoding (``none``).

Descriptors come from the device's ONNX descriptor graphs by default
(``backend="graph"``, the engine of that name of :mod:`edge.vocab.train`;
``"onnx"`` is accepted as its earlier name), or the NumPy reference
(``backend="reference"``).
Space-time methods need ``WINDOW`` frames around the encoded one; at the
ends of a pass the window is padded exactly as on the device
(:func:`frame_windows`).

The encodings of a space-time method whose device model is a ring model
(ST_GABOR, ST_GAUSS, HOG3D: :mod:`edge.graphs.ring_build`) are described
the way the device describes a stream: the method's two ring halves, each
window position's channel map computed once and kept in an
:class:`edge.graphs.ring.ChannelRing` (:class:`RingDescriber`).  The
descriptor samples of the vocabularies are drawn as ``edge vocab train``
draws them, with the whole-window descriptor graph (random frames share
no maps).  The cache key of every graph-made encoding carries a digest of
the graphs that described it (:func:`graph_key`), so an encoding described
by another graph is never reused as this one's.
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
BACKENDS = ("graph", "reference")


#: How a space-time method's window is filled (``edge evaluate --window-policy``):
#: ``consecutive`` (the method's own window of neighbouring frames, as on the device) or
#: ``still`` (the encoded frame repeated: for sequences whose frames are seconds apart).
WINDOW_POLICIES = ("consecutive", "still")


def window_mode(method: str, policy: str = "consecutive") -> str:
    """The :func:`edge.descriptors.temporal.window_indices` mode of ``method`` under ``policy``."""
    from edge.descriptors import temporal_pad_for
    from edge.descriptors.temporal import STILL
    from edge.errors import ConfigError

    if policy not in WINDOW_POLICIES:
        raise ConfigError(f"--window-policy {policy!r}: choose one of {', '.join(WINDOW_POLICIES)}")
    return STILL if policy == "still" else temporal_pad_for(method)


def _policy_key(policy: str) -> dict:
    """Cache-key part of a window policy (empty for the default, so earlier keys stay)."""
    return {} if policy == "consecutive" else {"windows": policy}


def frame_windows(n_frames: int, window: int, method: str, policy: str = "consecutive") -> np.ndarray:
    """``(n_frames, window)`` frame indices centred on each frame, padded as on the device.

    The padding at the pass's ends is the method's
    (:func:`edge.descriptors.temporal_pad_for`, via
    :func:`edge.descriptors.temporal.window_indices`).
    """
    from edge.descriptors.temporal import window_indices

    mode = window_mode(method, policy)
    return np.stack([window_indices(n_frames, i, window, mode) for i in range(n_frames)])


class Describer:
    """``describer(frames (WINDOW, 117, 208, 3) uint8) -> (N, DIM) float32`` for one method.

    The describer of ``edge vocab train`` (:func:`edge.vocab.train.describer`,
    default parameters): ``backend="graph"`` runs the method's descriptor graph
    in onnxruntime with one thread; ``"reference"`` calls
    ``edge.descriptors.<method>.describe``.
    """

    def __init__(self, method: str, backend: str = "graph", params: tuple = ()) -> None:
        from edge.vocab.train import describer as make_describer

        self.method = method
        self._describe, self.window = make_describer(method, dict(params), engine_of(backend))

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        return self._describe(np.ascontiguousarray(frames))


@lru_cache(maxsize=16)
def describer(method: str, backend: str = "graph", params: tuple = ()) -> Describer:
    """The :class:`Describer` of ``method`` with descriptor ``params`` (``(name, value)``
    pairs; the fast model's grid, :attr:`VocabRef.params`), built once per process."""
    return Describer(method, backend, params)


@lru_cache(maxsize=16)
def _ring_halves(method: str, params: tuple = ()):
    """``(frame, window)`` ModelProtos of ``method``'s ring halves, or None (no ring model)."""
    from edge.descriptors import canonical_method
    from edge.graphs import ring_build

    return ring_build.parts(canonical_method(method), **dict(params))


def uses_ring(method: str, backend: str = "graph") -> bool:
    """Whether ``method``'s encodings are described through the device's ring (graph backend)."""
    return engine_of(backend) == "graph" and method != "random" and _ring_halves(method) is not None


def _descriptor_stage(opset_import, dim: int):
    """``descriptors (N, dim) -> encoding (N, dim)``: the encoder slot of a ring model, left
    as the descriptors (the evaluation encodes them under many vocabularies)."""
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("Identity", ["descriptors"], ["encoding"])], "descriptors",
        [helper.make_tensor_value_info("descriptors", TensorProto.FLOAT, ["N", dim])],
        [helper.make_tensor_value_info("encoding", TensorProto.FLOAT, ["N", dim])])
    return helper.make_model(graph, opset_imports=list(opset_import))


class RingDescriber:
    """The descriptors of a stream's windows, as the device's ring model computes them.

    :func:`edge.graphs.ring_build.ring_model` of ``method``'s two halves
    (``build_frame``, ``build_window`` of ``edge.graphs.desc_<method>``) with
    the descriptors in the encoder's place, run as an
    :class:`edge.graphs.runtime.Encoder` through an
    :class:`edge.graphs.ring.ChannelRing`, the ring of
    :class:`edge.graphs.stream.StreamEncoder`: a window's channel maps are
    named by their frames and each is computed once.  :meth:`stream` gives a
    fresh ring (one per pass); ``ring.encode(indices, frame)`` returns the
    ``(N, D)`` descriptors of the window of frame ``indices``.
    """

    def __init__(self, method: str, params: tuple = ()) -> None:
        from edge.graphs import ring_build
        from edge.graphs.runtime import Encoder, make_session

        halves = _ring_halves(method, params)
        if halves is None:
            from edge.errors import ConfigError

            raise ConfigError(f"descriptor method {method!r} has no ring model; describe it "
                              "with its whole-window graph")
        frame, window = halves
        dim = int(window.graph.output[0].type.tensor_type.shape.dim[-1].dim_value)
        model, ring = ring_build.ring_model(frame, window, _descriptor_stage(window.opset_import, dim))
        session = make_session(model.SerializeToString(), threads=1, warmup=False)
        from edge.descriptors import get_method

        meta = {"method": method, "encoding": "none", "scoring": "none", "dim": dim,
                "window": int(get_method(method).WINDOW), "ring": ring}
        self.method, self.window, self.dim = method, meta["window"], dim
        self.encoder = Encoder(session, meta)

    def stream(self):
        """A fresh :class:`edge.graphs.ring.ChannelRing` over this describer (no maps held)."""
        from edge.graphs.ring import ChannelRing

        return ChannelRing(self.encoder)


@lru_cache(maxsize=16)
def ring_describer(method: str, params: tuple = ()) -> RingDescriber:
    """The :class:`RingDescriber` of ``method`` (descriptor ``params``), built once per process."""
    return RingDescriber(method, params)


@lru_cache(maxsize=32)
def graph_key(method: str, backend: str = "graph", params: tuple = ()) -> dict:
    """Cache-key part naming the graphs that describe ``method``'s encodings.

    ``{"graph": "ring:<digest>"}`` for a ring method (its two halves' graphs),
    ``{"graph": "window:<digest>"}`` for a whole-window graph; the digest is a
    sha256 of the graphs' nodes and weights (``GraphProto`` bytes, not the
    onnx release that wrote them).  Empty for the NumPy reference and RANDOM.
    """
    import hashlib

    if engine_of(backend) != "graph" or method == "random":
        return {}
    halves = _ring_halves(method, params)
    if halves is not None:
        kind, graphs = "ring", list(halves)
    else:
        from edge.graphs.build import descriptor_graph

        kind, graphs = "window", [descriptor_graph(method, **dict(params))]
    digest = hashlib.sha256()
    for g in graphs:
        digest.update(g.graph.SerializeToString())
    return {"graph": f"{kind}:{digest.hexdigest()[:16]}"}


def _describe_all(method: str, thumbs: np.ndarray, frames: np.ndarray,
                  backend: str = "graph", policy: str = "consecutive",
                  params: tuple = ()) -> Iterator[np.ndarray]:
    """The descriptors (with ``params``) of ``frames`` of a pass in order: through the
    device's ring for a ring method (graph backend), else one window at a time."""
    if uses_ring(method, backend):
        rd = ring_describer(method, params) if params else ring_describer(method)
        ring = rd.stream()
        windows = frame_windows(len(thumbs), rd.window, method, policy)
        for i in frames:
            yield ring.encode(windows[i], thumbs.__getitem__)
        return
    describe = describer(method, backend, params) if params else describer(method, backend)
    windows = frame_windows(len(thumbs), describe.window, method, policy)
    for i in frames:
        yield describe(thumbs[windows[i]])


def _thumbnails(info: PassInfo) -> np.ndarray:
    from edge.passes import open_pass

    with open_pass(info.path) as reader:
        return reader.thumbnails()


#: Recipe of the cached samples (bumped when the drawing changes).
SAMPLES_FORMAT = "edge.vocab.train.sample_pass/1"


def engine_of(backend: str) -> str:
    """The descriptor engine of :mod:`edge.vocab.train` for an evaluation ``backend``."""
    from edge.errors import ConfigError

    engines = {"onnx": "graph", "graph": "graph", "reference": "reference"}
    if backend not in engines:
        raise ConfigError(f"unknown descriptor backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    return engines[backend]


def sample_path(out: Path, info: PassInfo, method: str, frames: int, per_frame: int, seed: int,
                backend: str = "graph", policy: str = "consecutive") -> Path:
    """Where :func:`sample_descriptors` keeps its result."""
    k = cache.key(stage="samples", pass_key=info.fingerprint, n=info.n_frames, method=method,
                  frames=frames, per_frame=per_frame, seed=seed, engine=engine_of(backend),
                  recipe=SAMPLES_FORMAT, **_policy_key(policy))
    return Path(out) / "samples" / method / f"{info.pass_id}-{k}.npy"


def sample_descriptors(
    out: Path, info: PassInfo, method: str, frames: int, per_frame: int, seed: int = 0,
    backend: str = "graph", policy: str = "consecutive",
) -> Path:
    """Random training descriptors of one pass: ``(frames * per_frame, DIM) float32``.

    :func:`edge.vocab.train.sample_pass` with the method's own window padding:
    ``frames`` frames drawn with replacement (seeded by ``seed`` and the pass
    id), ``per_frame`` descriptors with replacement from each; zero-norm rows
    are kept here and left out when the vocabulary is fitted
    (:func:`edge.vocab.fit.fit_vocabulary`).  Returns the ``.npy`` path (cached).
    """
    from edge.passes import open_pass
    from edge.vocab.train import sample_pass

    path = sample_path(out, info, method, frames, per_frame, seed, backend, policy)
    if path.is_file():
        return path
    describe = describer(method, backend)
    with open_pass(info.path) as reader:
        data = sample_pass(reader, describe, describe.window, frames, per_frame, seed,
                           show_progress=False, temporal_pad=window_mode(method, policy))
    with atomic_path(path) as tmp:
        np.save(tmp, np.asarray(data, dtype=np.float32))
    return path


#: How encodings are computed (bumped when that changes): the device's encoder graphs.
ENCODER_FORMAT = "edge.graphs.encoders/1"


def encoding_path(out: Path, info: PassInfo, method: str, vocab: VocabRef | None,
                  backend: str = "graph", stride: int = 1, policy: str = "consecutive") -> Path:
    """Where the ``(ceil(N / stride), E) float32`` encodings of a pass under ``vocab`` are kept.

    The key holds the pass, the method, the vocabulary, the encoder recipe and
    the graphs that describe the frames (:func:`graph_key`).
    """
    graph = graph_key(method, backend, () if vocab is None else vocab.params)
    if vocab is None:
        k = cache.key(stage="raw", pass_key=info.fingerprint, n=info.n_frames, method=method,
                      backend=backend, stride=stride, **graph, **_policy_key(policy))
        return Path(out) / "encodings" / method / info.pass_id / f"raw-{k}.npy"
    k = cache.key(stage="enc", pass_key=info.fingerprint, n=info.n_frames, method=method,
                  vocab=vocab.key, backend=backend, stride=stride, encoder=ENCODER_FORMAT,
                  **graph, **_policy_key(policy))
    return Path(out) / "encodings" / method / info.pass_id / f"{vocab.name}-{k}.npy"


def encode_pass(
    out: Path, info: PassInfo, method: str, vocabs: list[VocabRef] | None,
    backend: str = "graph", stride: int = 1, policy: str = "consecutive",
) -> list[Path]:
    """Encode every ``stride``-th frame of a pass under each vocabulary (or raw, ``vocabs=None``).

    Describes each of those frames once (space-time windows still read the
    pass's consecutive frames; a ring method's through the device's ring,
    each channel map once, :class:`RingDescriber`) and runs each vocabulary's encoder graph on
    the descriptors (:func:`encoder_session`); the encodings already on disk
    are skipped.  Returns the ``.npy`` paths in the order of ``vocabs`` (one
    path when raw).
    """
    targets = [None] if vocabs is None else list(vocabs)
    paths = [encoding_path(out, info, method, v, backend, stride, policy) for v in targets]
    todo = [(v, p) for v, p in zip(targets, paths, strict=True) if not p.is_file()]
    if not todo:
        return paths
    rows: dict[str, list[np.ndarray]] = {str(p): [] for _, p in todo}
    thumbs = _thumbnails(info)
    grids: dict[tuple, list] = {}  # descriptor parameters -> the encodings described with them
    for v, p in todo:
        grids.setdefault(() if v is None else v.params, []).append(
            (None if v is None else encoder_session(method, v), p))
    for params, sessions in grids.items():
        for desc in _describe_all(method, thumbs, np.arange(0, info.n_frames, stride), backend,
                                  policy, params):
            desc = np.ascontiguousarray(desc, dtype=np.float32)
            for session, p in sessions:
                if session is None:
                    rows[str(p)].append(desc.reshape(-1))
                else:
                    rows[str(p)].append(session.run(None, {"descriptors": desc})[0])
    for _, p in todo:
        with atomic_path(p) as tmp:
            np.save(tmp, np.stack(rows[str(p)]))
    return paths


@lru_cache(maxsize=8)
def _descriptor_facts(method: str) -> tuple[int, int]:
    """``(opset, descriptor dimension)`` of ``method``'s descriptor graph."""
    from edge.graphs.build import descriptor_graph

    desc = descriptor_graph(method)
    opset = next((o.version for o in desc.opset_import if o.domain in ("", "ai.onnx")), 17)
    out = desc.graph.output[0].type.tensor_type.shape.dim
    return int(opset), int(out[-1].dim_value)


@lru_cache(maxsize=64)
def encoder_session(method: str, vocab: VocabRef):
    """An onnxruntime session of ``vocab``'s encoder stage: ``descriptors (N, D) -> (E,)``.

    HA and VLAD: :func:`edge.graphs.encoders.encoder_model`, the stage that
    :func:`edge.graphs.build.build_model` joins to the descriptor graph of the
    device's model; ``ha_cells``: :func:`edge.graphs.cells.cells_model` over
    the vocabulary's word cells, the stage of the fast model.  One thread.
    """
    from edge.graphs.runtime import make_session

    opset, dim = _descriptor_facts(method)
    if vocab.encoding == "ha_cells":
        from edge.graphs.cells import cells_model

        cells = _word_cells(vocab.path, vocab.cells, vocab.cells_seed, vocab.spill, vocab.samples)
        model = cells_model(cells, opset=opset, prefix="enc/")
    else:
        from edge.graphs.encoders import encoder_model

        model = encoder_model(vocab.encoding, load_words(vocab.path), dim=dim, opset=opset)
    return make_session(model.SerializeToString(), threads=1)
