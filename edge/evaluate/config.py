"""What ``edge evaluate`` compares, and at what scale: the rows and the presets.

Rows are the paper's Table 4 (Rivera-Rubio et al. 2015): each patch descriptor
with hard assignment scored by chi2 ("chi2" rows) and with VLAD scored by
Hellinger ("Hellinger" rows), LW_COLOR's raw 144-d descriptor with the
Euclidean distance, and RANDOM (uniformly random scores), the paper's sanity
check of Fig. 8.

Presets fix the vocabulary sizes and the sampling of training descriptors.
``paper`` is the paper's (HA-4000, VLAD-256; 800 frames x 200 descriptors per
training pass, docs/METHOD.md).  ``mini`` is for the mini synthetic world on a
two-core machine: 10 leave-one-journey-out vocabularies per route and method
make the k-means and the assignment matmuls the cost, so it uses HA-128 and
VLAD-32 trained on 20 frames x 100 descriptors per training pass.
"""

from __future__ import annotations

from dataclasses import dataclass

from edge.descriptors import method_aliases
from edge.errors import ConfigError
from edge.vocab.cells import FAST_CELLS, FAST_SPILL, fast_params  # noqa: F401 (re-exported)


@dataclass(frozen=True)
class Row:
    """One compared configuration.

    ``method``: descriptor module name (``edge.descriptors``) or ``"random"``;
    ``encoding``: ``"ha"``, ``"vlad"``, ``"none"`` or ``"random"``;
    ``scoring``: ``"chi2"``, ``"hellinger"``, ``"euclidean"`` or ``"random"``;
    ``fast``: ``""`` for the exact row, or one of :data:`FAST_VARIANTS` for
    the real-time fast path of an HA / chi2 row (``"cells"``: the histograms
    of :func:`edge.vocab.cells.word_cells`' two-stage search, as the fast ONNX
    graph computes them; ``"cells+projected"``: the same histograms scored by
    :func:`edge.index.fast.projected_kernel` instead of the exact chi2 kernel).
    """

    method: str
    encoding: str
    scoring: str
    fast: str = ""

    @property
    def key(self) -> str:
        """File-system name, e.g. ``sf_gabor-ha`` (``sf_gabor-ha-cells``, ``sf_gabor-ha-cells-projected``)."""
        base = f"{self.method}-{self.encoding}"
        return f"{base}-{self.fast.replace('+', '-')}" if self.fast else base

    @property
    def label(self) -> str:
        """Table label, e.g. ``SF_GABOR chi2`` (``SF_GABOR chi2 fast``, ``SF_GABOR chi2 fast+projected``)."""
        name = {"dsift": "SIFT"}.get(self.method, self.method.upper())
        metric = {"chi2": "chi2", "hellinger": "Hellinger", "euclidean": "Euclidean", "random": ""}
        suffix = {"": "", "cells": " fast", "cells+projected": " fast+projected"}[self.fast]
        return f"{name} {metric[self.scoring]}".strip() + suffix

    @property
    def exact(self) -> Row:
        """The exact row this row is a fast variant of (itself when exact)."""
        return Row(self.method, self.encoding, self.scoring)


#: Fast-path variants of an HA / chi2 row (:attr:`Row.fast`), in table order.
FAST_VARIANTS = ("cells", "cells+projected")
#: ``edge evaluate --fast-path`` by default: the fast rows of every HA / chi2 row selected,
#: so a report measures the fast path of every method the wearable can run.
DEFAULT_FAST_PATH = "all"
#: Cells and spill of the fast encoder's two-stage word search (docs/REALTIME.md's choice),
#: FAST_CELLS and FAST_SPILL of edge.vocab.cells.

PATCH_METHODS = ("sf_gabor", "st_gauss", "st_gabor", "dsift", "hog3d")

#: The paper's Table 4 rows in its order, then RANDOM.
ROWS: tuple[Row, ...] = tuple(
    Row(m, enc, sc) for m in PATCH_METHODS for enc, sc in (("ha", "chi2"), ("vlad", "hellinger"))
) + (Row("lw_color", "none", "euclidean"), Row("random", "random", "random"))

#: Paper Table 4 (RSM, single device): label -> (mean cm, std cm, AUC min, AUC max).
PAPER_TABLE4: dict[str, tuple[float, float, float, float]] = {
    "SF_GABOR chi2": (130.6, 38.8, 96.40, 96.75),
    "SF_GABOR Hellinger": (135.1, 46.5, 96.29, 96.71),
    "ST_GAUSS chi2": (135.4, 44.1, 93.61, 94.30),
    "ST_GAUSS Hellinger": (144.1, 52.4, 92.69, 93.47),
    "ST_GABOR chi2": (235.9, 86.3, 93.97, 94.66),
    "ST_GABOR Hellinger": (179.5, 62.3, 93.98, 94.60),
    "SIFT chi2": (137.5, 46.3, 94.57, 95.14),
    "SIFT Hellinger": (132.7, 41.4, 94.34, 94.95),
    "HOG3D chi2": (419.6, 133.3, 90.89, 91.83),
    "HOG3D Hellinger": (366.5, 120.3, 91.49, 92.37),
    "LW_COLOR Euclidean": (363.9, 113.2, 91.42, 92.25),
}


@dataclass(frozen=True)
class Preset:
    """Vocabulary sizes and training samples (per training pass)."""

    k_ha: int
    k_vlad: int
    frames_per_pass: int
    descriptors_per_frame: int
    kmeans_iterations: int = 20


PRESETS = {
    "paper": Preset(k_ha=4000, k_vlad=256, frames_per_pass=800, descriptors_per_frame=200),
    "mini": Preset(k_ha=128, k_vlad=32, frames_per_pass=20, descriptors_per_frame=100),
}


def select_rows(methods: str | None) -> list[Row]:
    """Rows whose method is in the comma-separated ``methods`` (all rows when empty).

    Names are descriptor method names (``sift`` is accepted for ``dsift``) or
    ``random``; a name may carry an encoding, ``sf_gabor:ha``.
    """
    if not methods:
        return list(ROWS)
    known = {r.method for r in ROWS}
    chosen: list[Row] = []
    for raw in methods.split(","):
        name = raw.strip().lower().replace("-", "_")
        if not name:
            continue
        name, _, enc = name.partition(":")
        name = method_aliases().get(name, name)
        if name not in known:
            raise ConfigError(
                f"unknown method {raw.strip()!r} in --methods; choose from "
                f"{', '.join(sorted(known))} (optionally name:encoding, e.g. sf_gabor:ha)"
            )
        rows = [r for r in ROWS if r.method == name and (not enc or r.encoding == enc)]
        if not rows:
            encs = ", ".join(r.encoding for r in ROWS if r.method == name)
            raise ConfigError(f"method {name!r} has no encoding {enc!r}; choose one of {encs}")
        chosen.extend(r for r in rows if r not in chosen)
    if not chosen:
        raise ConfigError("--methods is empty; name at least one method, e.g. sf_gabor")
    return chosen


def add_fast_rows(rows: list[Row], methods: str | None) -> list[Row]:
    """``rows`` with the fast-path variants after each HA / chi2 row of ``methods``.

    ``methods``: comma-separated descriptor names (``all`` for every HA / chi2
    row in ``rows``; empty or ``none`` for no fast rows).  A named method
    without an HA / chi2 row among ``rows`` is skipped (it was not selected).
    """
    names = {m.strip().lower().replace("-", "_") for m in (methods or "").split(",") if m.strip()}
    aliases = method_aliases()
    names = {aliases.get(n, n) for n in names} - {"none"}
    if not names:
        return list(rows)
    known = set(PATCH_METHODS)
    bad = sorted(names - known - {"all"})
    if bad:
        raise ConfigError(f"--fast-path {', '.join(bad)}: the fast path serves HA / chi2 rows; "
                          f"choose from {', '.join(PATCH_METHODS)}, all or none")
    out: list[Row] = []
    for r in rows:
        out.append(r)
        if (not r.fast and r.encoding == "ha" and r.scoring == "chi2"
                and ("all" in names or r.method in names)):
            out.extend(Row(r.method, r.encoding, r.scoring, f) for f in FAST_VARIANTS
                       if Row(r.method, r.encoding, r.scoring, f) not in rows)
    return out
