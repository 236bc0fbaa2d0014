"""A temporal filter over positions along routes (beyond the paper).

The paper localizes each frame alone (best match's position) and notes that
a motion model would remove many of its errors.  :class:`GridFilter` is the
HMM forward algorithm on a grid: every route is cut into cells of
``cell_m`` metres, and the hidden state is (cell, walking speed), the speed
taking ``n_speeds`` values from 0 to ``v_max`` (0, 0.25, ..., 2 m/s by
default).  Each frame does

1. **predict** ``dt`` seconds (the frame time delta) with a pedestrian
   motion model: the speed drifts back towards walking (``typical_speed``
   1.3 m/s, time constant ``revert_s``) with a random walk of
   ``accel_sigma * sqrt(dt)`` m/s, and at rate ``speed_reset_per_s`` it
   jumps to a speed drawn from the prior (standing with ``p_still``, else
   about ``typical_speed`` +- ``typical_sigma``): the wearer stops or starts.
   Then each speed's mass moves ``v * dt`` metres along its route (split
   between the two nearest cells, so the mean is exact), blurred by
   ``sigma_rate * sqrt(dt)`` metres (sway, ground-truth noise).  Keeping the speed in the state is what lets the
   filter coast through a run of frames that match a look-alike place
   elsewhere (repeated doors): a walker at 1.3 m/s does not jump 20 m back.
   Mass past a route's ends stays in its end cells.  A share
   ``1 - exp(-route_switch_per_s * dt)`` of each route's mass moves
   uniformly to the other routes (the user turned into another corridor),
   and ``1 - exp(-reinit_per_s * dt)`` of all mass is spread uniformly
   (continuous re-initialisation, so a wrong lock is escaped);
2. **cadence** (optional): a step frequency from an IMU (``step_hz``) is a
   measurement of the speed, ``step_hz * step_length_m`` +- ``speed_sigma``;
3. **update** with the retrieval scores of the frame: scores become
   likelihoods (:func:`edge.index.query.likelihoods`), each cell takes the
   largest likelihood of the database frames whose ground truth falls in it
   (max over passes), plus a floor ``floor`` so an empty cell is unlikely but
   possible.

The estimate is the route with the most mass and, on it, the position
belief's mean within ``mode_window_m`` of its most likely cell; the
uncertainty is the root-mean-square distance of the route's belief from
that estimate (it grows when the belief is multimodal); ``converged`` means
that at least ``converge_mass`` of all mass lies within
``converge_radius_m`` of it.

Cost per frame: ``O(N)`` for the likelihoods of ``N`` database rows plus
``O(C * S * w)`` for ``C`` cells, ``S`` speeds and motion kernels of ``w``
cells (a few hundred microseconds for a 60 m corridor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from edge.errors import ConfigError
from edge.index.query import likelihood_spread_ok, likelihoods


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of :class:`GridFilter` (metres, seconds, metres per second)."""

    cell_m: float = 0.5
    v_max: float = 2.0
    n_speeds: int = 9
    accel_sigma: float = 0.3
    speed_reset_per_s: float = 0.05
    typical_speed: float = 1.3
    typical_sigma: float = 0.35
    p_still: float = 0.1
    revert_s: float = 1.0
    sigma_rate: float = 0.2
    step_length_m: float = 0.7
    speed_sigma: float = 0.3
    route_switch_per_s: float = 0.02
    reinit_per_s: float = 0.02
    sharpness: float = 3.0
    floor: float = 1e-3
    mode_window_m: float = 3.0
    converge_radius_m: float = 2.0
    converge_mass: float = 0.6

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"filter parameter {f.name} = {value!r}; give a number >= 0")
        if self.cell_m <= 0 or self.v_max <= 0 or self.converge_mass > 1 \
                or int(self.n_speeds) != self.n_speeds or self.n_speeds < 2:
            raise ConfigError(
                f"filter parameters cell_m={self.cell_m}, v_max={self.v_max}, "
                f"n_speeds={self.n_speeds}, converge_mass={self.converge_mass}: need "
                f"cell_m > 0, v_max > 0, an integer n_speeds >= 2 and converge_mass <= 1"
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
    speed_mps: float


_erf = np.frompyfunc(math.erf, 1, 1)


def _phi(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + _erf(x / math.sqrt(2.0)).astype(np.float64))


class _Ends(NamedTuple):
    """The moves of :meth:`GridFilter._move` that would cross a route's end: ``(M,)`` each."""

    src: np.ndarray  #: the cell the mass leaves
    tap: np.ndarray  #: the kernel's tap that moves it
    wrong: np.ndarray  #: where the shift over all routes put it (0 where it fell off the array)
    inside: np.ndarray  #: whether that place is a cell (False: the shift dropped it)
    right: np.ndarray  #: the route's end cell, where it belongs
    targets: np.ndarray  #: ``(U,)`` the distinct cells the corrections change
    fix: np.ndarray  #: ``(U, M)``: ``y[targets] += fix @ moved`` takes the moves back and re-gives them
    sources: np.ndarray  #: ``(V,)`` the distinct cells the mass leaves
    gather: np.ndarray  #: ``(V, M)`` ones: which moves leave each of ``sources``


class GridFilter:
    """HMM forward filter on a grid of cells along every route.

    Parameters
    ----------
    routes : ``(N,)`` route of each database row (the matcher's rows).
    positions : ``(N,)`` ground-truth position of each row, metres.
    config : :class:`FilterConfig`.
    row_weights : ``(N,)`` weight of each row's likelihood in ``(0, 1]`` (``None``: all 1);
        a site's grown passes weigh less than its surveyed ones (``docs/SITE.md``).
    """

    def __init__(self, routes: np.ndarray, positions: np.ndarray,
                 config: FilterConfig | None = None,
                 row_weights: np.ndarray | None = None) -> None:
        self.config = cfg = config or FilterConfig()
        self._weights = None
        if row_weights is not None:
            w = np.asarray(row_weights, np.float64)
            if w.shape != np.shape(positions) or not np.all((w > 0) & (w <= 1)):
                raise ConfigError(f"row weights of shape {w.shape}: need one weight in (0, 1] "
                                  f"per database row ({np.shape(positions)})")
            self._weights = None if np.all(w == 1) else w
        routes = np.asarray(routes, dtype=object)
        positions = np.asarray(positions, dtype=np.float64)
        first_seen: dict = {}  # one pass over the rows (a campus has a million)
        seen_i = np.fromiter((first_seen.setdefault(r, len(first_seen)) for r in routes),
                             np.int64, len(routes))
        self.route_names = sorted(first_seen)
        rank = {r: i for i, r in enumerate(self.route_names)}
        route_i = np.array([rank[r] for r in first_seen], np.int64)[seen_i]
        lengths = np.full(len(self.route_names), -np.inf)
        np.maximum.at(lengths, route_i, positions)
        self._sizes = [int(math.ceil(max(float(x), 0.0) / cfg.cell_m)) + 1 for x in lengths]
        self._offsets = list(np.r_[0, np.cumsum(self._sizes)[:-1]].astype(int).tolist())
        self.n_cells = int(sum(self._sizes))
        self.cell_route = np.repeat(np.arange(len(self.route_names)), self._sizes)
        self.cell_pos = np.concatenate([np.arange(n) * cfg.cell_m for n in self._sizes])
        local = np.clip(np.rint(positions / cfg.cell_m).astype(np.int64), 0, None)
        local = np.minimum(local, np.asarray(self._sizes)[route_i] - 1)
        row_cell = np.asarray(self._offsets)[route_i] + local
        self._order = np.argsort(row_cell, kind="stable")
        sorted_cells = row_cell[self._order]
        starts = np.flatnonzero(np.r_[True, sorted_cells[1:] != sorted_cells[:-1]])
        self._seg_starts = starts
        self._seg_cells = sorted_cells[starts]
        self._row_cell = row_cell
        self._seg_ends = np.r_[starts[1:], sorted_cells.size]
        self._cell_seg = np.full(self.n_cells, -1, np.int64)
        self._cell_seg[self._seg_cells] = np.arange(starts.size)
        # the config is frozen: the speeds and their prior are computed once
        self._speeds = np.linspace(0.0, cfg.v_max, int(cfg.n_speeds))
        self._speed_prior = self._make_speed_prior()
        self._ones = np.ones(self._speeds.size)  # (S,): a belief's cell masses are belief @ it
        self._kernels: dict = {}
        self._layouts: dict = {}
        self._mass_of = self._estimate_of = None
        self.reset()

    @property
    def speeds(self) -> np.ndarray:
        """``(S,)`` the speed values of the state, m/s."""
        return self._speeds.copy()

    @property
    def speed_prior(self) -> np.ndarray:
        """``(S,)`` prior over speeds: ``p_still`` standing, else about ``typical_speed``."""
        return self._speed_prior.copy()

    def _make_speed_prior(self) -> np.ndarray:
        cfg, v = self.config, self._speeds
        walk = np.exp(-0.5 * ((v - cfg.typical_speed) / cfg.typical_sigma) ** 2)
        walk[0] = 0.0
        prior = (1 - cfg.p_still) * walk / walk.sum()
        prior[0] += cfg.p_still
        return prior

    def reset(self) -> None:
        """Forget everything: uniform belief over cells, the speed prior over speeds; ``(C, S)``."""
        self.belief = np.tile(self._speed_prior / self.n_cells, (self.n_cells, 1))
        self.frames = 0
        self.elapsed_s = 0.0  #: seconds of the stream since the reset (the updates' ``dt``)

    # -- motion model ----------------------------------------------------
    def _motion(self, dt: float) -> tuple[np.ndarray, np.ndarray, int]:
        """For ``dt``: the speed transition ``(S, S)`` and the position kernels ``(S, L)``.

        ``kernels[s, j]`` is the probability of moving ``j - k_back`` cells at speed ``s``.
        """
        key = round(dt, 3)
        if key in self._kernels:
            return self._kernels[key]
        if len(self._kernels) >= 512:  # frame intervals jitter: keep the caches bounded
            self._kernels.clear()
            self._layouts.clear()
        cfg, v, c = self.config, self._speeds, self.config.cell_m
        dv = v[1] - v[0]
        sd = max(cfg.accel_sigma * math.sqrt(dt), 1e-3 * dv)
        pull = 1.0 - math.exp(-dt / cfg.revert_s) if cfg.revert_s > 0 else 0.0
        target = v + (cfg.typical_speed - v) * pull  # drift back towards walking
        trans = np.exp(-0.5 * ((v[None, :] - target[:, None]) / sd) ** 2)
        trans /= trans.sum(axis=1, keepdims=True)
        reset = 1.0 - math.exp(-cfg.speed_reset_per_s * dt)
        trans = (1 - reset) * trans + reset * self._speed_prior[None, :]
        # Blur: a cell-integrated Gaussian, symmetric so it keeps the mean.
        sigma = max(cfg.sigma_rate * math.sqrt(dt), 1e-3 * c)
        half = int(math.ceil(4 * sigma / c))
        edges = (np.arange(-half, half + 2) - 0.5) * c
        blur = np.diff(_phi(edges / sigma))
        blur /= blur.sum()
        k_back = half
        k_fwd = int(math.ceil(v[-1] * dt / c)) + half
        kernels = []
        for speed in v:
            # v*dt metres as a split between the two nearest cell offsets (exact mean)
            shift = speed * dt / c
            lo = int(math.floor(shift))
            frac = shift - lo
            k = np.zeros(k_back + k_fwd + 1)
            k[lo:lo + blur.size] += (1 - frac) * blur
            if frac > 0:
                k[lo + 1:lo + 1 + blur.size] += frac * blur
            kernels.append(k)
        self._kernels[key] = (trans, np.stack(kernels), k_back)
        return self._kernels[key]

    def motion_kernel(self, dt: float) -> tuple[np.ndarray, int]:
        """Cell offsets' probabilities in ``dt`` seconds, averaged over a uniform speed.

        Returns ``(kernel, k_back)``: ``kernel[j]`` is the probability of the
        offset ``j - k_back`` cells.
        """
        _, kernels, k_back = self._motion(max(0.0, float(dt)))
        return np.mean(kernels, axis=0), k_back

    def predict(self, dt: float, step_hz: float | None = None) -> None:
        """Move the belief forward by ``dt`` seconds of walking (and weigh by a cadence)."""
        out = self.transition(self.belief, dt, step_hz, total=1.0)  # a new array
        out *= 1.0 / out.sum()
        self.belief = out

    def transition(self, b: np.ndarray, dt: float, step_hz: float | None = None,
                   total: float | None = None) -> np.ndarray:
        """The motion model of :meth:`predict` applied to ``b (C, S)``, not normalised.

        A linear map of ``b``: the speed transition, the move along each route,
        the route switches, the re-initialisation (a share of ``b``'s total mass
        spread uniformly) and the cadence weights.  :meth:`transition_adjoint`
        is its transpose.  ``total`` is ``b``'s sum when known (``None``: summed here).
        """
        cfg = self.config
        dt = max(0.0, float(dt))
        trans, kernels, k_back = self._motion(dt)
        # the speed transition and the move keep each route's mass: its mass is b's
        cells = self._cell_mass() if b is self.belief else None
        out = self._move(b @ trans, kernels, k_back)  # a new array: scaled in place below
        e = 1.0 - math.exp(-cfg.reinit_per_s * dt)
        scale, per_cell = 1.0 - e, None
        n_routes = len(self._sizes)
        if n_routes > 1 and cfg.route_switch_per_s > 0:
            p = 1.0 - math.exp(-cfg.route_switch_per_s * dt)
            leaving = p * np.bincount(self.cell_route, minlength=n_routes,
                                      weights=out @ self._ones if cells is None else cells)
            sizes = np.asarray(self._sizes, dtype=np.float64) * out.shape[1]
            # each route receives the others' leaving mass, spread over its cells and speeds
            incoming = (leaving.sum() - leaving) / (n_routes - 1)
            per_cell = ((1.0 - e) * incoming / sizes)[self.cell_route]
            scale *= 1 - p
        # the switches keep the mass: the re-initialisation spreads a share of it all
        mass = out.sum() if total is None else total
        out *= scale
        if per_cell is not None:
            out += per_cell[:, None]
        out += ((e * mass / self.n_cells) * self._speed_prior)[None, :]
        w = self._cadence_weights(step_hz)
        if w is not None:
            out *= w[None, :]
        return out

    def transition_adjoint(self, y: np.ndarray, dt: float,
                           step_hz: float | None = None) -> np.ndarray:
        """The transpose of :meth:`transition` applied to ``y (C, S)``.

        ``<transition(x), y> = <x, transition_adjoint(y)>`` for every ``x``:
        the backward step of forward-backward smoothing
        (:mod:`edge.localize.smoother`).
        """
        cfg = self.config
        dt = max(0.0, float(dt))
        trans, kernels, k_back = self._motion(dt)
        w = self._cadence_weights(step_hz)
        z = np.asarray(y, np.float64) if w is None else y * w[None, :]
        e = 1.0 - math.exp(-cfg.reinit_per_s * dt)
        spread = float((z * self._speed_prior[None, :]).sum()) * e / self.n_cells
        z = (1.0 - e) * z
        n_routes = len(self._sizes)
        if n_routes > 1 and cfg.route_switch_per_s > 0:
            p = 1.0 - math.exp(-cfg.route_switch_per_s * dt)
            sizes = np.asarray(self._sizes, dtype=np.float64) * z.shape[1]
            mean = np.bincount(self.cell_route, weights=z @ self._ones, minlength=n_routes) / sizes
            others = (mean.sum() - mean) * p / (n_routes - 1)
            z = z * (1 - p) + others[self.cell_route][:, None]
        back = self._move_adjoint(z, kernels, k_back)
        return back @ trans.T + spread

    def _ends(self, k_back: int, span: int) -> _Ends:
        """The moves of :meth:`_move` that cross a route's end, for kernels of ``span + 1`` taps."""
        key = (k_back, span)
        if key not in self._layouts:
            src, tap, wrong, right = [], [], [], []
            for off, n in zip(self._offsets, self._sizes, strict=True):
                for j in range(span + 1):
                    d = j - k_back
                    local = np.arange(n)
                    out = local[(local + d < 0) | (local + d >= n)]
                    src.append(off + out)
                    tap.append(np.full(out.size, j))
                    wrong.append(off + out + d)
                    right.append(np.where(out + d < 0, off, off + n - 1))
            src, tap, wrong, right = (np.concatenate(a).astype(np.int64)
                                      for a in (src, tap, wrong, right))
            inside = (wrong >= 0) & (wrong < self.n_cells)
            # dense (few-cell) forms of the scattered sums: no np.add.at in the frame's loop
            targets = np.unique(np.r_[wrong[inside], right])
            fix = np.zeros((targets.size, src.size))
            moves = np.arange(src.size)
            np.add.at(fix, (np.searchsorted(targets, wrong[inside]), moves[inside]), -1.0)
            np.add.at(fix, (np.searchsorted(targets, right), moves), 1.0)
            sources = np.unique(src)
            gather = np.zeros((sources.size, src.size))
            gather[np.searchsorted(sources, src), moves] = 1.0
            self._layouts[key] = _Ends(src, tap, np.where(inside, wrong, 0), inside, right,
                                       targets, fix, sources, gather)
        return self._layouts[key]

    def _move(self, b: np.ndarray, kernels: np.ndarray, k_back: int) -> np.ndarray:
        """``b (C, S)`` with each speed's mass moved along its route by ``kernels (S, L)``.

        Cell ``i`` at speed ``s`` sends ``kernels[s, j]`` of its mass to cell
        ``i + j - k_back`` of its route; mass past a route's ends stays in its
        end cells.  The ``L`` shifts run over all routes at once, as if they
        were one; then the few moves that crossed a route's end
        (:meth:`_ends`) are taken back from where they landed and given to the
        end cell instead.
        """
        span = kernels.shape[1] - 1
        # one convolution a speed over all routes at once (np.convolve: half the time of
        # the shifted products); y[i] = sum_j kernels[s, j] b[i - (j - k_back)] = full[i + k_back]
        y = np.empty_like(b)
        by_speed = np.ascontiguousarray(b.T)  # (S, C)
        n = b.shape[0]
        for s in range(b.shape[1]):
            y[:, s] = np.convolve(by_speed[s], kernels[s])[k_back:k_back + n]
        ends = self._ends(k_back, span)
        moved = b[ends.src] * kernels[:, ends.tap].T  # (M, S)
        y[ends.targets] += ends.fix @ moved
        return y

    def _move_adjoint(self, z: np.ndarray, kernels: np.ndarray, k_back: int) -> np.ndarray:
        """The transpose of :meth:`_move`: ``out[i, s] = sum_j kernels[s, j] z[clip(i + j - k_back), s]``
        along each route (``z (C, S)``; a route's end cells stand for what lies past them)."""
        span = kernels.shape[1] - 1
        y = z * kernels[:, k_back]
        for j in range(span + 1):
            d = j - k_back
            if d > 0:
                y[:-d] += z[d:] * kernels[:, j]
            elif d < 0:
                y[-d:] += z[:d] * kernels[:, j]
        ends = self._ends(k_back, span)
        k = kernels[:, ends.tap].T  # (M, S)
        read = np.where(ends.inside[:, None], z[ends.wrong], 0.0)
        y[ends.sources] += ends.gather @ (k * (z[ends.right] - read))
        return y

    def _cadence_weights(self, step_hz: float | None) -> np.ndarray | None:
        """``(S,)`` weights of the speeds given a step frequency (``None`` without one)."""
        if step_hz is None:
            return None
        cfg = self.config
        measured = float(step_hz) * cfg.step_length_m
        return np.exp(-0.5 * ((self._speeds - measured) / cfg.speed_sigma) ** 2) + 1e-3

    # -- measurement -----------------------------------------------------
    def cell_likelihoods(self, scores: np.ndarray, rows: np.ndarray | None = None,
                         reference: float | None = None,
                         spread: float | None = None) -> np.ndarray:
        """``(C,)`` likelihood per cell from the ``(N,)`` scores of the database rows.

        With ``rows``, only ``scores[rows]`` were scored (a windowed query,
        :mod:`edge.index.windowed`): their likelihoods are normalised by
        ``reference`` (the score of a median row of the whole index; ``None``:
        the scored rows' own median) and ``spread`` (the best row's margin
        over it; ``None``: the scored rows' best), cells holding only unscored rows get the
        likelihood of a median row, ``exp(-sharpness)`` (``0`` without a
        ``reference``), and every cell the floor.  Without ``rows`` every row
        was scored; ``reference`` (``None``: the scores' median) and
        ``spread`` (``None``: best minus reference) normalise them the same way.
        A cell's likelihood is its best row's (:func:`edge.index.query.likelihoods`
        is increasing in the score, so only the best score of each cell is mapped).
        """
        sharp = self.config.sharpness
        if rows is None:
            s = np.asarray(scores, np.float64)
            ref = float(np.median(s)) if reference is None else float(reference)
            spread = float(s.max()) - ref if spread is None else float(spread)
            if self._weights is not None and likelihood_spread_ok(spread) and sharp > 0:
                # a weight w on a row's likelihood is a shift of log(w) / sharpness in its
                # normalised score, so the cells' best rows are still found on the scores
                s = s + np.log(self._weights) * (spread / sharp)
            best = np.full(self.n_cells, -np.inf)
            best[self._seg_cells] = np.maximum.reduceat(s[self._order], self._seg_starts)
            if likelihood_spread_ok(spread):
                per_cell = likelihoods(best, sharp, ref, spread)
                per_cell[~np.isfinite(best)] = 0.0  # cells without rows, rows not scored
            else:
                per_cell = np.zeros(self.n_cells)
                per_cell[self._seg_cells] = 1.0
            return per_cell + self.config.floor
        rows = np.asarray(rows, np.int64)
        s = np.asarray(scores, np.float64)[rows]
        if reference is None:
            lik = likelihoods(s, sharp)
            background = 0.0
        else:
            spread = s.max() - reference if spread is None else spread
            lik = likelihoods(s, sharp, reference, spread)
            background = math.exp(-sharp) if likelihood_spread_ok(spread) else 1.0
        if self._weights is not None:
            lik = lik * self._weights[rows]
        per_cell = np.zeros(self.n_cells)
        per_cell[self._seg_cells] = background
        cells = self._row_cell[rows]
        scored = np.zeros(self.n_cells)
        np.maximum.at(scored, cells, lik)
        per_cell[cells] = scored[cells]
        return per_cell + self.config.floor

    def window_rows(self, mass: float = 0.99, margin_m: float = 1.0) -> np.ndarray:
        """Database rows of the cells holding ``mass`` of the belief, widened by ``margin_m``.

        The most probable cells are taken until they hold ``mass`` of the
        belief; the window is then widened by ``margin_m`` metres on each side
        along its route (the frame's motion).  Rows come in cell order.
        """
        cells = self._cell_mass()
        order = _heaviest_first(cells, mass * cells.sum())
        n = int(np.searchsorted(np.cumsum(cells[order]), mass * cells.sum())) + 1
        keep = np.zeros(self.n_cells, bool)
        keep[order[:min(n, self.n_cells)]] = True
        grown = keep.copy()
        for shift in range(1, int(math.ceil(margin_m / self.config.cell_m)) + 1):
            same = self.cell_route[shift:] == self.cell_route[:-shift]
            grown[shift:] |= keep[:-shift] & same
            grown[:-shift] |= keep[shift:] & same
        seg = self._cell_seg[grown]
        seg = seg[seg >= 0]
        lo, hi = self._seg_starts[seg], self._seg_ends[seg]
        lens = hi - lo
        at = np.arange(int(lens.sum())) + np.repeat(lo - (np.cumsum(lens) - lens), lens)
        return self._order[at]

    def heaviest_rows(self, n_rows: int) -> np.ndarray:
        """``(<= n_rows,) int64`` database rows of the belief's heaviest cells, heaviest first.

        The rows whose likelihoods weigh most in the next update: a full search
        scores them exactly (:class:`edge.index.windowed.WindowedMatcher`'s
        ``belief_rows``).  Cells are taken by decreasing mass until they hold
        ``n_rows`` rows (the last cell's rows cut to fit); fewer come back when the
        cells with mass hold fewer.
        """
        n_rows = int(n_rows)
        if n_rows <= 0:
            return np.zeros(0, np.int64)
        cells = self._cell_mass()
        k = min(self.n_cells, n_rows)
        top = np.argpartition(-cells, k - 1)[:k] if k < self.n_cells else np.arange(k)
        top = top[np.argsort(-cells[top], kind="stable")]
        seg = self._cell_seg[top]
        seg = seg[seg >= 0]
        lo, hi = self._seg_starts[seg], self._seg_ends[seg]
        lens = hi - lo
        at = np.arange(int(lens.sum())) + np.repeat(lo - (np.cumsum(lens) - lens), lens)
        return self._order[at[:n_rows]].astype(np.int64)

    def update(self, scores: np.ndarray, dt: float | None = None,
               step_hz: float | None = None, rows: np.ndarray | None = None,
               reference: float | None = None, spread: float | None = None) -> FilterEstimate:
        """One frame: predict by ``dt`` seconds (skipped on the first frame), then weigh by ``scores``.

        ``rows``, ``reference``, ``spread``: a windowed query's (:meth:`cell_likelihoods`).
        """
        if self.frames > 0 and dt is not None:
            self.predict(dt, step_hz)
            self.elapsed_s += max(0.0, float(dt))
        post = self.belief * self.cell_likelihoods(scores, rows, reference, spread)[:, None]
        total = post.sum()
        if total > 0 and np.isfinite(total):
            post *= 1.0 / total
            self.belief = post
        self.frames += 1
        return self.estimate()

    def _cell_mass(self) -> np.ndarray:
        """``(C,)`` the belief's mass per cell (kept until the belief is replaced)."""
        if self._mass_of is not self.belief:
            # a product with ones: NumPy's sum along the short speed axis is ten times slower
            self._mass, self._mass_of = self.belief @ self._ones, self.belief
        return self._mass

    def estimate(self) -> FilterEstimate:
        """Route, position, uncertainty, convergence and speed of the current belief.

        Computed once per belief: the belief is replaced, never changed in
        place, by :meth:`predict`, :meth:`update` and :meth:`reset`.
        """
        if self._estimate_of is not self.belief:
            self._estimate, self._estimate_of = self._estimate_now(), self.belief
        return self._estimate

    def _estimate_now(self) -> FilterEstimate:
        cfg = self.config
        cells = self._cell_mass()
        mass = np.bincount(self.cell_route, weights=cells, minlength=len(self._sizes))
        r = int(np.argmax(mass))
        off, n = self._offsets[r], self._sizes[r]
        b = cells[off:off + n]
        x = self.cell_pos[off:off + n]
        mode = x[int(np.argmax(b))]
        near = np.abs(x - mode) <= cfg.mode_window_m
        est = float((b[near] * x[near]).sum() / b[near].sum())
        unc = float(np.sqrt((b * (x - est) ** 2).sum() / b.sum()))
        within = float(b[np.abs(x - est) <= cfg.converge_radius_m].sum())
        route_speeds = self.belief[off:off + n].sum(axis=0)
        speed = float((route_speeds * self._speeds).sum() / route_speeds.sum())
        return FilterEstimate(self.route_names[r], est, unc,
                              bool(within >= cfg.converge_mass), float(mass[r]), speed)


def _heaviest_first(cells: np.ndarray, target: float) -> np.ndarray:
    """Indices of ``cells`` by decreasing mass, at least until they hold ``target``.

    The heaviest few are found by partition first (a converged belief holds
    its mass in a few dozen cells); only a spread belief sorts every cell.
    """
    k = 64
    while k < cells.size:
        top = np.argpartition(-cells, k)[:k]
        top = top[np.argsort(-cells[top], kind="stable")]
        if cells[top].sum() >= target:
            return top
        k *= 4
    return np.argsort(-cells, kind="stable")
