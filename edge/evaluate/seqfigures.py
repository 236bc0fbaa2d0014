"""Figures of a place-recognition run between two sequences (``edge evaluate --sequences``).

From ``sequence_results.json`` and the per-row ``curves/<row>.npz`` of
:mod:`edge.evaluate.sequences`:

- :func:`plot_pr_curves`: precision against recall of every row, single
  frame, temporal filter and SeqSLAM side by side;
- :func:`plot_recall_at_n`: recall@N for N = 1 .. 25, the same three panels;
- :func:`plot_similarity`: the similarity matrix (queries x references) of
  the best row with the ground truth's correct pairs drawn over it.

Each writes a PNG atomically (:func:`edge.atomic.atomic_path`) and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.atomic import atomic_path
from edge.evaluate.cache import load_npz
from edge.evaluate.figures import METHOD_COLOURS, SCORING_STYLES

#: Panel titles of the three ways a similarity matrix is judged.
VARIANT_TITLES = {"single": "single frame", "filter": "temporal filter",
                  "seqslam": "SeqSLAM (ds frames)"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        _plt().close(fig)
    return Path(path)


def ok_rows(results: dict) -> list[dict]:
    """The rows that ran."""
    return [r for r in results["rows"] if r.get("status") == "ok"]


def best_row(results: dict) -> dict | None:
    """The row of highest single-frame recall@1 (RANDOM only when nothing else ran)."""
    rows = ok_rows(results)
    real = [r for r in rows if r.get("method") != "random"] or rows
    return max(real, key=lambda r: r["single"]["recall@1"]) if real else None


def _style(row: dict) -> dict:
    return {"color": METHOD_COLOURS.get(row.get("method"), "k"),
            "ls": SCORING_STYLES.get(row.get("scoring"), "-")}


def _panels(results: dict, title: str):
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), sharey=True)
    seqslam = results["meta"].get("seqslam", {}).get("length", "")
    for ax, name in zip(axes, VARIANT_TITLES.values(), strict=True):
        ax.set_title(name.replace("ds", f"ds = {seqslam}"))
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig, axes


def plot_pr_curves(results: dict, path: Path) -> Path:
    """Precision-recall curves of best-match claims, every row, three panels."""
    fig, axes = _panels(results, "Precision-recall of best-match claims")
    for row in ok_rows(results):
        z = load_npz(Path(row["curves"]))
        for ax, variant in zip(axes, VARIANT_TITLES, strict=True):
            ax.plot(z[f"{variant}_recall"], z[f"{variant}_precision"], lw=1.3, **_style(row),
                    label=f"{row['label']} ({row[variant]['pr_auc']:.3f})")
    for ax in axes:
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("recall")
        ax.legend(fontsize=6.5, loc="upper right", title="PR AUC", title_fontsize=7)
    axes[0].set_ylabel("precision")
    fig.tight_layout()
    return _save(fig, path)


def plot_recall_at_n(results: dict, path: Path) -> Path:
    """recall@N (N = 1 .. 25) of every row, three panels."""
    fig, axes = _panels(results, "recall@N")
    for row in ok_rows(results):
        for ax, variant in zip(axes, VARIANT_TITLES, strict=True):
            curve = row[variant]["recall_curve"]
            ax.plot(np.arange(1, len(curve) + 1), curve, lw=1.3, marker=".", ms=3,
                    **_style(row), label=row["label"])
    for ax in axes:
        ax.set_xlabel("N (best matches considered)")
        ax.set_ylim(0, 1.02)
        ax.legend(fontsize=6.5, loc="lower right")
    axes[0].set_ylabel("recall@N")
    fig.tight_layout()
    return _save(fig, path)


def plot_similarity(results: dict, path: Path, truth_pairs: tuple[np.ndarray, np.ndarray]
                    ) -> Path | None:
    """The best row's ``(Q, R)`` similarity matrix, correct pairs drawn over it.

    ``truth_pairs``: ``(queries (P,), references (P,))`` of the ground truth
    (:meth:`edge.evaluate.groundtruth.GroundTruth.pairs`).
    """
    row = best_row(results)
    if row is None:
        return None
    plt = _plt()
    scores = load_npz(Path(row["curves"]))["scores"]
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    im = ax.imshow(scores, aspect="auto", cmap="viridis", interpolation="nearest")
    q, r = truth_pairs
    # marker area about a third of a matrix cell, readable from 10 to 10,000 frames
    cell = min(400 / scores.shape[0], 450 / scores.shape[1])
    size = float(np.clip(0.3 * cell * cell, 0.5, 60))
    ax.scatter(r, q, s=size, c="w", alpha=0.3, marker="s", linewidths=0, label="ground truth")
    best = np.argmax(scores, axis=1)
    ax.scatter(best, np.arange(len(best)), s=max(size / 3, 2.0), c="C3", alpha=0.8,
               linewidths=0, label="best match (single frame)")
    ax.set_xlabel("reference frame (A)")
    ax.set_ylabel("query frame (B)")
    ax.set_title(f"{row['label']}: similarity, ground truth overlaid")
    ax.legend(fontsize=7, loc="upper right", markerscale=max(1.0, 3 / np.sqrt(size)))
    fig.colorbar(im, ax=ax, fraction=0.04)
    fig.tight_layout()
    return _save(fig, path)
