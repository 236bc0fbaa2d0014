"""Place a recorded walk on the site: every frame's route and position, smoothed.

:func:`place_walk` encodes the walk with the index's model (the same graph
and stream encoder as ``edge index add``), queries every frame exactly
against the *surveyed* passes only (grown passes never place other walks,
so errors cannot compound from walk to walk), turns each frame's scores into
the filter's cell likelihoods (:meth:`edge.localize.filter.GridFilter.cell_likelihoods`)
and smooths the whole walk forward and backward
(:func:`edge.localize.smoother.smooth`) twice:

- with the live filter's motion model (``smoothed``), which lets a belief
  jump (a wrong lock is escaped, a corridor may change): its confident
  stretches are the anchors :mod:`edge.site.accept` judges;
- as one continuous walk (``continuous``: no jumps, no change of corridor),
  which carries an anchor's placement to the frames before and after it
  that the first could not place alone (the dark start of a corridor a
  walker entered at a steady pace).

Where the walk has IMU samples, their cadence measures the walking speed,
as in ``edge replay``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from edge.errors import PassError
from edge.localize.filter import GridFilter
from edge.localize.smoother import Smoothed, smooth


@dataclass
class Placement:
    """A walk placed on the site (arrays ``(T,)`` unless noted).

    ``t_mono``/``t_wall`` frame times (seconds); ``encodings`` ``(T, E)`` by
    the model; ``smoothed`` the forward-backward answer per frame, and
    ``continuous`` the same for a walk without jumps;
    ``match_route``/``match_position_m`` each frame's own best match
    (single-frame); ``placed_against`` the surveyed pass_ids searched;
    ``model_sha256`` the model.
    """

    path: Path
    meta: dict
    fingerprint: str
    t_mono: np.ndarray
    t_wall: np.ndarray
    encodings: np.ndarray
    smoothed: Smoothed
    continuous: Smoothed
    match_route: np.ndarray
    match_position_m: np.ndarray
    placed_against: list[str]
    model_sha256: str

    def __len__(self) -> int:
        return len(self.t_mono)


def surveyed_localizer(index_path, model, grown: list[str], threads: int = 1,
                       filter_config=None):
    """An exact, filtered :class:`~edge.localize.pipeline.Localizer` over the surveyed passes
    (``grown`` pass_ids left out)."""
    from edge.localize.pipeline import Localizer

    return Localizer.from_index(index_path, model, use_filter=True, exclude_passes=grown,
                                threads=threads, query="exact", filter_config=filter_config,
                                grown_weight=None)


def place_walk(path: str | Path, localizer, model_sha256: str) -> Placement:
    """Place the walk at ``path`` with ``localizer`` (:func:`surveyed_localizer`)."""
    from edge.graphs.stream import encode_pass
    from edge.localize.cadence import step_cadence
    from edge.passes import open_pass, pass_fingerprint

    path = Path(path)
    with open_pass(path) as reader:
        if not reader.complete:
            raise PassError(f"walk {path} is incomplete (its recording was cut off); run "
                            f"'edge pass recover {path}' first, then grow it")
        if len(reader) == 0:
            raise PassError(f"walk {path} has no frames; nothing to place")
        meta = dict(reader.meta)
        fingerprint = pass_fingerprint(reader)
        t_mono, t_wall = reader.times(), reader.wall_times()
        imu_t, imu_acc, _ = reader.imu()
        encodings = encode_pass(localizer.encoder, reader, show_progress=False)
    cadence = np.array([step_cadence(imu_t, imu_acc, float(t)) if imu_t.size else None
                        for t in t_mono], dtype=float)
    flt, matcher = localizer.filter, localizer.matcher
    liks = np.empty((len(t_mono), flt.n_cells))
    match_route = np.empty(len(t_mono), dtype=object)
    match_pos = np.empty(len(t_mono))
    for i, enc in enumerate(encodings):
        res = matcher.query(enc, k=1)
        liks[i] = flt.cell_likelihoods(res.scores)
        match_route[i], match_pos[i] = res.route, res.position_m
    smoothed = smooth(flt, liks, t_mono, cadence)
    walk = GridFilter(matcher.db.routes, matcher.db.positions,
                      replace(flt.config, reinit_per_s=0.0, route_switch_per_s=0.0))
    continuous = smooth(walk, liks, t_mono, cadence)
    against = sorted(set(str(p) for p in matcher.db.pass_ids))
    return Placement(path, meta, fingerprint, t_mono, t_wall, encodings, smoothed, continuous,
                     match_route, match_pos, against, model_sha256)
