"""Encode recorded passes through an ONNX graph into the site index.

:func:`index_passes` is what ``edge index add`` runs: it loads the model
(verified against its sha256 manifest), records it in the index, and for
each pass adds its frames (times, ground-truth positions, device profile)
and one encoding per frame (:func:`edge.graphs.stream.encode_pass`, the same
window handling as the live :class:`~edge.graphs.stream.StreamEncoder`).

Crash-atomic and resumable: a pass is encoded in memory first, then its
``passes`` row, frames, encodings and ``indexed_passes`` marker are written
in one transaction (:meth:`~edge.index.store.Index.index_pass`); after a
kill at any moment, running again gives the index a clean run gives.  A
pass already indexed with this model is skipped when its content
fingerprint (:func:`edge.passes.pass_fingerprint`) is the stored one; a
different pass under a known pass_id is refused, or with ``replace=True``
replaces the indexed one.

Encoding can run on the batch engine (:mod:`edge.batch`: local Dask workers
or a cluster, ``engine=``): the workers encode passes (:func:`encode_for_index`)
and send the encodings back; this process alone writes the index, pass by
pass in the order given, so SQLite keeps one writer and the file is the one
a run in one process makes.  A worker must see each pass with the content
this process fingerprinted, and the model with its sha256.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from edge.errors import PassError
from edge.index.store import Index, open_index


@dataclass(frozen=True)
class PassResult:
    """What :func:`index_passes` did with one pass."""

    pass_id: str
    route: str
    frames: int
    status: str  # "indexed", "replaced" or "skipped"
    seconds: float


def model_sha256(model_path: str | Path) -> str:
    """The sha256 of a model, from its manifest (``<model>.onnx.json``)."""
    from edge.graphs.artifact import read_manifest

    return str(read_manifest(model_path)["sha256"])


def register_model(ix: Index, encoder, model_path: str | Path) -> str:
    """Record the loaded ``encoder``'s graph and vocabulary provenance in ``ix``; return its sha256."""
    from edge.graphs.artifact import read_manifest

    manifest = read_manifest(model_path)
    sha = str(manifest["sha256"])
    vocab = encoder.meta.get("vocabulary") or {}
    ix.add_model(
        sha, method=encoder.method, encoding=encoder.encoding, scoring=encoder.scoring,
        dim=encoder.dim, window=encoder.window,
        vocab_k=int(encoder.meta.get("words") or 0) or None,
        vocab_route=vocab.get("route"), vocab_trained_on=vocab.get("trained_on"),
        vocab_sha256=vocab.get("words_sha256"),
        meta={"file": str(model_path), **manifest},
    )
    return sha


def read_pass_for_index(path: str | Path, metres_per_frame: float | None = None,
                        route_length: float | None = None):
    """Open a pass and check it can be indexed; returns ``(reader, positions in metres)``.

    A pass whose ground truth is in frames (``position_unit = "frame"``, an
    imported image sequence) needs ``metres_per_frame`` or ``route_length``
    (:func:`frame_scale`) to turn it into metres; without them it is refused,
    naming the options.
    """
    from edge.passes import open_pass

    reader = open_pass(path)
    if not reader.complete:
        reader.close()
        raise PassError(
            f"pass {path} is incomplete (its recording did not finish); run "
            f"'edge pass recover {path}' first"
        )
    unit = reader.meta.get("position_unit", "m")
    if unit == "frame":
        try:
            scale = frame_scale(reader, metres_per_frame, route_length)
        except Exception:
            reader.close()
            raise
        if scale is not None:
            return reader, reader.positions() * scale
    if unit != "m":
        reader.close()
        raise PassError(
            f"pass {path} has ground truth in {unit!r}, not metres; the index needs "
            "positions in metres: give --metres-per-frame X (the distance between frames) or "
            "--route-length L (metres from its first frame to its last), or re-import it with a "
            "metric ground truth"
        )
    return reader, reader.positions()


def check_scale(metres_per_frame: float | None, route_length: float | None) -> None:
    """:class:`ConfigError` unless each given scale is a positive finite number of metres."""
    import math

    from edge.errors import ConfigError

    for name, value in (("--metres-per-frame", metres_per_frame), ("--route-length", route_length)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} {value}: give a positive number of metres")


def frame_scale(reader, metres_per_frame: float | None = None,
                route_length: float | None = None) -> float | None:
    """Metres per unit of a frame-positioned pass's ground truth (``None`` for a metric pass).

    ``metres_per_frame`` is taken as it is; ``route_length`` (metres) spreads
    the pass's positions so that its last position lies at that length.
    Raises :class:`ConfigError` for a value that is not a positive finite number.
    """
    check_scale(metres_per_frame, route_length)
    if reader.meta.get("position_unit", "m") != "frame":
        return None
    if metres_per_frame is not None:
        return float(metres_per_frame)
    if route_length is not None:
        last = float(reader.positions().max()) if len(reader) else 0.0
        if last <= 0:
            raise PassError(f"pass {reader.path} has no frame past its first; --route-length "
                            "cannot place it")
        return float(route_length) / last
    return None


@lru_cache(maxsize=4)
def _worker_encoder(model_path: str, sha: str, threads: int):
    from edge.errors import ModelError
    from edge.graphs.runtime import load_encoder

    if model_sha256(model_path) != sha:
        raise ModelError(f"model {model_path} on this worker is not the one the index records "
                         f"(sha256 {sha[:12]}): give every worker the same model file")
    return load_encoder(model_path, threads=threads)


def encode_for_index(args: tuple) -> tuple:
    """Batch task: ``(model_path, sha256, pass_path, threads)`` -> ``(encodings (N, E), fingerprint, s)``.

    Encodes one pass with the model (loaded once per worker and checked
    against ``sha256``); the pass's content fingerprint comes back so the
    client can check the worker read the pass it fingerprinted.
    """
    model_path, sha, pass_path, threads = args
    encoder = _worker_encoder(str(model_path), str(sha), int(threads))
    return _encode_one(encoder, pass_path, False, fingerprint=True)


def _encode_one(encoder, pass_path, show_progress: bool, fingerprint: bool = False) -> tuple:
    """``(encodings, fingerprint or None, seconds)`` of one pass, encoded in this process."""
    from edge.graphs.stream import encode_pass
    from edge.passes import open_pass, pass_fingerprint

    reader = open_pass(pass_path)
    with reader:
        t0 = time.monotonic()
        enc = encode_pass(encoder, reader, show_progress=show_progress)
        seconds = time.monotonic() - t0
        return enc, pass_fingerprint(reader) if fingerprint else None, seconds


def _check_same_scale(row: dict, meta: dict, path) -> None:
    """Refuse to skip a frame-positioned pass indexed with another scale than asked for now."""
    import json

    from edge.errors import IndexStoreError

    try:
        before = json.loads(row["meta_json"]).get("positions_from_frames")
    except (TypeError, ValueError):
        before = None
    now = meta.get("positions_from_frames")
    if (before or now) and (before or {}).get("metres_per_frame") != (now or {}).get("metres_per_frame"):
        was = (before or {}).get("metres_per_frame")
        raise IndexStoreError(
            f"pass {path} is indexed with {was} metres per frame, and {now and now['metres_per_frame']} "
            "is asked for now; keep the scale the index has, or index the passes into a new file")


def index_passes(index_path: str | Path, pass_paths: list[str | Path], model_path: str | Path,
                 threads: int = 1, show_progress: bool = True, encoder=None,
                 replace: bool = False, engine=None, metres_per_frame: float | None = None,
                 route_length: float | None = None) -> list[PassResult]:
    """Encode ``pass_paths`` with the model at ``model_path`` into the index file.

    Parameters
    ----------
    index_path : the site's ``.sqlite`` file (created if missing).
    pass_paths : pass directories (``*.pass``).
    model_path : an ``.onnx`` encoder graph with its manifest.
    threads : onnxruntime intra-op threads.
    encoder : an already loaded encoder of ``model_path`` (saves loading it twice).
    replace : a pass whose pass_id is indexed but whose content differs replaces
        the indexed one (all models' encodings of it) instead of being refused.
    engine : an :class:`edge.batch.Engine` whose workers encode the passes
        (default: this process).
    metres_per_frame, route_length : how a pass with ground truth in frames
        gets metres (:func:`frame_scale`); kept in the pass's indexed meta
        (``positions_from_frames``) for ``edge replay``.

    Returns one :class:`PassResult` per pass, in order.
    """
    from functools import partial

    from edge.errors import BatchError
    from edge.graphs.runtime import load_encoder
    from edge.passes import pass_fingerprint
    from edge.progress import progress

    encoder = encoder or load_encoder(model_path, threads=threads)
    remote = engine is not None and engine.client is not None
    results: list[PassResult | None] = [None] * len(pass_paths)
    with open_index(index_path, create=True) as ix:
        ix.check_for_writing()   # a damaged file is refused before anything is written
        sha = register_model(ix, encoder, model_path)
        todo = []   # (position, path, frames, where, fingerprint, frame count)
        items = progress(pass_paths, total=len(pass_paths), desc="checking", unit="pass") \
            if show_progress and len(pass_paths) > 1 and remote else pass_paths
        for n, path in enumerate(items):
            reader, positions = read_pass_for_index(path, metres_per_frame, route_length)
            with reader:
                scale = frame_scale(reader, metres_per_frame, route_length)
                meta = dict(reader.meta)
                pass_id = str(meta.get("pass_id") or Path(path).stem)
                meta["pass_id"] = pass_id
                if scale is not None:
                    meta["positions_from_frames"] = {"metres_per_frame": scale,
                                                     "route_length_m": route_length}
                if not meta.get("route"):
                    raise PassError(f"pass {path} has no route in its metadata; cannot index it")
                fingerprint = pass_fingerprint(reader)
                frames = (meta, reader.times(), reader.wall_times(), positions)
                where = str(Path(path).resolve())
                # refuse or skip before spending the encoding time
                plan = ix.check_pass(*frames, sha, path=where, fingerprint=fingerprint,
                                     replace=replace)
                if plan == "skipped":
                    _check_same_scale(ix.pass_row(pass_id), meta, path)
                    if ix.pass_row(pass_id)["fingerprint"] is None:
                        ix.fill_fingerprint(pass_id, fingerprint)   # migrated from version 1
                    results[n] = PassResult(pass_id, meta["route"], len(reader), "skipped", 0.0)
                    continue
                todo.append((n, path, frames, where, fingerprint, len(reader)))
        if remote:
            encoded = engine.imap(
                "index", encode_for_index, [(str(Path(model_path).resolve()), sha, t[3], 1)
                                             for t in todo],
                [f"{sha[:16]}-{t[4][:16]}" for t in todo], desc="indexing", unit="pass")
        else:
            here = partial(_encode_one, encoder, show_progress=show_progress)
            shown = progress(todo, total=len(todo), desc="indexing", unit="pass") \
                if show_progress and len(todo) > 1 else todo
            encoded = (here(t[1]) for t in shown)
        for (n, path, frames, where, fingerprint, length), (enc, seen, seconds) in zip(
                todo, encoded, strict=True):
            if seen is not None and seen != fingerprint:
                raise BatchError(f"pass {path} has other content where it was encoded "
                                 f"(fingerprint {seen[:12]} against {fingerprint[:12]} here): "
                                 "give every worker the same pass folder")
            meta = frames[0]
            status = ix.index_pass(*frames, sha, enc, path=where, fingerprint=fingerprint,
                                   seconds=seconds, replace=replace)
            results[n] = PassResult(meta["pass_id"], meta["route"], length, status,
                                    seconds if status != "skipped" else 0.0)
    return [r for r in results if r is not None]
