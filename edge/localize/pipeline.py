"""The live localization pipeline: thumbnail -> encoding -> query -> filter -> estimate.

One :class:`Localizer` serves ``edge localize`` (a camera) and ``edge replay``
(a recorded pass) alike, so a replay measures exactly what the device does:

1. :class:`edge.graphs.stream.StreamEncoder` turns each pushed thumbnail into
   an encoding (a method with a temporal window answers a few frames late);
2. :class:`edge.index.query.Matcher` scores it against the index (a matcher
   with a ``plan``, :class:`edge.index.windowed.WindowedMatcher`, is asked
   which rows to score given the filter, and scores only the filter's window
   between full searches);
3. :class:`edge.localize.filter.GridFilter` (unless switched off, which
   reproduces the paper's single-frame protocol: the estimate is the best
   match's position) folds it into the belief along the routes.

Each frame gives one :class:`Estimate`; ``latency_s`` is the wall time from
``push`` of that frame to its estimate (``perf_counter`` seconds).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from edge.errors import IndexStoreError
from edge.index.query import Matcher
from edge.localize.filter import FilterConfig, GridFilter

#: The weight on rows of grown passes against surveyed ones (docs/SITE.md): the filter's
#: likelihoods, and the single-frame query's scores (a shift of ``log(w) / sharpness`` of
#: the spread, with the query's own sharpness :data:`SINGLE_FRAME_SHARPNESS`).
GROWN_WEIGHT = 0.8
SINGLE_FRAME_SHARPNESS = 8.0


@dataclass(frozen=True)
class Estimate:
    """Where the wearer is after one frame.

    Attributes
    ----------
    frame : frame number in the stream, from 0.
    t_mono : the frame's capture time, CLOCK_MONOTONIC seconds.
    route, position_m : the estimate (filtered, or the best match without a filter).
    uncertainty_m : RMS spread of the filter's belief, metres (``None`` without a filter).
    converged : whether the filter's belief is concentrated (``None`` without a filter).
    confidence : 0..1, the single-frame query's confidence.
    match_route, match_position_m, score : the best database match of this frame alone.
    latency_s : seconds from the frame's arrival to this estimate.
    speed_mps : the filter's walking speed estimate, m/s (``None`` without a filter).
    """

    frame: int
    t_mono: float
    route: str
    position_m: float
    uncertainty_m: float | None
    converged: bool | None
    confidence: float
    match_route: str
    match_position_m: float
    score: float
    latency_s: float
    speed_mps: float | None = None

    def to_json(self) -> str:
        """One JSON line (no trailing newline); floats rounded for reading."""
        d = asdict(self)
        for key in ("position_m", "match_position_m", "uncertainty_m", "speed_mps"):
            if d[key] is not None:
                d[key] = round(d[key], 3)
        d["confidence"] = round(d["confidence"], 4)
        d["score"] = round(d["score"], 6)
        d["latency_s"] = round(d["latency_s"], 4)
        d["t_mono"] = round(d["t_mono"], 6)
        return json.dumps(d, separators=(",", ":"))


def projection_cache_path(index_path: str | Path, model_sha256: str,
                          route: str | None = None) -> Path:
    """Where the fast queries keep the projection of ``index_path``'s rows of one model:
    ``<index>.<sha12>[.<route>].projection.npz`` beside the index."""
    index_path = Path(index_path)
    part = f".{route}" if route else ""
    return index_path.with_name(f"{index_path.name}.{model_sha256[:12]}{part}.projection.npz")


class Localizer:
    """Localize a stream of thumbnails against an index.

    Parameters
    ----------
    encoder : an :class:`edge.graphs.runtime.Encoder` (the index's model).
    matcher : a :class:`Matcher` over that model's encodings.
    use_filter : fold frames into a :class:`GridFilter` (``False``: the paper's protocol).
    filter_config : :class:`FilterConfig` of the filter.
    route : restrict queries to one route (``None``: which route am I on?).
    k : matches kept per query.
    row_weights : ``(N,)`` each row's weight in (0, 1] (``None``: all 1): on the filter's
        likelihoods, and on the single-frame answer among the ``k`` best matches.
    """

    def __init__(self, encoder, matcher: Matcher, use_filter: bool = True,
                 filter_config: FilterConfig | None = None, route: str | None = None,
                 k: int = 5, row_weights: np.ndarray | None = None) -> None:
        from edge.graphs.stream import StreamEncoder

        self.encoder = encoder
        self.matcher = matcher
        self.route = route
        self.k = k
        self.stream = StreamEncoder(encoder)
        self.filter = GridFilter(matcher.db.routes, matcher.db.positions, filter_config,
                                 row_weights=row_weights) if use_filter else None
        # a grown row answers a single-frame query only by a margin (docs/SITE.md)
        self._log_weights = None if row_weights is None or np.all(np.asarray(row_weights) == 1) \
            else np.log(np.asarray(row_weights, np.float64))
        self._times: dict[int, tuple[float, float, float | None]] = {}
        self._pushed = 0
        self._last_t: float | None = None

    @classmethod
    def from_index(cls, index_path: str | Path, model, route: str | None = None,
                   use_filter: bool = True, filter_config: FilterConfig | None = None,
                   exclude_passes: tuple | list = (), threads: int = 1, k: int = 5,
                   query: str = "exact", query_options: dict | None = None,
                   sidecar: bool = True,
                   grown_weight: float | None = GROWN_WEIGHT) -> Localizer:
        """Load the encoder ``model`` (a path, or a loaded encoder with ``.path``) and the index.

        ``query`` names the matcher (:func:`edge.index.choose.make_matcher`):
        ``"exact"`` (:class:`Matcher`, every row scored exactly), ``"projected"``
        (:class:`edge.index.fast.ProjectedMatcher`) or ``"windowed"``
        (:class:`edge.index.windowed.WindowedMatcher`, needs ``use_filter``); the
        last two serve HA (chi2) and VLAD (Hellinger, :mod:`edge.index.vlad_compact`)
        models, not LW_COLOR.  ``query_options`` go to their
        constructors.  A query that cannot serve the model is refused before the
        index is read.  The fast queries keep their fitted projection beside the
        index (:func:`projection_cache_path`) unless ``query_options`` name another
        ``cache`` (``None``: fit at every start).  ``sidecar``: read the rows of a
        histogram model from the index's rows sidecar (:mod:`edge.index.sidecar`;
        only the catalog's tables are read from SQLite while it is sound); ``False``
        or ``EDGE_INDEX_SIDECAR=off`` reads every row from SQLite.
        ``grown_weight``: the weight of rows of grown passes (``edge site grow``,
        docs/SITE.md) in (0, 1], on the filter's likelihoods and on the
        single-frame answer; ``None`` or 1 weighs them as surveyed ones.
        """
        from edge.graphs.runtime import load_encoder
        from edge.index.build import model_sha256
        from edge.index.choose import check_query, make_matcher
        from edge.index.store import open_index

        encoder = load_encoder(model, threads=threads) if isinstance(model, str | Path) else model
        meta = getattr(encoder, "meta", {}) or {}
        check_query(query, meta.get("scoring"), meta.get("encoding"), meta.get("method"),
                    use_filter=use_filter, model=getattr(encoder, "path", None))
        sha = model_sha256(encoder.path)
        with open_index(index_path, check="catalog" if sidecar else "file") as ix:
            if ix.model(sha, missing_ok=True) is None:
                known = ", ".join(f"{m['sha256'][:12]} ({m['method']}/{m['encoding']})"
                                  for m in ix.models()) or "none"
                raise IndexStoreError(
                    f"index {index_path} holds no encodings made by model {encoder.path} "
                    f"(sha256 {sha[:12]}; the index has: {known}); index passes with this "
                    f"model ('edge index add PASS... --index {index_path} --model "
                    f"{encoder.path}') or use the model the index was built with"
                )
            db = ix.load_encodings(sha, routes=[route] if route else None,
                                   exclude_passes=list(exclude_passes), sidecar=sidecar)
            weights = None
            if grown_weight is not None:
                from edge.index.provenance import grown_passes

                grown = set(grown_passes(ix))
                if grown:
                    weights = np.where([p in grown for p in db.pass_ids], float(grown_weight), 1.0)
        options = dict(query_options or {})
        if query != "exact":
            options.setdefault("cache", projection_cache_path(index_path, sha, route))
        matcher = make_matcher(db, query, use_filter=use_filter, copy=False, **options)
        return cls(encoder, matcher, use_filter=use_filter, filter_config=filter_config,
                   route=route, k=k, row_weights=weights)

    @property
    def query(self) -> str:
        """The query this localizer runs: ``"exact"``, ``"projected"`` or ``"windowed"``."""
        from edge.index.choose import query_name

        return query_name(self.matcher)

    def reset(self) -> None:
        """Start a new stream: forget buffered frames and the filter's belief."""
        self.stream.reset()
        if self.filter is not None:
            self.filter.reset()
        if hasattr(self.matcher, "plan") and hasattr(self.matcher, "reset"):
            self.matcher.reset()
        self._times.clear()
        self._pushed = 0
        self._last_t = None

    def push(self, thumbnail: np.ndarray, t_mono: float,
             step_hz: float | None = None) -> list[Estimate]:
        """Add the next ``(117, 208, 3) uint8`` frame captured at ``t_mono`` seconds.

        ``step_hz`` is the walking cadence (steps per second) from an IMU, if any.
        Returns the estimates that became available (usually one).
        """
        self._times[self._pushed] = (float(t_mono), time.perf_counter(), step_hz)
        self._pushed += 1
        return [self._localize(i, e) for i, e in self.stream.push(thumbnail)]

    def flush(self) -> list[Estimate]:
        """End of stream: estimates of the frames still buffered by a temporal window."""
        out = [self._localize(i, e) for i, e in self.stream.flush()]
        self._pushed = 0
        return out

    def _weighted_best(self, res) -> int | None:
        """Of the query's ``k`` best matches, the best once each row's score is shifted by
        ``log(weight) / SINGLE_FRAME_SHARPNESS`` of the spread (best minus median score), as
        the filter weighs likelihoods; ``None`` when nothing stands out."""
        if not res.matches:
            return None
        s = np.asarray(res.scores, np.float64)
        finite = s[np.isfinite(s)]
        median = getattr(res, "reference", None)
        median = float(np.median(finite)) if median is None and finite.size else median
        if median is None:
            return None
        spread = float(res.matches[0].score) - float(median)
        if not spread > 0:
            return None
        shifted = [m.score + self._log_weights[m.row] * (spread / SINGLE_FRAME_SHARPNESS)
                   for m in res.matches]
        return int(res.matches[int(np.argmax(shifted))].row)

    def _localize(self, index: int, encoding: np.ndarray) -> Estimate:
        t_mono, arrived, step_hz = self._times.pop(index)
        plan = getattr(self.matcher, "plan", None)  # a windowed matcher (edge.index.windowed)
        rows = plan(self.filter) if plan is not None and self.filter is not None else None
        if rows is None:
            res = self.matcher.query(encoding, k=self.k, route=self.route)
        else:
            res = self.matcher.query(encoding, k=self.k, route=self.route, rows=rows)
        rows = getattr(res, "rows", None)
        window = {"rows": rows, "reference": getattr(res, "reference", None),
                  "spread": getattr(res, "spread", None)}
        speed = None
        if self.filter is None:
            route, pos, unc, conv = res.route, res.position_m, None, None
            best = self._weighted_best(res) if self._log_weights is not None else None
            if best is not None:
                route, pos = str(self.matcher.db.routes[best]), float(self.matcher.db.positions[best])
        else:
            dt = None if self._last_t is None else max(0.0, t_mono - self._last_t)
            scores = res.scores
            if self.route is not None and rows is None:
                scores = np.where(np.isfinite(scores), scores, np.min(scores[np.isfinite(scores)]))
            fe = self.filter.update(scores, dt=dt, step_hz=step_hz, **window)
            route, pos, unc, conv = fe.route, fe.position_m, fe.uncertainty_m, fe.converged
            speed = fe.speed_mps
        self._last_t = t_mono
        latency = time.perf_counter() - arrived
        return Estimate(index, t_mono, route, float(pos),
                        None if unc is None or not math.isfinite(unc) else float(unc), conv,
                        res.confidence, res.route, res.position_m, res.score, latency, speed)
