"""A temporal filter over positions along routes (beyond the paper).

The paper localizes each frame alone (best match's position) and notes that
a motion model would remove many of its errors.  :class:`GridFilter` is the
HMM forward algorithm on a grid: every route is cut into cells of
``cell_m`` metres, the belief is a probability per cell over all routes,
and each frame does

1. **predict** with a pedestrian motion model over 0 to ``v_max`` (2 m/s):
   with probability ``p_still`` the wearer stands (displacement 0), else
   walks at a speed uniform between ``v_min`` and ``v_max`` (0.5 to 2 m/s);
   the displacement in ``dt`` seconds is blurred by a Gaussian of
   ``sigma_rate * sqrt(dt)`` metres (backward steps, ground-truth noise).  With a step cadence from an IMU
   (``step_hz``), the speed is ``step_hz * step_length_m`` +- ``speed_sigma``.
   Mass past a route's ends stays in its end cells.  A share
   ``1 - exp(-route_switch_per_s * dt)`` of each route's mass moves uniformly
   to the other routes (the user turned into another corridor), and a share
   ``1 - exp(-reinit_per_s * dt)`` of all mass is spread uniformly (recovery
   from a wrong lock, i.e. continuous re-initialisation);
2. **update** with the retrieval scores of the frame: scores become
   likelihoods (:func:`edge.index.query.likelihoods`), each cell takes the
   largest likelihood of the database frames whose ground truth falls in it
   (max over passes), plus a floor ``floor`` so an empty cell is unlikely but
   possible.

The estimate is the route with the most mass and, on it, the belief's mean
within ``mode_window_m`` of its most likely cell; the uncertainty is the
root-mean-square distance of the route's belief from that estimate (it
grows when the belief is multimodal); ``converged`` means that at least
``converge_mass`` of all mass lies within ``converge_radius_m`` of it.

Cost per frame: ``O(N)`` for the likelihoods of ``N`` database rows plus
``O(C * w)`` for ``C`` cells and a motion kernel of ``w`` cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from edge.errors import ConfigError
from edge.index.query import likelihoods


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of :class:`GridFilter` (metres, seconds)."""

    cell_m: float = 0.5
    p_still: float = 0.1
    v_min: float = 0.5
    v_max: float = 2.0
    sigma_rate: float = 0.3
    step_length_m: float = 0.7
    speed_sigma: float = 0.3
    route_switch_per_s: float = 0.02
    reinit_per_s: float = 0.02
    sharpness: float = 8.0
    floor: float = 1e-3
    mode_window_m: float = 3.0
    converge_radius_m: float = 2.0
    converge_mass: float = 0.6

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"filter parameter {f.name} = {value!r}; give a number >= 0")
        if self.cell_m <= 0 or self.v_max < self.v_min or self.converge_mass > 1 \
                or self.p_still > 1:
            raise ConfigError(
                f"filter parameters cell_m={self.cell_m}, v_min={self.v_min}, "
                f"v_max={self.v_max}, converge_mass={self.converge_mass}, "
                f"p_still={self.p_still}: need cell_m > 0, v_max >= v_min, "
                f"converge_mass <= 1 and p_still <= 1"
            )

    @classmethod
    def from_dict(cls, values: dict) -> FilterConfig:
        """Build from a dict, rejecting unknown keys (a typo is an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(
                f"unknown filter parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        return cls(**values)


@dataclass(frozen=True)
class FilterEstimate:
    """The filter's answer after one frame."""

    route: str
    position_m: float
    uncertainty_m: float
    converged: bool
    route_probability: float


_erf = np.frompyfunc(math.erf, 1, 1)


def _phi(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + _erf(x / math.sqrt(2.0)).astype(np.float64))


class GridFilter:
    """HMM forward filter on a grid of cells along every route.

    Parameters
    ----------
    routes : ``(N,)`` route of each database row (the matcher's rows).
    positions : ``(N,)`` ground-truth position of each row, metres.
    config : :class:`FilterConfig`.
    """

    def __init__(self, routes: np.ndarray, positions: np.ndarray,
                 config: FilterConfig | None = None) -> None:
        self.config = cfg = config or FilterConfig()
        routes = np.asarray(routes, dtype=object)
        positions = np.asarray(positions, dtype=np.float64)
        self.route_names = sorted(set(routes))
        self._sizes, self._offsets = [], []
        offset = 0
        for r in self.route_names:
            length = float(positions[routes == r].max())
            n = int(math.ceil(max(length, 0.0) / cfg.cell_m)) + 1
            self._offsets.append(offset)
            self._sizes.append(n)
            offset += n
        self.n_cells = offset
        self.cell_route = np.repeat(np.arange(len(self.route_names)), self._sizes)
        self.cell_pos = np.concatenate([np.arange(n) * cfg.cell_m for n in self._sizes])
        ridx = {r: i for i, r in enumerate(self.route_names)}
        route_i = np.array([ridx[r] for r in routes], dtype=np.int64)
        local = np.clip(np.rint(positions / cfg.cell_m).astype(np.int64), 0, None)
        local = np.minimum(local, np.asarray(self._sizes)[route_i] - 1)
        row_cell = np.asarray(self._offsets)[route_i] + local
        self._order = np.argsort(row_cell, kind="stable")
        sorted_cells = row_cell[self._order]
        starts = np.flatnonzero(np.r_[True, sorted_cells[1:] != sorted_cells[:-1]])
        self._seg_starts = starts
        self._seg_cells = sorted_cells[starts]
        self._kernels: dict = {}
        self.reset()

    def reset(self) -> None:
        """Forget everything: uniform belief over all cells."""
        self.belief = np.full(self.n_cells, 1.0 / self.n_cells)
        self.frames = 0

    # -- motion model ----------------------------------------------------
    def motion_kernel(self, dt: float, step_hz: float | None = None) -> tuple[np.ndarray, int]:
        """Probabilities of moving ``k`` cells in ``dt`` seconds; returns ``(kernel, k_back)``.

        ``kernel[j]`` is the probability of the offset ``j - k_back`` cells.
        """
        cfg = self.config
        dt = max(0.0, float(dt))
        key = (round(dt, 3), None if step_hz is None else round(float(step_hz), 2))
        if key in self._kernels:
            return self._kernels[key]
        sigma = max(cfg.sigma_rate * math.sqrt(dt), 0.05 * cfg.cell_m)
        # (weight, lowest, highest displacement, extra blur) of each motion component
        if step_hz is not None:
            v = float(step_hz) * cfg.step_length_m
            parts = [(1.0, v * dt, v * dt, cfg.speed_sigma * dt)]
        else:
            parts = [(cfg.p_still, 0.0, 0.0, 0.0),
                     (1.0 - cfg.p_still, cfg.v_min * dt, cfg.v_max * dt, 0.0)]
        parts = [p for p in parts if p[0] > 0]
        c = cfg.cell_m
        reach = 4 * max(math.hypot(sigma, p[3]) for p in parts)
        k_back = max(0, int(math.ceil((reach - min(p[1] for p in parts)) / c)))
        k_fwd = int(math.ceil((max(p[2] for p in parts) + reach) / c))
        sub = 16
        offsets = np.arange(-k_back, k_fwd + 1)
        x = (offsets[:, None] + (np.arange(sub) + 0.5) / sub - 0.5) * c
        dens = np.zeros_like(x)
        for weight, lo, hi, extra in parts:
            sg = math.hypot(sigma, extra)
            if hi - lo > 1e-9:
                d = (_phi((x - lo) / sg) - _phi((x - hi) / sg)) / (hi - lo)
            else:
                d = np.exp(-0.5 * ((x - lo) / sg) ** 2) / (sg * math.sqrt(2 * math.pi))
            dens += weight * d
        kernel = dens.sum(axis=1)
        kernel /= kernel.sum()
        self._kernels[key] = (kernel, k_back)
        return kernel, k_back

    def predict(self, dt: float, step_hz: float | None = None) -> None:
        """Move the belief forward by ``dt`` seconds of walking."""
        cfg = self.config
        kernel, k_back = self.motion_kernel(dt, step_hz)
        out = np.empty_like(self.belief)
        for off, n in zip(self._offsets, self._sizes, strict=True):
            b = self.belief[off:off + n]
            full = np.convolve(b, kernel)
            moved = full[k_back:k_back + n].copy()
            moved[0] += full[:k_back].sum()
            moved[-1] += full[k_back + n:].sum()
            out[off:off + n] = moved
        n_routes = len(self._sizes)
        if n_routes > 1 and cfg.route_switch_per_s > 0:
            p = 1.0 - math.exp(-cfg.route_switch_per_s * dt)
            mass = np.bincount(self.cell_route, weights=out, minlength=n_routes)
            leaving = p * mass
            sizes = np.asarray(self._sizes, dtype=np.float64)
            # each route receives the others' leaving mass, spread over its cells
            incoming = (leaving.sum() - leaving) / (n_routes - 1)
            out = out * (1 - p) + (incoming / sizes)[self.cell_route]
        e = 1.0 - math.exp(-cfg.reinit_per_s * max(dt, 0.0))
        out = (1.0 - e) * out + e / self.n_cells
        self.belief = out / out.sum()

    # -- measurement -----------------------------------------------------
    def cell_likelihoods(self, scores: np.ndarray) -> np.ndarray:
        """``(C,)`` likelihood per cell from the ``(N,)`` scores of the database rows."""
        lik = likelihoods(scores, self.config.sharpness)
        per_cell = np.zeros(self.n_cells)
        per_cell[self._seg_cells] = np.maximum.reduceat(lik[self._order], self._seg_starts)
        return per_cell + self.config.floor

    def update(self, scores: np.ndarray, dt: float | None = None,
               step_hz: float | None = None) -> FilterEstimate:
        """One frame: predict by ``dt`` seconds (skipped on the first frame), then weigh by ``scores``."""
        if self.frames > 0 and dt is not None:
            self.predict(dt, step_hz)
        post = self.belief * self.cell_likelihoods(scores)
        total = post.sum()
        self.belief = post / total if total > 0 and np.isfinite(total) else self.belief
        self.frames += 1
        return self.estimate()

    def estimate(self) -> FilterEstimate:
        """Route, position, uncertainty and convergence of the current belief."""
        cfg = self.config
        mass = np.bincount(self.cell_route, weights=self.belief, minlength=len(self._sizes))
        r = int(np.argmax(mass))
        off, n = self._offsets[r], self._sizes[r]
        b = self.belief[off:off + n]
        x = self.cell_pos[off:off + n]
        mode = x[int(np.argmax(b))]
        near = np.abs(x - mode) <= cfg.mode_window_m
        est = float((b[near] * x[near]).sum() / b[near].sum())
        unc = float(np.sqrt((b * (x - est) ** 2).sum() / b.sum()))
        within = float(b[np.abs(x - est) <= cfg.converge_radius_m].sum())
        return FilterEstimate(self.route_names[r], est, unc,
                              bool(within >= cfg.converge_mass), float(mass[r]))
