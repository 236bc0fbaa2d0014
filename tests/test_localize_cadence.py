"""Step cadence from accelerometer samples."""

from __future__ import annotations

import numpy as np
import pytest

from edge.localize.cadence import step_cadence

pytestmark = pytest.mark.device


def walking(hz: float, seconds: float = 10.0, rate: float = 100.0, noise: float = 0.3, seed=0):
    rng = np.random.default_rng(seed)
    t = 50.0 + np.cumsum(rng.uniform(0.8, 1.2, int(seconds * rate)) / rate)   # jittered samples
    z = 9.81 + 1.5 * np.sin(2 * np.pi * hz * t) + 0.5 * np.sin(4 * np.pi * hz * t + 0.3)
    acc = np.stack([rng.normal(0, noise, t.size), rng.normal(0, noise, t.size),
                    z + rng.normal(0, noise, t.size)], axis=1)
    return t, acc


@pytest.mark.parametrize("hz", [1.4, 1.8, 2.3])
def test_cadence_of_a_walk(hz):
    t, acc = walking(hz)
    assert step_cadence(t, acc, at=float(t[-1])) == pytest.approx(hz, rel=0.05)


def test_standing_and_too_little_data_give_none():
    rng = np.random.default_rng(1)
    t = 50 + np.arange(400) / 100
    still = np.tile([0.0, 0.0, 9.81], (400, 1)) + rng.normal(0, 0.05, (400, 3))
    assert step_cadence(t, still, at=float(t[-1])) is None
    assert step_cadence(t[:5], still[:5], at=float(t[4])) is None
    t2, acc = walking(1.8)
    assert step_cadence(t2, acc, at=float(t2[0]) + 0.5) is None   # not enough history yet
