"""Which stretches of a placed walk are accepted: cuts, refusals with reasons, extensions."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from edge.errors import ConfigError
from edge.localize.smoother import Smoothed
from edge.site.accept import AcceptPolicy, judge


def _track(pos, route="C1", conf=0.95, unc=0.4):
    n = len(pos)
    routes = np.array([route] * n, dtype=object) if isinstance(route, str) else \
        np.array(route, dtype=object)
    return Smoothed(route=routes, position_m=np.asarray(pos, float),
                    uncertainty_m=np.full(n, unc) if np.isscalar(unc) else np.asarray(unc, float),
                    confidence=np.full(n, conf) if np.isscalar(conf) else np.asarray(conf, float),
                    route_probability=np.ones(n), forward_route=routes,
                    forward_position_m=np.asarray(pos, float))


class _Walk(SimpleNamespace):
    """What :func:`judge` reads of a :class:`edge.site.place.Placement`."""

    def __len__(self) -> int:
        return len(self.t_mono)


def walk(pos, route="C1", conf=0.95, unc=0.4, matches=None, dt=0.5, continuous=None) -> _Walk:
    """A placed walk: frames every ``dt`` s at ``pos``; own best matches at ``matches``."""
    pos = np.asarray(pos, float)
    track = _track(pos, route, conf, unc)
    return _Walk(t_mono=np.arange(len(pos)) * dt, smoothed=track, continuous=continuous,
                 match_route=track.route.copy(),
                 match_position_m=pos if matches is None else np.asarray(matches, float))


def test_a_steady_confident_walk_is_accepted_whole():
    (s,) = judge(walk(np.arange(60) * 0.6))
    assert s.accepted and (s.first, s.last) == (0, 59) and s.reason == "accepted"
    assert s.figures["agreement"] == 1.0 and s.figures["speed_mps"] == pytest.approx(1.2)


def test_a_jump_and_a_change_of_route_cut_the_walk():
    pos = np.r_[np.arange(30) * 0.6, 40 + np.arange(30) * 0.6]
    a, b = judge(walk(pos))
    assert (a.first, a.last, b.first, b.last) == (0, 29, 30, 59) and a.accepted and b.accepted
    routes = ["C1"] * 30 + ["C2"] * 30
    a, b = judge(walk(np.r_[np.arange(30), np.arange(30)] * 0.6, route=routes))
    assert (a.route, b.route) == ("C1", "C2")


def test_refusals_name_their_check():
    rng = np.random.default_rng(0)
    pos = np.arange(60) * 0.6
    scattered = walk(pos, matches=rng.uniform(0, 60, 60))
    (s,) = judge(scattered)
    assert not s.accepted and "do not agree" in s.reason and "a walk of somewhere" in s.reason
    (s,) = judge(walk(np.arange(10) * 0.6))
    assert not s.accepted and "too short" in s.reason
    (s,) = judge(walk(np.linspace(0, 8.5, 60)))   # 8.5 m in 30 s: standing about
    assert not s.accepted and "not a walk" in s.reason
    (s,) = judge(walk(pos, conf=0.3))
    assert not s.accepted and "never confident" in s.reason


def test_a_stretch_is_extended_along_the_continuous_placement():
    pos = np.arange(60) * 0.6
    conf = np.r_[np.full(15, 0.2), np.full(45, 0.95)]   # the first 15 frames alone are not sure
    continuous = _track(pos + 0.1)
    w = walk(pos, conf=conf, continuous=continuous)
    (s,) = judge(w)
    assert s.accepted and (s.first, s.last) == (0, 59)
    assert s.figures["extended_from"] == [15, 59]
    np.testing.assert_allclose(s.positions_m, pos + 0.1)
    # a continuous placement that disagrees with the stretch extends nothing
    w = walk(pos, conf=conf, continuous=_track(pos + 3.0))
    (s,) = judge(w)
    assert (s.first, s.last) == (15, 59) and "extended_from" not in s.figures


def test_policy_values_are_checked():
    with pytest.raises(ConfigError, match="min_agreement"):
        AcceptPolicy(min_agreement=1.5)
    with pytest.raises(ConfigError, match="min_frames"):
        AcceptPolicy(min_frames=-1)
