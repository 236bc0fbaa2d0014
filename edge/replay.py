"""Replay a recorded pass through the live pipeline and measure its error.

``edge replay PASS --index FILE --model MODEL`` pushes the pass's thumbnails
one by one into the same :class:`~edge.localize.pipeline.Localizer` that
``edge localize`` runs on a camera (StreamEncoder -> query -> filter), as
fast as possible or at the recording's own pace (``realtime``), and compares
every estimate with the pass's ground truth.

``query`` chooses how the index is searched (:mod:`edge.index.choose`):
``"exact"`` (the default, every row scored exactly: the paper's protocol),
``"projected"`` or ``"windowed"`` (the fast queries of chi2-scored models);
the summary names it, and for a windowed query gives the share of frames
that were searched in full.

Where the pass has IMU samples, each frame's walking cadence
(:func:`edge.localize.cadence.step_cadence`) goes to the filter as a
measurement of speed, as it would live.

Errors are ``|estimate - truth|`` in metres, over the frames whose route
was recognised correctly; ``within_1m`` counts a frame on a wrong route as
not within.  A model whose vocabulary was trained on the replayed pass is
refused (:func:`edge.vocab.model.ensure_not_trained_on`); if the index holds
the replayed pass itself, its frames are left out of the search.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edge.errors import EvaluationError


@dataclass
class ReplayResult:
    """Per-frame estimates of one replayed pass, and their summary.

    Arrays are ``(N,)``, one entry per frame, positions in metres.
    """

    pass_id: str
    route: str
    filtered: bool
    t: np.ndarray
    truth: np.ndarray
    estimate: np.ndarray
    est_route: np.ndarray
    uncertainty: np.ndarray
    converged: np.ndarray
    match_position: np.ndarray
    latency: np.ndarray
    seconds: float
    excluded_self: bool = False
    cadence_share: float = 0.0
    query: str = "exact"
    full_search_share: float = 1.0
    summary: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.summary = summarise(self)


def summarise(r: ReplayResult) -> dict:
    """mean/median/p90 error (m), share within 1 m, route accuracy, fps, latency (ms), and the
    query (``"exact"``, ``"projected"``, ``"windowed"``) with the share of frames searched in full."""
    ok = r.est_route == r.route
    err = np.abs(r.estimate - r.truth)
    good = err[ok]
    n = len(r.truth)
    return {
        "pass": r.pass_id, "route": r.route, "filter": r.filtered, "query": r.query,
        "full_search_share": r.full_search_share, "frames": n,
        "mean_m": float(good.mean()) if good.size else float("nan"),
        "median_m": float(np.median(good)) if good.size else float("nan"),
        "p90_m": float(np.percentile(good, 90)) if good.size else float("nan"),
        "within_1m": float(np.sum(ok & (err <= 1.0)) / n),
        "route_accuracy": float(ok.mean()),
        "converged": float(np.mean(r.converged)) if r.filtered else float("nan"),
        "imu_cadence": r.cadence_share,
        "fps": n / r.seconds if r.seconds > 0 else float("inf"),
        "latency_ms_median": float(np.median(r.latency) * 1e3),
        "latency_ms_p90": float(np.percentile(r.latency, 90) * 1e3),
    }


def replay_reader(reader, localizer, realtime: bool = False, chunk: int = 128,
                  excluded_self: bool = False, clock=None, truth=None) -> ReplayResult:
    """Replay an open pass ``reader`` through ``localizer`` (reset first).

    ``truth``: ``(N,)`` ground truth in metres (default: the pass's own, which
    must be metric).
    """
    from edge.hardware.clock import SystemClock
    from edge.localize.cadence import step_cadence

    clock = clock or SystemClock()
    truth = reader.positions() if truth is None else np.asarray(truth, dtype=np.float64)
    times = reader.times()
    n = len(reader)
    imu_t, imu_acc, _ = reader.imu()
    cadence = [step_cadence(imu_t, imu_acc, float(t)) for t in times] if imu_t.size else [None] * n
    localizer.reset()
    searches = _search_counts(localizer.matcher)
    estimates = []
    start_wall = clock.monotonic()
    for lo in range(0, n, chunk):
        thumbs = reader.thumbnails(np.arange(lo, min(lo + chunk, n)))
        for j, thumb in enumerate(thumbs):
            i = lo + j
            if realtime:
                clock.sleep(start_wall + (times[i] - times[0]) - clock.monotonic())
            estimates += localizer.push(thumb, float(times[i]), step_hz=cadence[i])
    estimates += localizer.flush()
    seconds = clock.monotonic() - start_wall
    full, windowed = (b - a for a, b in zip(searches, _search_counts(localizer.matcher), strict=True))
    if len(estimates) != n:
        raise EvaluationError(f"replay of {reader.path} gave {len(estimates)} estimates for {n} frames")
    estimates.sort(key=lambda e: e.frame)
    return ReplayResult(
        pass_id=str(reader.meta.get("pass_id")), route=str(reader.meta.get("route")),
        filtered=localizer.filter is not None, t=times - times[0], truth=truth,
        estimate=np.array([e.position_m for e in estimates]),
        est_route=np.array([e.route for e in estimates], dtype=object),
        uncertainty=np.array([np.nan if e.uncertainty_m is None else e.uncertainty_m
                              for e in estimates]),
        converged=np.array([bool(e.converged) for e in estimates]),
        match_position=np.array([e.match_position_m for e in estimates]),
        latency=np.array([e.latency_s for e in estimates]),
        seconds=seconds, excluded_self=excluded_self,
        cadence_share=float(np.mean([c is not None for c in cadence])),
        query=localizer.query,
        full_search_share=full / (full + windowed) if full + windowed else 1.0,
    )


def _search_counts(matcher) -> tuple[int, int]:
    """``(full, windowed)`` searches a windowed matcher has made so far; ``(0, 0)`` for others."""
    return int(getattr(matcher, "full_searches", 0)), int(getattr(matcher, "window_searches", 0))


def replay(pass_path: str | Path, index_path: str | Path, model, use_filter: bool = True,
           realtime: bool = False, route: str | None = None, filter_config=None,
           threads: int = 1, query: str = "exact", metres_per_frame: float | None = None,
           route_length: float | None = None) -> ReplayResult:
    """Replay the pass at ``pass_path`` against the index with encoder ``model`` (path or Encoder).

    ``query``: ``"exact"``, ``"projected"`` or ``"windowed"`` (:mod:`edge.index.choose`).
    A pass with ground truth in frames gets metres from ``metres_per_frame``
    or ``route_length`` (:func:`edge.index.build.frame_scale`), by default from
    how the index placed the indexed passes of its route (:func:`index_frame_scale`).
    """
    from edge.graphs.runtime import load_encoder
    from edge.index.build import read_pass_for_index
    from edge.index.choose import check_query
    from edge.index.store import open_index
    from edge.localize.pipeline import Localizer
    from edge.vocab.model import ensure_not_trained_on

    encoder = load_encoder(model, threads=threads) if isinstance(model, str | Path) else model
    meta = getattr(encoder, "meta", {}) or {}
    check_query(query, meta.get("scoring"), meta.get("encoding"), meta.get("method"),
                use_filter=use_filter, model=getattr(encoder, "path", None))
    if metres_per_frame is None and route_length is None:
        metres_per_frame, route_length = index_frame_scale(index_path, pass_path)
    reader, truth = read_pass_for_index(pass_path, metres_per_frame, route_length)
    with reader:
        pass_id = str(reader.meta.get("pass_id") or Path(pass_path).stem)
        ensure_not_trained_on(encoder, pass_id)
        with open_index(index_path) as ix:
            in_index = ix.pass_row(pass_id) is not None
        loc = Localizer.from_index(index_path, encoder, route=route, use_filter=use_filter,
                                   filter_config=filter_config, query=query,
                                   exclude_passes=[pass_id] if in_index else [])
        return replay_reader(reader, loc, realtime=realtime, excluded_self=in_index, truth=truth)


def index_frame_scale(index_path, pass_path) -> tuple[float | None, float | None]:
    """``(metres_per_frame, route_length)`` the index placed the frame passes of a pass's route with.

    ``(None, None)`` for a metric pass, or when the index holds no frame pass
    of that route or its passes disagree (then the pass is refused, naming
    the options).
    """
    import json

    from edge.index.store import open_index
    from edge.passes import open_pass

    with open_pass(pass_path) as reader:
        if reader.meta.get("position_unit", "m") != "frame":
            return None, None
        route = reader.meta.get("route")
    with open_index(index_path) as ix:
        rows = ix.passes(route) if route else []
    scales = set()
    for row in rows:
        try:
            placed = json.loads(row["meta_json"]).get("positions_from_frames")
        except (TypeError, ValueError):
            placed = None
        if placed:
            scales.add((None, placed["route_length_m"]) if placed.get("route_length_m")
                       else (placed.get("metres_per_frame"), None))
    return scales.pop() if len(scales) == 1 else (None, None)


def format_table(results: list[ReplayResult]) -> str:
    """The summary of several replays as an aligned text table."""
    cols = [("filter", "{}", 6), ("query", "{}", 9), ("frames", "{:d}", 6),
            ("mean_m", "{:.2f}", 7), ("median_m", "{:.2f}", 8), ("p90_m", "{:.2f}", 6),
            ("within_1m", "{:.1%}", 9), ("route_accuracy", "{:.1%}", 14), ("fps", "{:.1f}", 6),
            ("latency_ms_median", "{:.1f}", 17)]
    head = "  ".join(f"{c:>{w}}" for c, _, w in cols)
    lines = [head, "-" * len(head)]
    for r in results:
        s = dict(r.summary, filter="on" if r.filtered else "off")
        lines.append("  ".join(f"{f.format(s[c]):>{w}}" for c, f, w in cols))
    return "\n".join(lines)


def plot_replays(results: list[ReplayResult], out: str | Path, title: str | None = None,
                 true_positions: np.ndarray | None = None) -> Path:
    """PNG of estimated against true position over time (and the error), one panel pair.

    ``true_positions`` ``(N,)`` (a synthetic pass's simulated truth, metres) is
    drawn too, to show how far the wheel's ground truth itself is off.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1.4]})
    first = results[0]
    ax.plot(first.t, first.truth, color="black", lw=2, label="ground truth (wheel)")
    if true_positions is not None and len(true_positions) == len(first.t):
        ax.plot(first.t, true_positions, color="grey", lw=1.2, ls="--",
                label="simulated true position")
    colours = {False: "tab:orange", True: "tab:blue"}
    for r in results:
        c = colours[r.filtered]
        wrong = r.est_route != r.route
        if r.filtered:
            ax.plot(r.t, r.estimate, color=c, lw=1.5, label="filtered estimate")
            unc = np.nan_to_num(r.uncertainty, nan=0.0)
            ax.fill_between(r.t, r.estimate - unc, r.estimate + unc, color=c, alpha=0.2,
                            lw=0, label="filter uncertainty (RMS)")
        else:
            ax.scatter(r.t, r.estimate, s=6, color=c, alpha=0.6, label="single frame (paper)")
        if wrong.any():
            ax.scatter(r.t[wrong], r.estimate[wrong], s=14, marker="x", color="red",
                       label=f"wrong route ({'filtered' if r.filtered else 'single'})")
        err = np.where(wrong, np.nan, np.abs(r.estimate - r.truth))
        s = r.summary
        ax2.plot(r.t, err, color=c, lw=1,
                 label=f"{'filtered' if r.filtered else 'single frame'}: median "
                       f"{s['median_m']:.2f} m, p90 {s['p90_m']:.2f} m")
    ax.set_ylabel("position along route (m)")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(title or f"replay of {first.pass_id} (route {first.route})")
    ax2.set_xlabel("time since the first frame (s)")
    ax2.set_ylabel("error (m)")
    ax2.set_yscale("symlog", linthresh=1.0)
    ax2.grid(alpha=0.3)
    ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    from edge.atomic import atomic_path

    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return out
