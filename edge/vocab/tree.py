"""Vocabulary trees: hierarchical k-means words for a fast hard assignment.

A flat vocabulary of ``K`` words assigns a descriptor with ``K`` dot
products.  A vocabulary tree (Nister and Stewenius, "Scalable recognition
with a vocabulary tree", CVPR 2006) of branching ``b`` and depth ``L`` has
``K = b ** L`` leaves, and a descriptor descends from the root choosing, at
each level, the best of the current node's ``b`` children: ``b * L`` dot
products (48 instead of 4096 for 16 x 16 x 16).  The leaf is the word.  The
answer can differ from the exact nearest leaf (a descriptor near a boundary
between two top-level cells); :func:`word_agreement` measures how often.

Layout.  ``levels[l]`` is ``(b ** l, b, D) float32``: for each node of
level ``l`` (row-major path index), its ``b`` children's centres, scaled to
unit L2 norm.  The word of a descriptor whose chosen children are
``c_0, ..., c_{L-1}`` is ``sum_l c_l * b ** (L - 1 - l)``, so the leaves
``levels[-1].reshape(K, D)`` are the words in word order.

A *residual* vocabulary (``kind="residual"``; Juang and Gray's multistage
vector quantisation, as in Jegou et al.'s IVFADC) trades the per-node
children for codebooks shared by all nodes: ``levels[l]`` is ``(K_l, D)``;
level 0 picks the coarse word by the largest dot product with its unit
centres (as HA), each later level the Euclidean-nearest centre to the
residual ``x - sum of the centres chosen so far``.  Its leaves are the sums,
``K = prod K_l`` words, word = mixed-radix ``((c_0 * K_1) + c_1) * K_2 ...``.
Nothing per descriptor has to be gathered but one ``(D,)`` centre per
level, so in a graph every level is one small dense ``MatMul``.

Choice of child in a tree, as the flat HA (docs/METHOD.md, "Vocabularies and encodings"):
the largest dot product between the descriptor and the L2-normalised
centres (first index on ties).  Training routes each sample by the same
rule, so a node's children are trained on exactly the descriptors that
reach it.  A node that receives fewer than ``b`` samples repeats them (and
an empty node its parent's centre); the repeats can never win, so their
leaves stay empty words.

:class:`WordCells` (:func:`word_cells`) keeps a flat vocabulary's words and
only groups them into cells for a two-stage search (best cell, then best
word of that cell, whose words include *spilled* words of neighbouring
cells): the histogram is the exact HA's whenever the exact word is one of
the descriptor's cell's words.  Measured (``docs/REALTIME.md``), it is the
one of the three that keeps the localization error near the exact HA's.

:class:`VocabularyTree` holds the levels and a :class:`~edge.vocab.Vocabulary`
of the leaves (provenance: method, route, training passes, seed), so
:func:`edge.vocab.ensure_not_trained_on` and the graph builders work with it
unchanged.  Saved as one ``.npz`` (``level0``.., ``provenance``), NumPy only.
Training (:func:`train_tree`, :func:`train_vocabulary_tree`) needs scikit-learn.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.errors import ConfigError, ModelError
from edge.vocab.model import Vocabulary

FORMAT = "edge-vocabulary-tree/1"


def _unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.divide(x, n, out=np.zeros_like(x), where=n > 0).astype(np.float32)


KINDS = ("tree", "residual")


def levels_kind(levels) -> str:
    """``"tree"`` for ``(b ** l, b, D)`` levels, ``"residual"`` for ``(K_l, D)`` ones."""
    return "residual" if np.ndim(levels[0]) == 2 else "tree"


def check_levels(levels) -> list[np.ndarray]:
    """Validate tree or residual levels (module docstring); returns float32 arrays."""
    out = [np.ascontiguousarray(lv, dtype=np.float32) for lv in levels]
    if not out:
        raise ModelError("a vocabulary tree needs at least one level")
    if out[0].ndim == 2:
        d = out[0].shape[1]
        for i, lv in enumerate(out):
            if lv.ndim != 2 or lv.shape[1] != d or lv.shape[0] < 1 or (i == 0 and d < 1):
                raise ModelError(f"residual vocabulary level {i} has shape {lv.shape}, expected "
                                 f"(K_{i}, {d}); retrain it")
            if not np.all(np.isfinite(lv)):
                raise ModelError(f"residual vocabulary level {i} has NaN or infinite centres")
        return out
    b, d = out[0].shape[1:] if out[0].ndim == 3 else (0, 0)
    for i, lv in enumerate(out):
        if lv.ndim != 3 or lv.shape != (b ** i, b, d) or b < 2 or d < 1:
            raise ModelError(
                f"vocabulary tree level {i} has shape {lv.shape}, expected ({b}**{i}, {b}, D) "
                "with branching >= 2; retrain the tree"
            )
        if not np.all(np.isfinite(lv)):
            raise ModelError(f"vocabulary tree level {i} has NaN or infinite centres; retrain it")
    return out


def n_words(levels) -> int:
    """Number of leaves (words) ``K`` of tree or residual ``levels``."""
    if levels_kind(levels) == "residual":
        return int(np.prod([len(lv) for lv in levels]))
    return int(levels[-1].shape[0] * levels[-1].shape[1])


def leaves(levels) -> np.ndarray:
    """The words ``(K, D) float32`` in word order (module docstring)."""
    levels = check_levels(levels)
    if levels_kind(levels) == "tree":
        return levels[-1].reshape(-1, levels[-1].shape[-1])
    acc = levels[0].astype(np.float64)
    for lv in levels[1:]:
        acc = (acc[:, None, :] + lv[None, :, :]).reshape(-1, acc.shape[1])
    return acc.astype(np.float32)


def residual_assign(descriptors, levels) -> np.ndarray:
    """Word of each descriptor in a residual vocabulary: ``(N, D) -> (N,) int64``."""
    levels = check_levels(levels)
    d = np.asarray(descriptors, dtype=np.float32)
    c0 = _unit(levels[0])
    word = np.argmax(d @ c0.T, axis=1)
    r = d - levels[0][word]
    for lv in levels[1:]:
        c = np.argmax(r @ lv.T - 0.5 * np.einsum("ij,ij->i", lv, lv), axis=1)
        r = r - lv[c]
        word = word * len(lv) + c
    return word


def tree_assign(descriptors, levels) -> np.ndarray:
    """Leaf word of each descriptor by descent: ``(N, D) -> (N,) int64`` in ``0..K - 1``.

    Works for both kinds (a residual vocabulary goes to :func:`residual_assign`).
    """
    levels = check_levels(levels)
    if levels_kind(levels) == "residual":
        return residual_assign(descriptors, levels)
    d = np.asarray(descriptors, dtype=np.float32)
    b = levels[0].shape[1]
    node = np.zeros(len(d), dtype=np.int64)
    for lv in levels:
        # (N, b): each descriptor against its current node's children
        s = np.einsum("nj,nkj->nk", d, lv[node])
        node = node * b + np.argmax(s, axis=1)
    return node


def tree_encode(descriptors, levels, count_zero: bool = False) -> np.ndarray:
    """HA histogram of raw counts over the tree's leaves: ``(N, D) -> (b**L,) float32``.

    Zero-norm descriptors are left out unless ``count_zero`` (as
    :func:`edge.graphs.encoders.ha_encode`).
    """
    levels = check_levels(levels)
    d = np.asarray(descriptors, dtype=np.float32)
    k = n_words(levels)
    keep = np.ones(len(d), bool) if count_zero else np.einsum("ij,ij->i", d, d) > 0
    return np.bincount(tree_assign(d[keep], levels), minlength=k).astype(np.float32)


def word_agreement(descriptors, levels) -> float:
    """Share of (non-zero) descriptors whose tree word is also their exact nearest leaf.

    The exact word is the flat HA over all ``K`` leaves
    (:func:`edge.graphs.encoders.ha_assign` with :func:`leaves` as words).
    """
    from edge.encodings import ha_assign

    levels = check_levels(levels)
    d = np.asarray(descriptors, dtype=np.float32)
    d = d[np.einsum("ij,ij->i", d, d) > 0]
    if not len(d):
        raise ConfigError("word agreement needs at least one non-zero descriptor")
    words = leaves(levels)
    exact = np.concatenate([ha_assign(d[i:i + 4096], words) for i in range(0, len(d), 4096)])
    return float(np.mean(tree_assign(d, levels) == exact))


def train_residual(samples, sizes=(256, 16), seed: int = 0, max_iter: int = 20) -> list[np.ndarray]:
    """Residual vocabulary of ``samples (M, D)``: one codebook per level of ``sizes``.

    Level 0 is k-means of the samples (k-means++, one run, ``max_iter``
    iterations, scikit-learn; MiniBatchKMeans above 1024 words), and samples
    are routed to it by the largest dot product with its unit centres; each
    later level is k-means of the residuals left by the earlier levels.
    Returns ``[(K_0, D), (K_1, D), ...] float32`` (module docstring).
    """
    from sklearn.cluster import KMeans, MiniBatchKMeans

    sizes = [int(k) for k in sizes]
    if not sizes or any(k < 1 for k in sizes) or sizes[0] < 2:
        raise ConfigError(f"residual sizes must be positive with at least 2 coarse words, got {sizes}")
    x = np.asarray(samples, dtype=np.float32)
    if x.ndim != 2:
        raise ConfigError(f"samples must be (M, D), got shape {x.shape}")
    x = x[np.einsum("ij,ij->i", x, x) > 0]
    if len(x) < max(sizes):
        raise ConfigError(f"{len(x)} non-zero samples cannot train {max(sizes)} words; sample more")
    levels = []
    r = x
    for i, k in enumerate(sizes):
        cls = KMeans if k <= 1024 else MiniBatchKMeans
        km = cls(n_clusters=k, init="k-means++", n_init=1, max_iter=int(max_iter),
                 random_state=int(seed) + i)
        km.fit(r)
        c = km.cluster_centers_.astype(np.float32)
        if i == 0:
            a = np.argmax(x @ _unit(c).T, axis=1)
        else:
            a = np.argmax(r @ c.T - 0.5 * np.einsum("ij,ij->i", c, c), axis=1)
        levels.append(c)
        r = r - c[a]
    return levels


def _kmeans_node(x: np.ndarray, b: int, seed: int, max_iter: int, fallback: np.ndarray):
    """``(b, D)`` unit centres for the samples ``x`` reaching one node."""
    if len(x) == 0:
        return np.repeat(fallback[None], b, axis=0)
    if len(x) <= b:
        return _unit(np.concatenate([x, np.repeat(x[-1:], b - len(x), axis=0)]))
    from sklearn.cluster import KMeans

    km = KMeans(n_clusters=b, init="k-means++", n_init=1, max_iter=max_iter, random_state=seed)
    km.fit(x)
    return _unit(km.cluster_centers_)


def train_tree(samples, branching: int = 16, depth: int = 3, seed: int = 0,
               max_iter: int = 20) -> list[np.ndarray]:
    """Hierarchical k-means of ``samples (M, D)`` into ``branching ** depth`` leaves.

    Returns the levels (module docstring).  Each node's k-means is
    scikit-learn's (k-means++, one run, ``max_iter`` iterations) with seed
    ``seed + node number``; samples are routed by the largest dot product.
    """
    for name, value in (("branching", branching), ("depth", depth), ("max_iter", max_iter)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    if branching < 2:
        raise ConfigError(f"branching must be at least 2, got {branching}")
    x = np.asarray(samples, dtype=np.float32)
    if x.ndim != 2 or len(x) < branching:
        raise ConfigError(
            f"a tree of branching {branching} needs at least {branching} samples (M, D); got "
            f"shape {x.shape}; sample more descriptors"
        )
    x = x[np.einsum("ij,ij->i", x, x) > 0]
    b = int(branching)
    levels: list[np.ndarray] = []
    node = np.zeros(len(x), dtype=np.int64)  # node of level l each sample reached
    parent_centres = _unit(x.mean(axis=0, keepdims=True))
    for lv in range(int(depth)):
        n_nodes = b ** lv
        cent = np.empty((n_nodes, b, x.shape[1]), np.float32)
        order = np.argsort(node, kind="stable")
        bounds = np.searchsorted(node[order], np.arange(n_nodes + 1))
        for j in range(n_nodes):
            members = x[order[bounds[j]:bounds[j + 1]]]
            cent[j] = _kmeans_node(members, b, int(seed) + lv * 100_003 + j, int(max_iter),
                                   parent_centres[j])
        levels.append(cent)
        s = np.einsum("nj,nkj->nk", x, cent[node])
        node = node * b + np.argmax(s, axis=1)
        parent_centres = cent.reshape(-1, x.shape[1])
    return levels


@dataclass(frozen=True)
class VocabularyTree:
    """A vocabulary tree or residual vocabulary: its levels and the :class:`Vocabulary` of its leaves.

    Attributes
    ----------
    levels : tree: ``(b ** l, b, D) float32`` unit centres, ``l = 0 .. L-1``;
        residual: ``(K_l, D) float32`` codebooks.
    vocabulary : the leaves ``(K, D)`` as words, with the provenance
        (``extra["tree"]`` = ``{"kind", "sizes"}``: sizes ``[b] * L`` or ``[K_0, K_1, ...]``).
    """

    levels: list
    vocabulary: Vocabulary

    def __post_init__(self) -> None:
        levels = check_levels(self.levels)
        object.__setattr__(self, "levels", levels)
        words = leaves(levels)
        if self.vocabulary.words.shape != words.shape or not np.allclose(
                self.vocabulary.words, words, rtol=0, atol=1e-6):
            raise ModelError("a vocabulary tree's vocabulary must hold its leaves as words")

    kind = property(lambda self: levels_kind(self.levels), doc='"tree" or "residual"')
    depth = property(lambda self: len(self.levels), doc="levels L")
    k = property(lambda self: self.vocabulary.k, doc="leaves (words) K")
    dim = property(lambda self: self.vocabulary.dim, doc="descriptor dimension D")
    method = property(lambda self: self.vocabulary.method, doc="descriptor method")
    params = property(lambda self: self.vocabulary.params, doc="descriptor parameters")

    @property
    def sizes(self) -> list[int]:
        """Choices per level: ``[b] * L`` for a tree, ``[K_0, K_1, ...]`` for a residual one."""
        if self.kind == "tree":
            return [int(self.levels[0].shape[1])] * self.depth
        return [int(len(lv)) for lv in self.levels]

    def provenance(self) -> dict:
        """The leaves' vocabulary provenance (with the tree's kind and sizes in ``extra``)."""
        return self.vocabulary.provenance()

    def assign(self, descriptors) -> np.ndarray:
        """:func:`tree_assign` with this tree."""
        return tree_assign(descriptors, self.levels)

    def encode(self, descriptors, count_zero: bool = False) -> np.ndarray:
        """:func:`tree_encode` with this tree."""
        return tree_encode(descriptors, self.levels, count_zero)

    @classmethod
    def from_levels(cls, levels, method: str, trained_on, route=None, params=None, seed=None,
                    sampling=None, extra=None) -> VocabularyTree:
        """Wrap trained ``levels`` with their provenance."""
        levels = check_levels(levels)
        kind = levels_kind(levels)
        facts = dict(extra or {})
        facts["tree"] = {"kind": kind, "sizes": [int(levels[0].shape[1])] * len(levels)
                         if kind == "tree" else [int(len(lv)) for lv in levels]}
        vocab = Vocabulary(words=leaves(levels), method=method, trained_on=trained_on,
                           route=route, params=dict(params or {}), seed=seed,
                           source=f"{'hierarchical' if kind == 'tree' else 'residual'}-kmeans",
                           sampling=dict(sampling or {}), extra=facts)
        return cls(levels, vocab)

    def save(self, path) -> Path:
        """Write ``path`` (``.npz``: ``level0``.., ``provenance`` JSON); return it."""
        from edge.atomic import atomic_open

        path = Path(path)
        prov = {**self.provenance(), "tree_format": FORMAT}
        arrays = {f"level{i}": lv for i, lv in enumerate(self.levels)}
        with atomic_open(path, "wb") as fh:
            np.savez(fh, provenance=np.array(json.dumps(prov, sort_keys=True)), **arrays)
        return path

    @classmethod
    def load(cls, path) -> VocabularyTree:
        """Read a tree written by :meth:`save`; ModelError if it is not one."""
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"vocabulary tree {path} not found; train one with train_vocabulary_tree")
        try:
            with np.load(path, allow_pickle=False) as data:
                prov = json.loads(str(data["provenance"]))
                n = sum(1 for k in data.files if k.startswith("level"))
                levels = [data[f"level{i}"] for i in range(n)]
        except (OSError, ValueError, KeyError) as exc:
            raise ModelError(f"{path} is not an edge vocabulary tree: {exc}") from None
        if prov.get("tree_format") != FORMAT:
            raise ModelError(f"{path}: unknown tree format {prov.get('tree_format')!r} "
                             f"(expected {FORMAT!r})")
        tree = cls.from_levels(levels, prov["method"], prov.get("trained_on"), prov.get("route"),
                               prov.get("params"), prov.get("seed"), prov.get("sampling"),
                               {k: v for k, v in (prov.get("extra") or {}).items() if k != "tree"})
        if prov.get("words_sha256") != tree.vocabulary.words_sha256():
            raise ModelError(f"{path}: leaves do not match their recorded sha256; the file is damaged")
        return tree


def train_levels(samples, kind: str = "residual", sizes=(256, 16), seed: int = 0,
                 max_iter: int = 20) -> list[np.ndarray]:
    """:func:`train_residual` (``sizes``) or :func:`train_tree` (``sizes = [b] * L``)."""
    if kind not in KINDS:
        raise ConfigError(f"unknown vocabulary tree kind {kind!r}; choose one of {', '.join(KINDS)}")
    sizes = [int(k) for k in sizes]
    if kind == "residual":
        return train_residual(samples, sizes, seed, max_iter)
    if len(set(sizes)) != 1:
        raise ConfigError(f"a vocabulary tree has one branching for all levels, got sizes {sizes}")
    return train_tree(samples, sizes[0], len(sizes), seed, max_iter)


def train_vocabulary_tree(passes, method: str, kind: str = "residual", sizes=(256, 16),
                          seed: int = 0, frames_per_pass: int = 800, descriptors_per_frame: int = 200,
                          params: dict | None = None, max_iter: int = 20,
                          engine: str = "reference", show_progress: bool = False) -> VocabularyTree:
    """Train one route's vocabulary tree from its passes (sampling as
    :func:`edge.vocab.train.train_vocabulary`)."""
    from edge.graphs.build import canonical_method, temporal_pad_for
    from edge.vocab.train import _open, describer, sample_pass

    method = canonical_method(method)
    pad = temporal_pad_for(method)
    params = dict(params or {})
    readers = [_open(p) for p in passes]
    if not readers:
        raise ConfigError("no passes given to train a vocabulary tree from")
    ids = [str(r.meta.get("pass_id")) for r in readers]
    routes = sorted({str(r.meta.get("route")) for r in readers})
    if len(routes) != 1:
        raise ConfigError(f"a vocabulary tree belongs to one route, but the passes are of routes "
                          f"{routes}; train one per route")
    describe, window = describer(method, params, engine)
    samples = np.concatenate([
        sample_pass(r, describe, window, frames_per_pass, descriptors_per_frame, seed,
                    show_progress, temporal_pad=pad) for r in readers])
    levels = train_levels(samples, kind, sizes, seed, max_iter)
    return VocabularyTree.from_levels(
        levels, method, ids, routes[0], params, int(seed),
        {"frames_per_pass": int(frames_per_pass), "descriptors_per_frame": int(descriptors_per_frame),
         "with_replacement": True, "n_samples": int(len(samples)), "engine": engine,
         "window": window, "temporal_pad": pad},
        {"max_iter": int(max_iter)})


# --------------------------------------------------------------------- cells of a flat vocabulary


@dataclass(frozen=True)
class WordCells:
    """The words of a flat :class:`Vocabulary` grouped into cells, for a two-stage search.

    The vocabulary and its histograms stay those of the exact HA; only the
    search changes: a descriptor goes to the cell whose unit centre has the
    largest dot product with it, then to the best word *of that cell* by the
    HA rule (largest dot product with the unit words, first word id on
    ties).  Each word has a home cell, the one its unit vector is closest to
    (the same rule); a cell may also hold *spilled* words whose home is
    another cell, words that are often the exact answer for descriptors
    routed to it (a spill tree's overlap; Liu et al., NIPS 2004).  The
    answer equals the exact word whenever the exact word is a member of the
    descriptor's cell.

    Attributes
    ----------
    vocabulary : the flat vocabulary (``K`` words).
    centres : ``(C, D) float32`` unit cell centres (k-means of the unit words;
        cells left without words are dropped).
    cell : ``(K,) int64`` home cell of each word.
    spill : ``(M, 2) int64`` extra memberships, rows ``(cell, word)``, none of
        them a word's home cell and no pair twice (empty: no overlap).
    """

    vocabulary: Vocabulary
    centres: np.ndarray
    cell: np.ndarray
    spill: np.ndarray | None = None

    def __post_init__(self) -> None:
        c = np.ascontiguousarray(self.centres, dtype=np.float32)
        cell = np.asarray(self.cell, dtype=np.int64)
        if c.ndim != 2 or c.shape[1] != self.vocabulary.dim or cell.shape != (self.vocabulary.k,):
            raise ModelError(f"word cells of shape {c.shape} / {cell.shape} do not fit a "
                             f"vocabulary of {self.vocabulary.k} x {self.vocabulary.dim}")
        if cell.min() < 0 or cell.max() >= len(c) or np.bincount(cell, minlength=len(c)).min() == 0:
            raise ModelError("every word needs a cell and every cell a word; rebuild the cells")
        spill = np.zeros((0, 2), np.int64) if self.spill is None else np.asarray(self.spill, np.int64)
        spill = spill.reshape(-1, 2) if spill.size == 0 else spill
        if spill.ndim != 2 or spill.shape[1] != 2:
            raise ModelError(f"spilled memberships must be (M, 2) rows of (cell, word), got {spill.shape}")
        if len(spill):
            sc, sw = spill[:, 0], spill[:, 1]
            if sc.min() < 0 or sc.max() >= len(c) or sw.min() < 0 or sw.max() >= len(cell):
                raise ModelError("a spilled membership names a cell or word that does not exist; "
                                 "rebuild the cells")
            if np.any(cell[sw] == sc) or len(np.unique(sc * len(cell) + sw)) != len(spill):
                raise ModelError("spilled memberships repeat a word's home cell or a pair; "
                                 "rebuild the cells")
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "cell", cell)
        object.__setattr__(self, "spill", spill)

    kind = property(lambda self: "cells", doc='"cells"')
    k = property(lambda self: self.vocabulary.k, doc="words K")
    dim = property(lambda self: self.vocabulary.dim, doc="descriptor dimension D")
    method = property(lambda self: self.vocabulary.method, doc="descriptor method")
    params = property(lambda self: self.vocabulary.params, doc="descriptor parameters")
    sizes = property(lambda self: [len(self.centres), int(self.cell_sizes().max())],
                     doc="[cells, words in the largest cell]")

    def cell_sizes(self) -> np.ndarray:
        """``(C,) int64`` words searched in each cell (home and spilled)."""
        n = len(self.centres)
        return (np.bincount(self.cell, minlength=n)
                + np.bincount(self.spill[:, 0], minlength=n)).astype(np.int64)

    def members(self) -> list[np.ndarray]:
        """Word ids of each cell, ascending: ``C`` arrays of ``int64``."""
        n = len(self.centres)
        cell = np.r_[self.cell, self.spill[:, 0]]
        word = np.r_[np.arange(self.k), self.spill[:, 1]]
        order = np.lexsort((word, cell))
        first = np.r_[0, np.cumsum(np.bincount(cell, minlength=n))]
        w = word[order]
        return [w[first[c]:first[c + 1]] for c in range(n)]

    def route(self, descriptors) -> np.ndarray:
        """Cell of each descriptor (largest dot product with the unit centres): ``(N, D) -> (N,) int64``."""
        return np.argmax(np.asarray(descriptors, dtype=np.float32) @ self.centres.T, axis=1)

    def mean_words_searched(self, descriptors) -> float:
        """Mean number of words a descriptor is compared with in its cell."""
        return float(self.cell_sizes()[self.route(descriptors)].mean())

    def provenance(self) -> dict:
        """The flat vocabulary's provenance."""
        return self.vocabulary.provenance()

    def tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The graph's tables: unit words by cell ``(D, L) float32``, each cell's first
        column ``(C + 1,) int64`` (cell ``c`` is columns ``first[c]:first[c + 1]``) and the
        word id of each column ``(L,) int64``; ``L = K + M`` columns (a spilled word has
        a column in each of its cells), ascending word ids within a cell."""
        from edge.encodings import normalised_words

        members = self.members()
        ids = np.concatenate(members).astype(np.int64)
        wn = normalised_words(self.vocabulary.words)
        first = np.r_[0, np.cumsum([m.size for m in members])].astype(np.int64)
        return np.ascontiguousarray(wn[ids].T), first, ids

    def assign(self, descriptors) -> np.ndarray:
        """Word of each descriptor by the two-stage search: ``(N, D) -> (N,) int64``."""
        from edge.encodings import normalised_words

        d = np.asarray(descriptors, dtype=np.float32)
        wn = normalised_words(self.vocabulary.words)
        cell = self.route(d)
        members = self.members()
        out = np.zeros(len(d), np.int64)
        for c in np.unique(cell):
            sel = cell == c
            m = members[c]
            out[sel] = m[np.argmax(d[sel] @ wn[m].T, axis=1)]
        return out

    def encode(self, descriptors, count_zero: bool = False) -> np.ndarray:
        """HA histogram ``(K,) float32`` of the two-stage words (zero rows left out)."""
        d = np.asarray(descriptors, dtype=np.float32)
        keep = np.ones(len(d), bool) if count_zero else np.einsum("ij,ij->i", d, d) > 0
        return np.bincount(self.assign(d[keep]), minlength=self.k).astype(np.float32)

    def agreement(self, descriptors) -> float:
        """Share of non-zero descriptors whose two-stage word is their exact HA word."""
        d = np.asarray(descriptors, dtype=np.float32)
        d = d[np.einsum("ij,ij->i", d, d) > 0]
        if not len(d):
            raise ConfigError("word agreement needs at least one non-zero descriptor")
        return float(np.mean(self.assign(d) == _exact_words(d, self.vocabulary.words)))

    def save(self, path) -> Path:
        """Write ``path`` (``.npz``: words, centres, cell, provenance); return it."""
        from edge.atomic import atomic_open

        path = Path(path)
        prov = {**self.provenance(), "tree_format": FORMAT, "kind": "cells"}
        with atomic_open(path, "wb") as fh:
            np.savez(fh, words=self.vocabulary.words, centres=self.centres, cell=self.cell,
                     spill=self.spill, provenance=np.array(json.dumps(prov, sort_keys=True)))
        return path

    @classmethod
    def load(cls, path) -> WordCells:
        """Read cells written by :meth:`save`; ModelError if they are not."""
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"word cells {path} not found; make them with 'edge vocab cells --vocab VOCAB.npz --out {path}'")
        try:
            with np.load(path, allow_pickle=False) as data:
                prov = json.loads(str(data["provenance"]))
                words, centres, cell = data["words"], data["centres"], data["cell"]
                spill = data["spill"] if "spill" in data.files else None
        except (OSError, ValueError, KeyError) as exc:
            raise ModelError(f"{path} is not an edge word-cells file: {exc}") from None
        if prov.get("tree_format") != FORMAT or prov.get("kind") != "cells":
            raise ModelError(f"{path}: not a word-cells file of format {FORMAT!r}")
        vocab = Vocabulary(words=words, method=prov["method"], trained_on=prov.get("trained_on"),
                           route=prov.get("route"), params=prov.get("params") or {},
                           seed=prov.get("seed"), source=prov.get("source", "kmeans"),
                           sampling=prov.get("sampling") or {}, extra=prov.get("extra") or {})
        if prov.get("words_sha256") != vocab.words_sha256():
            raise ModelError(f"{path}: words do not match their recorded sha256; the file is damaged")
        return cls(vocab, centres, cell, spill)


def _exact_words(descriptors: np.ndarray, words: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Exact HA word of each descriptor, in chunks: ``(N, D) -> (N,) int64``."""
    from edge.encodings import ha_assign

    if not len(descriptors):
        return np.zeros(0, np.int64)
    return np.concatenate([ha_assign(descriptors[i:i + chunk], words)
                           for i in range(0, len(descriptors), chunk)])


#: Cells and spill of the fast path's encoder (docs/REALTIME.md, "Encoding").
FAST_CELLS, FAST_SPILL = 32, 1.0


def word_cells(vocabulary: Vocabulary, cells: int = FAST_CELLS, seed: int = 0,
               max_iter: int = 20, spill: float = FAST_SPILL, descriptors=None) -> WordCells:
    """Group ``vocabulary``'s words into ``cells`` cells (k-means of the unit words).

    ``spill`` (a share of ``K``, for example 1.0) adds up to ``spill * K``
    memberships of words in cells other than their home, chosen

    - from ``descriptors`` ``(N, D)`` (training descriptors of the
      vocabulary, never the frames it will be judged on) when given: the
      ``(cell, exact word)`` pairs of descriptors whose exact word is not in
      their cell, most frequent first (pairs seen once are kept last);
    - otherwise from the words alone: the pairs with the smallest gap between
      a word's dot product with its home centre and with the other centre.

    Measured on the synthetic world's SF_GABOR descriptors (HA-4000, held-out
    pass, docs/REALTIME.md): 32 cells agree with exact HA on 0.79 of the
    words without spill, on 0.95 with ``spill=1.0`` from descriptors (0.94
    from the words alone; one fold), searching about 300 words instead of 4000.

    Needs scikit-learn.  Cells that end up without words are dropped, so the
    result may have fewer cells than asked.
    """
    from sklearn.cluster import KMeans

    from edge.encodings import normalised_words

    if isinstance(cells, bool) or not isinstance(cells, int | np.integer) or cells < 1:
        raise ConfigError(f"cells must be a positive integer, got {cells!r}")
    if isinstance(spill, bool) or not isinstance(spill, int | float | np.number) \
            or not np.isfinite(spill) or spill < 0:
        raise ConfigError(f"spill must be a share of the words >= 0 (for example 1.0), got {spill!r}")
    wn = normalised_words(vocabulary.words)
    n = int(min(cells, vocabulary.k))
    km = KMeans(n_clusters=n, init="k-means++", n_init=1, max_iter=int(max_iter),
                random_state=int(seed)).fit(wn)
    centres = _unit(km.cluster_centers_)
    cell = np.argmax(wn @ centres.T, axis=1)
    used = np.flatnonzero(np.bincount(cell, minlength=n) > 0)
    remap = np.full(n, -1, np.int64)
    remap[used] = np.arange(used.size)
    centres, cell = centres[used], remap[cell]
    budget = int(round(float(spill) * vocabulary.k))
    pairs = np.zeros((0, 2), np.int64)
    if budget and len(centres) > 1:
        if descriptors is not None:
            pairs = _spill_from_descriptors(descriptors, vocabulary, centres, cell, budget)
        else:
            pairs = _spill_from_words(wn, centres, cell, budget)
    return WordCells(vocabulary, centres, cell, pairs)


def _spill_from_descriptors(descriptors, vocabulary: Vocabulary, centres: np.ndarray,
                            cell: np.ndarray, budget: int) -> np.ndarray:
    """The ``budget`` most frequent ``(cell, exact word)`` misses of ``descriptors``: ``(M, 2) int64``."""
    d = np.asarray(descriptors, dtype=np.float32)
    if d.ndim != 2 or d.shape[1] != vocabulary.dim:
        raise ConfigError(f"spill descriptors must be (N, {vocabulary.dim}), got {d.shape}")
    d = d[np.einsum("ij,ij->i", d, d) > 0]
    if not len(d):
        raise ConfigError("spill descriptors are all zero; give the vocabulary's training descriptors")
    routed = np.argmax(d @ centres.T, axis=1)
    exact = _exact_words(d, vocabulary.words)
    miss = cell[exact] != routed
    key = routed[miss] * vocabulary.k + exact[miss]
    uniq, count = np.unique(key, return_counts=True)
    take = uniq[np.argsort(-count, kind="stable")[:budget]]
    return np.stack([take // vocabulary.k, take % vocabulary.k], axis=1).astype(np.int64)


def _spill_from_words(wn: np.ndarray, centres: np.ndarray, cell: np.ndarray,
                      budget: int) -> np.ndarray:
    """The ``budget`` ``(cell, word)`` pairs of smallest margin to the home centre: ``(M, 2) int64``."""
    sim = wn @ centres.T  # (K, C)
    gap = sim[np.arange(len(cell)), cell][:, None] - sim
    gap[np.arange(len(cell)), cell] = np.inf
    take = np.argsort(gap, axis=None, kind="stable")[:min(budget, gap.size - len(cell))]
    word, c = np.unravel_index(take, gap.shape)
    return np.stack([c, word], axis=1).astype(np.int64)
