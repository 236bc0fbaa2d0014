"""Vocabulary training: k-means on descriptors sampled from a route's training passes.

Sampling follows the reference (docs/METHOD.md, "Vocabularies and encodings"): per
pass, ``frames_per_pass`` random frames (with replacement), and from each
drawn frame ``descriptors_per_frame`` random descriptors (with replacement).
A frame drawn twice is described once and sampled twice.  Frames of a
space-time method are described with their window, edge frames replicated
(:func:`edge.descriptors.temporal.window_indices`, the method's padding
rule, :func:`edge.descriptors.temporal_pad_for`).  The samples then go to
:func:`edge.vocab.fit.fit_vocabulary`, the one k-means step that the
evaluation uses too: zero-norm descriptors (flat patches) left out, as the
encoders leave them out, and scikit-learn's ``KMeans`` (Lloyd, one run, 20
iterations, fixed seed; or ``MiniBatchKMeans`` for large K).  Initialisation defaults to ``"random"``:
K distinct samples drawn at random, VLFeat ``vl_kmeans``' default
(``RANDSEL``); ``"k-means++"`` is available but costs far more than the
iterations for large K (about 14 s for K = 400 on 40,000 x 136 samples on one
core, against 4 s for 20 Lloyd iterations).  k-means runs with ``threads``
BLAS/OpenMP threads (default 1): on a shared machine, oversubscribed OpenMP
threads made the same fit about 20 times slower.

Each pass's draws use their own generator seeded by ``(seed, crc32(pass_id))``,
so a pass's samples do not depend on which other passes are trained with it,
nor on where they are drawn: with ``engine=`` (an :class:`edge.batch.Engine`
of local Dask workers or a cluster) each pass is sampled on a worker
(:func:`sample_task`) and the k-means runs here on the same samples.
Build-time only: needs scikit-learn.
"""

from __future__ import annotations

import hashlib
import zlib
from pathlib import Path

import numpy as np

from edge.descriptors.temporal import window_indices
from edge.errors import ConfigError, PassError
from edge.progress import progress
from edge.vocab.fit import ALGORITHMS, INITS, fit_vocabulary
from edge.vocab.model import Vocabulary

ENGINES = ("reference", "graph")


def _open(p):
    if hasattr(p, "thumbnails") and hasattr(p, "meta"):
        return p
    from edge.passes import open_pass

    return open_pass(p)


def describer(method: str, params: dict, engine: str = "reference"):
    """A function ``frames (WINDOW, 117, 208, 3) uint8 -> (N, D) float32`` and its ``WINDOW``.

    ``engine="reference"`` uses ``edge.descriptors.<method>.describe``;
    ``"graph"`` runs ``edge.graphs.desc_<method>`` with onnxruntime.
    """
    from edge.descriptors import check_params, get_method

    if engine not in ENGINES:
        raise ConfigError(f"unknown descriptor engine {engine!r}; choose one of {', '.join(ENGINES)}")
    params = check_params(method, params)
    if engine == "reference":
        module = get_method(method)
        return (lambda frames: module.describe(frames, **params)), int(module.WINDOW)
    from edge.graphs.build import descriptor_graph
    from edge.graphs.runtime import make_session

    model = descriptor_graph(method, **params)
    session = make_session(model.SerializeToString(), threads=1)
    window = int(model.graph.input[0].type.tensor_type.shape.dim[0].dim_value)
    return (lambda frames: session.run(["descriptors"], {"frames": frames})[0]), window


def sample_task(args: tuple) -> np.ndarray:
    """Batch task: ``(pass_path, method, params, engine, frames, per_frame, seed, pad)`` ->
    ``(samples, window)``.

    :func:`sample_pass` of one pass with the method's describer (built once
    per worker).
    """
    import json

    from edge.passes import open_pass

    path, method, params, engine, frames, per_frame, seed, pad = args
    describe, window = _cached_describer(method, json.dumps(params, sort_keys=True), engine)
    with open_pass(path) as reader:
        return sample_pass(reader, describe, window, frames, per_frame, seed,
                           show_progress=False, temporal_pad=pad), window


_DESCRIBERS: dict = {}


def _cached_describer(method: str, params_json: str, engine: str):
    import json

    key = (method, params_json, engine)
    if key not in _DESCRIBERS:
        _DESCRIBERS[key] = describer(method, json.loads(params_json), engine)
    return _DESCRIBERS[key]


def sample_pass(reader, describe, window: int, frames_per_pass: int, descriptors_per_frame: int,
                seed: int, show_progress: bool = True, chunk: int = 64,
                temporal_pad: str = "replicate") -> np.ndarray:
    """Descriptors sampled from one pass: ``(frames_per_pass * descriptors_per_frame, D) float32``
    before zero-norm rows are dropped."""
    n = len(reader)
    pass_id = str(reader.meta.get("pass_id"))
    if n == 0:
        raise PassError(f"pass {pass_id} has no frames; it cannot train a vocabulary")
    rng = np.random.default_rng([int(seed), zlib.crc32(pass_id.encode())])
    drawn = rng.integers(0, n, size=frames_per_pass)
    frames, counts = np.unique(drawn, return_counts=True)
    out = []
    starts = range(0, len(frames), chunk)
    if show_progress:
        starts = progress(starts, total=len(starts), desc=f"describing {pass_id}", unit="chunk")
    for start in starts:
        centres = frames[start : start + chunk]
        windows = [window_indices(n, int(c), window, temporal_pad) for c in centres]
        lo = min(int(w.min()) for w in windows)
        hi = max(int(w.max()) for w in windows)
        thumbs = reader.thumbnails(np.arange(lo, hi + 1))
        for w, times in zip(windows, counts[start : start + chunk], strict=True):
            d = np.asarray(describe(thumbs[w - lo]), np.float32)
            out.append(d[rng.integers(0, len(d), size=int(times) * descriptors_per_frame)])
    return np.concatenate(out)


def train_vocabulary(passes, method: str, k: int, seed: int = 0, frames_per_pass: int = 800,
                     descriptors_per_frame: int = 200, params: dict | None = None,
                     max_iter: int = 20, algorithm: str = "kmeans", engine: str = "reference",
                     init: str = "random", threads: int | None = 1,
                     show_progress: bool = True, batch=None) -> Vocabulary:
    """Train one route's vocabulary.

    Parameters
    ----------
    passes : pass directories or readers (``edge.passes.open_pass``), all of one route.
    method : descriptor method name.
    k : number of words.
    seed : seed of the sampling and of k-means.
    frames_per_pass, descriptors_per_frame : the sampling (reference: 800 x 200).
    params : descriptor parameters (``describe(**params)``).
    max_iter : k-means iterations (reference: 20).
    algorithm : ``"kmeans"`` or ``"minibatch"``.
    engine : compute descriptors with the ``"reference"`` describe or the ``"graph"``.
    init : k-means initialisation, ``"random"`` (VLFeat's default) or ``"k-means++"``.
    threads : BLAS/OpenMP threads of the k-means fit (None: the libraries' default).
    batch : an :class:`edge.batch.Engine` whose workers sample the passes (they
        must see the pass folders); the k-means runs in this process.

    Returns
    -------
    :class:`Vocabulary` with words ``(k, D)`` and the pass ids it was trained on.
    """
    from edge.descriptors import canonical_method, check_params, temporal_pad_for

    method = canonical_method(method)
    pad = temporal_pad_for(method)
    params = check_params(method, params)
    for name, value in (("k", k), ("frames_per_pass", frames_per_pass),
                        ("descriptors_per_frame", descriptors_per_frame), ("max_iter", max_iter)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"unknown k-means algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    if init not in INITS:
        raise ConfigError(f"unknown k-means initialisation {init!r}; choose one of {', '.join(INITS)}")
    readers = [_open(p) for p in passes]
    if not readers:
        raise ConfigError("no passes given to train a vocabulary from")
    ids = [str(r.meta.get("pass_id")) for r in readers]
    routes = sorted({str(r.meta.get("route")) for r in readers})
    if len(routes) != 1:
        raise ConfigError(f"a vocabulary belongs to one route, but the passes are of routes {routes}; "
                          "train one vocabulary per route")
    if len(set(ids)) != len(ids):
        raise ConfigError(f"pass ids repeat among the training passes: {ids}")
    for r, pid in zip(readers, ids, strict=True):
        if not r.meta.get("complete", False):
            raise PassError(f"pass {pid} is incomplete; finish or recover it ('edge pass recover') first")
    if batch is not None and batch.client is not None:
        items = [(str(Path(r.path).resolve()), method, params, engine, int(frames_per_pass),
                  int(descriptors_per_frame), int(seed), pad) for r in readers]
        keys = [f"{pid}-{hashlib.sha1(repr(it).encode()).hexdigest()[:16]}"
                for pid, it in zip(ids, items, strict=True)]
        drawn = batch.map("vocab-samples", sample_task, items, keys, [frames_per_pass] * len(items),
                          "describing", "pass")
        samples = {pid: d for pid, (d, _) in zip(ids, drawn, strict=True)}
        window = drawn[0][1]
    else:
        describe, window = describer(method, params, engine)
        samples = {pid: sample_pass(r, describe, window, frames_per_pass, descriptors_per_frame,
                                    seed, show_progress, temporal_pad=pad)
                   for r, pid in zip(readers, ids, strict=True)}
    return fit_vocabulary(
        samples, method, int(k), int(seed), routes[0], params=params, max_iter=int(max_iter),
        algorithm=algorithm, init=init, threads=threads,
        sampling={"frames_per_pass": int(frames_per_pass),
                  "descriptors_per_frame": int(descriptors_per_frame),
                  "with_replacement": True, "engine": engine, "window": window,
                  "temporal_pad": pad},
    )
