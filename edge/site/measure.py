"""How much growing a site helps: errors of replays against a walk's simulated truth, and a figure.

Used by ``make grow`` (``tools/grow_demo.py``, docs/SITE.md).  A frame's
error is ``|estimate - truth|`` in metres when its route is right; a frame
put on the wrong route counts as far off as its own corridor is long (it
could be anywhere on it), so an index that stops confusing corridors is
credited for it and one that starts is charged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def frame_errors(estimate: np.ndarray, est_route: np.ndarray, route: str,
                 truth: np.ndarray, route_length_m: float) -> np.ndarray:
    """``(N,)`` per-frame errors, metres (wrong route: ``route_length_m``)."""
    err = np.abs(np.asarray(estimate, np.float64) - np.asarray(truth, np.float64))
    return np.where(np.asarray(est_route, dtype=object) == route, err, float(route_length_m))


def plot_error_cdfs(curves: dict[str, np.ndarray], out: str | Path, title: str) -> Path:
    """PNG of the empirical CDFs of ``{label: errors (N,)}``, metres on a log axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 5))
    styles = {"before": "--", "after": "-"}
    for label, errors in curves.items():
        e = np.sort(np.maximum(np.asarray(errors, np.float64), 0.01))
        style = next((s for k, s in styles.items() if label.startswith(k)), "-")
        ax.step(e, np.arange(1, e.size + 1) / e.size, where="post", ls=style, lw=1.6,
                label=f"{label} (mean {np.mean(errors):.2f} m)")
    ax.set_xscale("log")
    ax.set_xlabel("error against the simulated truth (m); a wrong corridor counts its length")
    ax.set_ylabel("share of frames")
    ax.set_ylim(0, 1)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    tmp = out.with_name(out.name + ".tmp")
    fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    tmp.replace(out)
    return out
