"""Which stretches of a placed walk may join the site, and why the rest may not.

A walk is cut where its smoothed placement (:mod:`edge.site.place`) stops
being trustworthy, and each remaining stretch must pass every check of
:class:`AcceptPolicy`:

1. **confident**: each frame's smoothed confidence (mass within the
   filter's ``converge_radius_m``) at least ``min_confidence`` and its
   uncertainty at most ``max_uncertainty_m``;
2. **one route**: consecutive frames on the same route (a walk that turns
   into another corridor is cut there);
3. **a walker's speed**: between consecutive frames at most ``max_speed_mps``
   forwards and ``max_back_mps`` backwards (a jump cuts the stretch);
4. **long enough**: at least ``min_frames`` frames and ``min_length_m`` metres;
5. **its own frames agree**: at least ``min_agreement`` of its frames' own
   best single-frame matches lie on its route within ``agree_m`` of the
   placement.  The smoother can make a smooth track out of anything; a
   walk of another corridor, or of nothing the site has, gives matches
   scattered along the routes, and is refused here;
6. **a plausible walk**: its median speed between ``min_walk_mps`` and
   ``max_walk_mps``.

An accepted stretch is then **extended** along the walk's continuous
placement (:mod:`edge.site.place`, a walk without jumps) to the frames
before and after it, as long as that placement stays on its route,
confident, at a walker's speed, and agrees with the stretch itself (median
difference at most ``max_track_gap_m``): the stretch's evidence places them.
The extended stretch takes the continuous placement's positions.

Every refusal names the check and the figures.  Defaults were set on the
synthetic grow site (``make grow``, docs/SITE.md), with margin.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from edge.errors import ConfigError


@dataclass(frozen=True)
class AcceptPolicy:
    """Thresholds of the checks above (metres, seconds, shares 0..1)."""

    min_confidence: float = 0.6
    max_uncertainty_m: float = 1.5
    max_speed_mps: float = 2.5
    max_back_mps: float = 0.5
    min_frames: int = 20
    min_length_m: float = 8.0
    agree_m: float = 1.0
    min_agreement: float = 0.5
    min_walk_mps: float = 0.3
    max_walk_mps: float = 2.0
    max_track_gap_m: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or not np.isfinite(value) or value < 0:
                raise ConfigError(f"acceptance parameter {f.name} = {value!r}; give a number >= 0")
        for share in ("min_confidence", "min_agreement"):
            if getattr(self, share) > 1:
                raise ConfigError(f"acceptance parameter {share} = {getattr(self, share)}; "
                                  "it is a share, from 0 to 1")


@dataclass(frozen=True)
class Stretch:
    """Frames ``first..last`` (inclusive) of a walk on ``route``, accepted or not.

    ``positions_m`` ``(last - first + 1,)``: the placement it keeps, metres.
    """

    first: int
    last: int
    route: str
    accepted: bool
    reason: str
    figures: dict = field(default_factory=dict)
    positions_m: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def frames(self) -> int:
        return self.last - self.first + 1


def _runs(ok: np.ndarray) -> list[tuple[int, int]]:
    """``[(first, last)]`` of the runs of True in ``ok``."""
    edges = np.diff(np.r_[0, ok.astype(np.int8), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def _candidates(placement, policy: AcceptPolicy) -> list[tuple[int, int]]:
    """Stretches of confident frames on one route without an implausible step (checks 1-3)."""
    sm = placement.smoothed
    ok = (sm.confidence >= policy.min_confidence) & (sm.uncertainty_m <= policy.max_uncertainty_m)
    out = []
    for lo, hi in _runs(ok):
        start = lo
        for i in range(lo + 1, hi + 1):
            dt = max(float(placement.t_mono[i] - placement.t_mono[i - 1]), 1e-3)
            step = float(sm.position_m[i] - sm.position_m[i - 1])
            if sm.route[i] != sm.route[i - 1] or step > policy.max_speed_mps * dt \
                    or -step > policy.max_back_mps * dt + 0.5:
                out.append((start, i - 1))
                start = i
        out.append((start, hi))
    return out


def judge(placement, policy: AcceptPolicy | None = None) -> list[Stretch]:
    """The walk's stretches in frame order, each accepted or refused with its reason.

    Frames outside every returned stretch were not confident (check 1); when
    no frame is, one refused stretch covering the walk says so.
    """
    policy = policy or AcceptPolicy()
    sm = placement.smoothed
    n = len(placement)
    out = []
    for lo, hi in _candidates(placement, policy):
        route = str(sm.route[lo])
        sel = slice(lo, hi + 1)
        pos = sm.position_m[sel]
        length = float(pos.max() - pos.min())
        duration = float(placement.t_mono[hi] - placement.t_mono[lo])
        speed = float(abs(pos[-1] - pos[0]) / duration) if duration > 0 else 0.0
        agree = (placement.match_route[sel] == route) & \
            (np.abs(placement.match_position_m[sel] - pos) <= policy.agree_m)
        figures = {"frames": int(hi - lo + 1), "length_m": round(length, 2),
                   "speed_mps": round(speed, 3), "agreement": round(float(agree.mean()), 3),
                   "confidence": round(float(sm.confidence[sel].mean()), 3),
                   "uncertainty_m": round(float(np.median(sm.uncertainty_m[sel])), 3)}
        if hi - lo + 1 < policy.min_frames or length < policy.min_length_m:
            reason = (f"too short: {hi - lo + 1} frames over {length:.1f} m (needs "
                      f"{policy.min_frames} frames and {policy.min_length_m:g} m)")
        elif agree.mean() < policy.min_agreement:
            reason = (f"its frames do not agree with the placement: {agree.mean():.0%} of their "
                      f"own best matches lie within {policy.agree_m:g} m of it (needs "
                      f"{policy.min_agreement:.0%}); a walk of somewhere the site does not know")
        elif not policy.min_walk_mps <= speed <= policy.max_walk_mps:
            reason = (f"not a walk: {speed:.2f} m/s from end to end (needs "
                      f"{policy.min_walk_mps:g} to {policy.max_walk_mps:g} m/s)")
        else:
            reason = "accepted"
        out.append(Stretch(int(lo), int(hi), route, reason == "accepted", reason, figures,
                           np.asarray(pos, np.float64)))
    out = _extend(placement, out, policy)
    if not out:
        best = float(sm.confidence.max()) if n else 0.0
        out.append(Stretch(0, n - 1, str(sm.route[0]) if n else "", False,
                           f"never confident: the smoothed confidence reaches at most {best:.2f} "
                           f"(needs {policy.min_confidence:g}) with uncertainty at most "
                           f"{policy.max_uncertainty_m:g} m", {"frames": int(n)}))
    return out


def _plausible(placement, track, i: int, j: int, policy: AcceptPolicy) -> bool:
    """Whether frame ``j`` of ``track`` may follow or precede frame ``i`` (checks 1-3)."""
    if track.route[j] != track.route[i] or track.confidence[j] < policy.min_confidence \
            or track.uncertainty_m[j] > policy.max_uncertainty_m:
        return False
    a, b = min(i, j), max(i, j)
    dt = max(float(placement.t_mono[b] - placement.t_mono[a]), 1e-3)
    step = float(track.position_m[b] - track.position_m[a])
    return step <= policy.max_speed_mps * dt and -step <= policy.max_back_mps * dt + 0.5


def _extend(placement, stretches: list[Stretch], policy: AcceptPolicy) -> list[Stretch]:
    """Accepted stretches grown along the continuous placement (see the module's text)."""
    track = getattr(placement, "continuous", None)
    if track is None:
        return stretches
    out = []
    for k, s in enumerate(stretches):
        sel = slice(s.first, s.last + 1)
        if not s.accepted or np.any(track.route[sel] != s.route) or \
                np.median(np.abs(track.position_m[sel] - s.positions_m)) > policy.max_track_gap_m:
            out.append(s)
            continue
        floor = out[-1].last + 1 if out else 0
        ceiling = stretches[k + 1].first - 1 if k + 1 < len(stretches) else len(placement) - 1
        lo, hi = s.first, s.last
        while lo - 1 >= floor and _plausible(placement, track, lo, lo - 1, policy):
            lo -= 1
        while hi + 1 <= ceiling and _plausible(placement, track, hi, hi + 1, policy):
            hi += 1
        if (lo, hi) == (s.first, s.last):
            out.append(s)
            continue
        figures = dict(s.figures, frames=int(hi - lo + 1), extended_from=[s.first, s.last])
        out.append(Stretch(int(lo), int(hi), s.route, True, s.reason, figures,
                           np.asarray(track.position_m[lo:hi + 1], np.float64)))
    return out
