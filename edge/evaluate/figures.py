"""Figures of an evaluation, from ``results.json`` and the cached match files.

- :func:`plot_cdfs`: mean bootstrap CDF of the error for every row (paper Fig. 8);
- :func:`plot_settings`: one row's CDFs for all / same-device / cross-device
  databases, with and without the temporal filter;
- :func:`plot_kernel`: a query pass's kernel against its database (paper Fig. 7);
- :func:`plot_trajectories`: estimated against true position along one pass for
  the best and the worst method, and the best across devices (paper Fig. 9).

Each takes the results dict and an output ``.png`` path and returns the path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.atomic import atomic_path
from edge.evaluate.cache import load_npz
from edge.evaluate.protocol import BIN_CENTRES_CM


def _save(fig, path) -> None:
    """Write ``fig`` to ``path`` (PNG, 120 dpi) atomically and close it."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        _plt().close(fig)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def ok_rows(results: dict) -> list[dict]:
    """Rows that ran, with the ``all`` setting summarised (fast-path rows are in the report's own table)."""
    return [r for r in results["rows"] if r.get("status") == "ok" and "all" in r.get("settings", {})
            and not r.get("fast")]


def ranked(results: dict) -> list[dict]:
    """Rows that ran, best (lowest mean error, database ``all``) first, RANDOM excluded."""
    rows = [r for r in ok_rows(results) if r["method"] != "random"]
    return sorted(rows, key=lambda r: r["settings"]["all"]["mean_cm"])


#: One colour per descriptor (line style tells the scoring), so 12 rows stay distinguishable.
METHOD_COLOURS = {"sf_gabor": "C0", "st_gauss": "C1", "st_gabor": "C2", "dsift": "C3",
                  "hog3d": "C4", "lw_color": "C5", "random": "0.4"}
SCORING_STYLES = {"chi2": "-", "hellinger": "--", "euclidean": "-.", "random": ":"}


def plot_cdfs(results: dict, path: Path, setting: str = "all") -> Path:
    """CDF of the localization error (0 to 50 m) of every row, like the paper's Fig. 8."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 5.2))
    inset = ax.inset_axes([0.55, 0.08, 0.42, 0.5])
    x = BIN_CENTRES_CM / 100.0
    for r in ok_rows(results):
        s = r["settings"].get(setting)
        if not s:
            continue
        style = dict(ls=SCORING_STYLES[r["scoring"]], color=METHOD_COLOURS.get(r["method"], "k"))
        ax.plot(x, s["cdf"], lw=1.6, **style,
                label=f"{r['label']} (AUC {s['auc_min']:.2f}-{s['auc_max']:.2f})")
        inset.plot(x, s["cdf"], lw=1.2, **style)
    ax.set_xlabel("localization error |e| (m)")
    ax.set_ylabel("P(error <= |e|)")
    ax.set_xlim(0, 50)
    ax.set_ylim(0, 1.01)
    ax.grid(alpha=0.3)
    ax.set_title(f"Error CDF, mean of bootstrap runs (database: {setting})")
    ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    inset.set_xlim(0, 5)
    inset.set_ylim(0, 1)
    inset.grid(alpha=0.3)
    inset.set_title("first 5 m", fontsize=7)
    inset.tick_params(labelsize=6)
    fig.tight_layout()
    _save(fig, path)
    return path


def plot_settings(results: dict, path: Path, label: str) -> Path:
    """CDFs of one row for each database setting, with and without the filter."""
    plt = _plt()
    row = next(r for r in ok_rows(results) if r["label"] == label)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    x = BIN_CENTRES_CM / 100.0
    colours = {"all": "C0", "same": "C2", "cross": "C3"}
    for name, s in row["settings"].items():
        base, _, filt = name.partition("+")
        ax.plot(x, s["cdf"], "--" if filt else "-", color=colours[base],
                label=f"{base}{' + filter' if filt else ''}: mean {s['mean_cm']:.0f} cm")
    ax.set_xlim(0, 20)
    ax.set_ylim(0, 1.01)
    ax.set_xlabel("localization error |e| (m)")
    ax.set_ylabel("P(error <= |e|)")
    ax.set_title(f"{label}: same- and cross-device databases, temporal filter")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    _save(fig, path)
    return path


def _match_of(row: dict, query: str) -> dict:
    m = next(m for m in row["matches"] if m["query"] == query)
    return load_npz(m["path"])


def plot_kernel(results: dict, path: Path, label: str) -> Path | None:
    """The kernel of the evaluation's kernel query pass under ``label`` (paper Fig. 7)."""
    plt = _plt()
    row = next(r for r in ok_rows(results) if r["label"] == label)
    query = results["meta"]["kernel_query"]
    z = _match_of(row, query)
    if "kernel" not in z:
        return None
    K = z["kernel"].astype(np.float32)
    fig, ax = plt.subplots(figsize=(9, 3.8))
    im = ax.imshow(K, aspect="auto", cmap="viridis", interpolation="nearest")
    bounds = np.flatnonzero(np.diff(z["db_pass"])) + 0.5
    for b in bounds:
        ax.axvline(b, color="w", lw=0.6)
    centres = [(a + b) / 2 for a, b in zip(np.r_[-0.5, bounds], np.r_[bounds, len(z["db_pass"]) - 0.5], strict=True)]
    ax.set_xticks(centres)
    ax.set_xticklabels([str(s) for s in z["db_ids"]], fontsize=7, rotation=20)
    ax.set_ylabel(f"query frame ({query})")
    ax.set_xlabel("database frames, by pass")
    ax.set_title(f"{label} kernel: query {query} against the other passes of its route")
    fig.colorbar(im, ax=ax, fraction=0.03)
    fig.tight_layout()
    _save(fig, path)
    return path


def plot_trajectories(results: dict, path: Path) -> Path | None:
    """Estimated vs true position along one pass: best (same and cross device) and worst."""
    plt = _plt()
    rows = ranked(results)
    if not rows:
        return None
    best, worst = rows[0], rows[-1]
    query = results["meta"]["kernel_query"]
    panels = [(best, "same", "best method, same device"),
              (best, "cross", "best method, cross device"),
              (worst, "all", "worst method, all passes")]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 8.5), sharex=True)
    for ax, (row, setting, what) in zip(axes, panels, strict=True):
        z = _match_of(row, query)
        t = np.arange(len(z["q_pos"]))
        ax.plot(t, z["q_pos"], "k-", lw=1.5, label="ground truth")
        best_idx = z[f"best_{setting}"]
        if best_idx[0] >= 0:
            est = z["db_pos"][best_idx]
            err = np.abs(est - z["q_pos"]).mean() * 100
            ax.plot(t, est, ".", ms=3, color="C3", label=f"best match (mean error {err:.0f} cm)")
            if f"fest_{setting}" in z:
                ferr = np.abs(z[f"fest_{setting}"] - z["q_pos"]).mean() * 100
                ax.plot(t, z[f"fest_{setting}"], "-", color="C0", lw=1,
                        label=f"temporal filter ({ferr:.0f} cm)")
        else:
            ax.text(0.5, 0.5, f"no {setting}-device passes in the database", transform=ax.transAxes,
                    ha="center")
        ax.set_ylabel("position (m)")
        ax.set_title(f"{row['label']} - {what} - query {query}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[-1].set_xlabel("query frame")
    fig.tight_layout()
    _save(fig, path)
    return path
