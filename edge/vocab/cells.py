"""Word cells: a flat HA vocabulary's words grouped for a fast two-stage search.

The fast path's encoder (docs/REALTIME.md, "Encoding") keeps the exact
words of a flat HA vocabulary and only changes the search: a descriptor
goes to the cell whose unit centre has the largest dot product with it,
then to the best word of *that cell* (home and *spilled* words of
neighbouring cells), so its histogram is the exact HA's whenever the exact
word is one of the cell's words.

- :class:`WordCells` holds the vocabulary, the cell centres, each word's home
  cell and the spilled memberships; ``.save`` / ``WordCells.load`` (``.npz``;
  NumPy only, so the device can read it); :meth:`WordCells.encode` is the
  NumPy reference of the cells model (:mod:`edge.graphs.cells`).
- :func:`word_cells` makes them (k-means of the unit words, scikit-learn),
  choosing the spill from training descriptors or from the words alone.
- :func:`make_cells` adds what a user needs around it (``edge vocab cells``):
  the descriptors are drawn from the vocabulary's *own training passes*
  (:func:`ensure_trained_on` refuses any other pass: spill chosen on the
  passes the model will be judged on would flatter it, and the
  leave-one-journey-out protocol would no longer hold), with the sampling
  the vocabulary recorded (:func:`edge.vocab.train.sample_pass`: frames per
  pass, descriptors per frame, engine and seed), so by default they are the
  very descriptors that trained it; and a :class:`CellsReport` of what came
  out: cells, spilled memberships, the mean number of words a descriptor is
  compared with, and the agreement with the exact HA on those descriptors.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.errors import ConfigError, ModelError, PassError
from edge.vocab.model import Vocabulary

#: Layout of a cells file (the name is that of the file's first release).
FORMAT = "edge-vocabulary-tree/1"


def _unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.divide(x, n, out=np.zeros_like(x), where=n > 0).astype(np.float32)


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
        """Write ``path`` (``.npz``: words, centres, cell, spill, provenance); return it."""
        from edge.npzfile import write_npz

        prov = {**self.provenance(), "tree_format": FORMAT, "kind": "cells"}  # key kept for old files
        return write_npz(path, {"words": self.vocabulary.words, "centres": self.centres,
                                "cell": self.cell, "spill": self.spill}, prov)

    @classmethod
    def load(cls, path) -> WordCells:
        """Read cells written by :meth:`save`; ModelError if they are not."""
        from edge.npzfile import read_npz

        path = Path(path)
        advice = ("make them with 'edge vocab cells --vocab VOCAB.npz --out "
                  f"{path}'")
        arrays, prov = read_npz(path, ("words", "centres", "cell"), "word cells", advice)
        if prov.get("tree_format") != FORMAT or prov.get("kind") != "cells":
            raise ModelError(f"{path}: not a word-cells file of format {FORMAT!r}")
        vocab = Vocabulary.from_provenance(arrays["words"], prov, path, advice)
        if prov.get("words_sha256") != vocab.words_sha256():
            raise ModelError(f"{path}: words do not match their recorded sha256; the file is damaged")
        try:
            return cls(vocab, arrays["centres"], arrays["cell"], arrays.get("spill"))
        except ModelError as exc:
            raise ModelError(f"{path}: {exc}") from None
        except (TypeError, ValueError, IndexError) as exc:
            raise ModelError(f"{path}: the word cells are malformed ({exc}); {advice}") from None


def _exact_words(descriptors: np.ndarray, words: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Exact HA word of each descriptor, in chunks: ``(N, D) -> (N,) int64``."""
    from edge.encodings import ha_assign

    if not len(descriptors):
        return np.zeros(0, np.int64)
    return np.concatenate([ha_assign(descriptors[i:i + chunk], words)
                           for i in range(0, len(descriptors), chunk)])


#: Cells and spill of the fast path's encoder (docs/REALTIME.md, "Encoding").
FAST_CELLS, FAST_SPILL = 32, 1.0
#: The fast model's grid spacing, pixels (every method's own is 3): a descriptor every
#: 4 px, 56 % of SF_GABOR's 2275 a frame, from the same words (``--param stride=4``;
#: docs/REALTIME.md, "Encoding: a sparser grid").
FAST_STRIDE = 4


def fast_params(method: str) -> dict:
    """The fast model's descriptor parameters for ``method``: ``{grid spacing: FAST_STRIDE}``
    under the method's own name for it (``stride`` or ``step``; ``{}`` without a grid)."""
    from edge.descriptors import method_params

    known = method_params(method)
    return {k: FAST_STRIDE for k in ("stride", "step") if k in known}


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


# --------------------------------------------------------------------- from training passes


@dataclass(frozen=True)
class CellsReport:
    """Word cells and how they search.

    Attributes
    ----------
    cells : the :class:`WordCells`.
    descriptors : non-zero descriptors that chose the spill and measured the
        cells (0: spill chosen from the words alone).
    passes : ids of the passes they were drawn from.
    mean_words : mean words a descriptor is compared with in its cell (home
        and spilled), over those descriptors; ``None`` without descriptors.
    agreement : share of those descriptors whose two-stage word is their exact
        HA word (:meth:`WordCells.agreement`); ``None`` without descriptors.
        They are the descriptors the spill was chosen from, so it is the
        cells' agreement on their training data.
    """

    cells: WordCells
    descriptors: int = 0
    passes: tuple[str, ...] = ()
    mean_words: float | None = None
    agreement: float | None = None

    n_cells = property(lambda self: len(self.cells.centres), doc="cells C")
    spilled = property(lambda self: len(self.cells.spill), doc="spilled memberships M")

    def mean_cell_size(self) -> float:
        """Mean words per cell (home and spilled), ``(K + M) / C``."""
        return float(self.cells.cell_sizes().mean())


def ensure_trained_on(vocabulary: Vocabulary, pass_ids: Iterable[str]) -> None:
    """Refuse pass ids that did not train ``vocabulary`` (or a vocabulary without that record).

    Raises
    ------
    ConfigError
        naming the passes and the vocabulary's training passes.
    """
    ids = [str(p) for p in pass_ids]
    what = f"the {vocabulary.method} vocabulary (K={vocabulary.k}, route {vocabulary.route})"
    if vocabulary.trained_on is None:
        raise ConfigError(
            f"{what} does not record which passes trained it, so passes "
            f"{', '.join(ids)} cannot be shown to be its training passes; re-import it with "
            "--trained-on PASS_ID,..., or choose the spill from the words alone (no --passes)"
        )
    other = [p for p in ids if p not in vocabulary.trained_on]
    if other:
        raise ConfigError(
            f"pass {', '.join(other)} did not train {what} (trained on "
            f"{', '.join(vocabulary.trained_on)}); the spill is chosen from the vocabulary's own "
            "training passes only, never from passes it will be judged on"
        )


def training_descriptors(vocabulary: Vocabulary, passes, frames_per_pass: int | None = None,
                         descriptors_per_frame: int | None = None, engine: str | None = None,
                         show_progress: bool = True) -> tuple[np.ndarray, tuple[str, ...]]:
    """Descriptors of ``passes`` (directories or readers) sampled as ``vocabulary`` was trained.

    ``frames_per_pass``, ``descriptors_per_frame`` and ``engine`` default to
    the vocabulary's recorded sampling (800, 200 and ``"reference"`` when it
    records none); the seed is the vocabulary's.  Returns the non-zero
    descriptors ``(N, D) float32`` and the pass ids.
    """
    from edge.descriptors import temporal_pad_for
    from edge.vocab.train import _open, describer, sample_pass

    sampling = vocabulary.sampling or {}
    fpp = int(frames_per_pass if frames_per_pass is not None
              else sampling.get("frames_per_pass", 800))
    dpf = int(descriptors_per_frame if descriptors_per_frame is not None
              else sampling.get("descriptors_per_frame", 200))
    engine = engine or sampling.get("engine") or "reference"
    for name, value in (("frames_per_pass", fpp), ("descriptors_per_frame", dpf)):
        if value < 1:
            raise ConfigError(f"{name} must be a positive integer, got {value}")
    readers = [_open(p) for p in passes]
    if not readers:
        raise ConfigError("no passes given to sample descriptors from")
    ids = tuple(str(r.meta.get("pass_id")) for r in readers)
    if len(set(ids)) != len(ids):
        raise ConfigError(f"pass ids repeat among the given passes: {', '.join(ids)}")
    ensure_trained_on(vocabulary, ids)
    for r, pid in zip(readers, ids, strict=True):
        if not r.meta.get("complete", False):
            raise PassError(f"pass {pid} is incomplete; finish or recover it ('edge pass recover') first")
    describe, window = describer(vocabulary.method, dict(vocabulary.params), engine)
    pad = sampling.get("temporal_pad") or temporal_pad_for(vocabulary.method)
    seed = int(vocabulary.seed or 0)
    d = np.concatenate([sample_pass(r, describe, window, fpp, dpf, seed, show_progress,
                                    temporal_pad=pad) for r in readers])
    if d.shape[1] != vocabulary.dim:
        raise ModelError(f"{vocabulary.method} descriptors of these passes are {d.shape[1]}-d but "
                         f"the vocabulary's words are {vocabulary.dim}-d; use the vocabulary's "
                         "own parameters")
    return d[np.einsum("ij,ij->i", d, d) > 0], ids


def make_cells(vocabulary: Vocabulary, passes=(), cells: int = FAST_CELLS,
               spill: float = FAST_SPILL, seed: int = 0, max_iter: int = 20,
               frames_per_pass: int | None = None, descriptors_per_frame: int | None = None,
               engine: str | None = None, show_progress: bool = True) -> CellsReport:
    """The word cells of ``vocabulary`` and their report (module docstring).

    ``passes`` (the vocabulary's training passes; empty: the spill is chosen
    from the words alone and nothing is measured), ``cells``, ``spill``,
    ``seed`` and ``max_iter`` as :func:`word_cells`; the
    sampling as :func:`training_descriptors`.
    """
    passes = list(passes)
    if not passes:
        return CellsReport(word_cells(vocabulary, cells=cells, seed=seed, max_iter=max_iter,
                                      spill=spill))
    d, ids = training_descriptors(vocabulary, passes, frames_per_pass, descriptors_per_frame,
                                  engine, show_progress)
    if not len(d):
        raise ConfigError(f"passes {', '.join(ids)} gave no non-zero descriptors; sample more "
                          "(--frames-per-pass, --descriptors-per-frame)")
    wc = word_cells(vocabulary, cells=cells, seed=seed, max_iter=max_iter, spill=spill,
                    descriptors=d)
    return CellsReport(wc, descriptors=int(len(d)), passes=ids,
                       mean_words=wc.mean_words_searched(d), agreement=wc.agreement(d))
