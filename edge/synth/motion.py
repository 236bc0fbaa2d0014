"""Walking motion: the camera's true path along a corridor, and the camera's frame times.

A pass starts standing at the start mark (``z = 0``), accelerates, walks at a
speed that drifts within 1.0..1.6 m/s, brakes and stops at the end mark
(``z = length``).  On top of the forward motion: a per-pass lateral offset
with slow drift, gait bob (once per step) and sway (once per stride), heading
and pitch wobble (gait plus slow looking around), and, for hand-held devices,
tremor.  Sampled on a fine grid (:data:`DT`) and linearly interpolated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edge.synth.profiles import DeviceProfile

#: Step of the simulated path, seconds.
DT = 1.0 / 400
SPEED_RANGE = (1.0, 1.6)
ACCEL = 0.9  # m/s^2, starting and stopping


def _smooth(rng: np.random.Generator, t: np.ndarray, f_lo: float, f_hi: float, n: int = 4) -> np.ndarray:
    """Zero-mean smooth noise of unit-ish amplitude: ``n`` sinusoids with frequencies in ``f_lo..f_hi`` Hz."""
    out = np.zeros_like(t)
    for _ in range(n):
        out += np.sin(2 * np.pi * rng.uniform(f_lo, f_hi) * t + rng.uniform(0, 2 * np.pi))
    return out / np.sqrt(n / 2)


@dataclass
class Trajectory:
    """A walk, sampled every :data:`DT` seconds from ``t = 0`` (pass time).

    Arrays ``(M,)``: ``t`` s; ``z`` position along the route, m (the true
    position); ``x`` lateral, m; ``y`` camera height, m; ``yaw``, ``pitch``,
    ``roll`` radians.
    """

    t: np.ndarray
    z: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.t[-1])

    def pose(self, t: float) -> tuple[float, ...]:
        """``(x, y, z, yaw, pitch, roll)`` at pass time ``t`` (clamped to the walk)."""
        return tuple(float(np.interp(t, self.t, a)) for a in (self.x, self.y, self.z, self.yaw, self.pitch, self.roll))

    def position(self, t) -> np.ndarray:
        """True position along the route (m) at pass time(s) ``t``."""
        return np.interp(t, self.t, self.z)

    def rates(self, t: float, dt: float = 0.02) -> tuple[float, float]:
        """Yaw and pitch rates (rad/s) around ``t``."""
        a, b = self.pose(max(t - dt, 0.0)), self.pose(t + dt)
        return (b[3] - a[3]) / (2 * dt), (b[4] - a[4]) / (2 * dt)


def walk(length: float, profile: DeviceProfile, rng: np.random.Generator) -> Trajectory:
    """Simulate one walk of ``length`` metres carrying a camera of ``profile``."""
    v_mean = rng.uniform(1.02, 1.3)
    v_amp = rng.uniform(0.05, 0.15)
    t_start = rng.uniform(0.4, 1.0)
    n_max = int((length / 0.5 + 10) / DT)
    tt = np.arange(n_max) * DT
    v_target = np.clip(v_mean + v_amp * _smooth(rng, tt, 0.02, 0.12), *SPEED_RANGE)
    z = np.zeros(n_max)
    v = 0.0
    pos = 0.0
    stop = n_max - 1
    for i in range(1, n_max):
        t = tt[i]
        if t < t_start:
            v = 0.0
        else:
            brake = np.sqrt(max(2 * ACCEL * (length - pos), 0.0))
            v = min(v + ACCEL * DT, v_target[i], brake if length - pos > 1e-3 else 0.0)
            v = max(v, 0.05) if length - pos > 1e-3 else 0.0
        pos = min(pos + v * DT, length)
        if length - pos <= 1e-3:
            pos = length
        z[i] = pos
        if pos >= length and stop == n_max - 1:
            stop = min(i + int(rng.uniform(0.4, 0.8) / DT), n_max - 1)
        if i >= stop:
            break
    n = stop + 1
    t, z = tt[:n], z[:n]
    speed = np.gradient(z, DT)
    moving = np.clip(speed / 1.3, 0, 1.3)
    step_hz = 1.75 + 0.5 * (speed - 1.3)
    phase = 2 * np.pi * np.cumsum(step_hz * (speed > 0.05)) * DT + rng.uniform(0, 2 * np.pi)
    lat = rng.uniform(-0.25, 0.25) + 0.05 * _smooth(rng, t, 0.02, 0.08)
    x = lat + profile.sway_m * moving * np.sin(phase / 2)
    h0 = rng.uniform(*profile.height_m)
    y = h0 + profile.bob_m * moving * np.cos(phase)
    yaw_amp = np.radians(profile.yaw_deg)
    yaw = (0.3 * yaw_amp * moving * np.sin(phase / 2 + 0.5)
           + yaw_amp * _smooth(rng, t, 0.05, 0.3)
           + np.radians(profile.tremor_deg) * _smooth(rng, t, 3.0, 8.0))
    pitch = (np.radians(profile.pitch_deg + rng.normal(0, 1.5))
             + 0.4 * yaw_amp * _smooth(rng, t, 0.05, 0.25)
             + np.radians(0.6) * moving * np.sin(phase + 0.8)
             + np.radians(profile.tremor_deg) * _smooth(rng, t, 3.0, 8.0))
    roll = (np.radians(rng.normal(0, 1.0)) + np.radians(1.0) * moving * np.sin(phase / 2)
            + np.radians(profile.tremor_deg) * _smooth(rng, t, 3.0, 8.0))
    f32 = np.float64
    return Trajectory(t.astype(f32), z.astype(f32), x.astype(f32), y.astype(f32), yaw.astype(f32),
                      pitch.astype(f32), roll.astype(f32))


def frame_times(duration: float, fps: float, rng: np.random.Generator) -> np.ndarray:
    """Capture times (s, pass time) of a camera running at about ``fps`` for ``duration`` seconds.

    Intervals jitter by a few per cent, and now and then a frame comes late
    (a variable-frame-rate phone), so times are irregular as in the RSM videos.
    """
    n = int(duration * fps * 1.2) + 10
    dt = (1 / fps) * (1 + 0.04 * rng.standard_normal(n))
    late = rng.random(n) < 0.01
    dt[late] += rng.uniform(0.5, 1.5, late.sum()) / fps
    times = rng.uniform(0, 1 / fps) + np.cumsum(np.clip(dt, 0.4 / fps, None))
    return times[times <= duration]
