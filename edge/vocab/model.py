"""The :class:`Vocabulary`: visual words plus the record of what trained them.

A vocabulary is ``words (K, D) float32`` (k-means centres of L2-normalised
descriptors, one vocabulary per route) and its *provenance*: the method and
descriptor parameters, the route, the ids of the passes whose descriptors
trained it, the seed and the sampling.  The provenance travels with every
graph built from the vocabulary (``edge.graphs.build``), so a query pass can
be checked against it anywhere with :func:`ensure_not_trained_on`: the
paper's leave-one-journey-out protocol holds by construction.

On disk a vocabulary is one ``.npz`` file with two arrays: ``words`` and
``provenance`` (a JSON string).  It loads with NumPy alone (no pickle).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edge.errors import ModelError

#: Format tag stored in every vocabulary's provenance.
FORMAT = "edge-vocabulary/1"


def _rows(indices, limit: int = 8) -> str:
    shown = ", ".join(str(int(i)) for i in indices[:limit])
    return shown + (f", ... ({len(indices)} in all)" if len(indices) > limit else "")


def check_words(words: np.ndarray, what: str = "the vocabulary", advice: str = "") -> None:
    """ModelError unless every word of ``words (K, D)`` is non-zero and no two are equal.

    A zero word or a repeated word is a degenerate vocabulary (a k-means run
    on too few distinct samples, a damaged or wrong file): its histogram
    bins are dead or split arbitrarily.  The message says how many words
    are bad and which (counted from 0), then ``advice`` (default: train it again
    or check the file).
    """
    zero = np.flatnonzero(~np.any(words != 0, axis=1))
    if len(zero):
        raise ModelError(
            f"{what} has {len(zero)} all-zero word(s) of {len(words)} (words {_rows(zero)}, "
            "counted from 0); "
            "a vocabulary needs non-zero words: "
            + (advice or "train it again (more descriptors, fewer words) or check the file"))
    _, first, counts = np.unique(np.ascontiguousarray(words), axis=0, return_index=True,
                                 return_counts=True)
    if np.any(counts > 1):
        keep = np.zeros(len(words), bool)
        keep[first] = True
        repeated = np.flatnonzero(~keep)
        raise ModelError(
            f"{what} has {len(repeated)} duplicated word(s) of {len(words)} (words "
            f"{_rows(repeated)}, counted from 0, repeat earlier ones); a vocabulary needs distinct words: "
            + (advice or "train it again with fewer words or more (and more varied) descriptors, "
               "or check the file"))


@dataclass(frozen=True)
class Vocabulary:
    """Visual words and their provenance.

    Attributes
    ----------
    words : ``(K, D) float32`` word centres, one per row.
    method : descriptor method name (``edge.descriptors.METHOD_NAMES``).
    trained_on : ids of the passes whose descriptors trained the words, or
        ``None`` when unknown (a vocabulary imported without that record).
    route : the route (corridor) of those passes, or ``None`` when unknown.
    params : descriptor parameters used for training (``describe(**params)``).
    seed : seed of the sampling and of k-means, or ``None``.
    source : how the words were made: ``"kmeans"``, ``"minibatch-kmeans"`` or
        ``"mat:<file name>"``.
    sampling : how descriptors were sampled (``frames_per_pass``,
        ``descriptors_per_frame``, ``n_samples``, ...).
    extra : further facts (k-means iterations, inertia, source hash, ...).
    """

    words: np.ndarray
    method: str
    trained_on: tuple[str, ...] | None
    route: str | None = None
    params: dict = field(default_factory=dict)
    seed: int | None = None
    source: str = "kmeans"
    sampling: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            w = np.asarray(self.words, dtype=np.float32)
        except (TypeError, ValueError) as exc:
            raise ModelError(f"vocabulary words must be a numeric (K, D) array ({exc})") from None
        if w.ndim != 2 or w.shape[0] < 1 or w.shape[1] < 1:
            raise ModelError(f"vocabulary words must be a (K, D) array, got shape {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ModelError(f"vocabulary for {self.method!r} has NaN or infinite words")
        check_words(w, f"the {self.method} vocabulary")
        object.__setattr__(self, "words", np.ascontiguousarray(w))
        if self.trained_on is not None:
            object.__setattr__(self, "trained_on", tuple(str(p) for p in self.trained_on))

    def __repr__(self) -> str:
        trained = "unknown" if self.trained_on is None else ", ".join(self.trained_on)
        return (f"Vocabulary({self.method}, K={self.k}, D={self.dim}, route={self.route}, "
                f"trained_on=[{trained}], seed={self.seed}, source={self.source})")

    @property
    def k(self) -> int:
        """Number of words ``K``."""
        return int(self.words.shape[0])

    @property
    def dim(self) -> int:
        """Descriptor dimension ``D``."""
        return int(self.words.shape[1])

    def words_sha256(self) -> str:
        """sha256 of the float32 little-endian word bytes (identifies the words)."""
        return hashlib.sha256(self.words.astype("<f4").tobytes()).hexdigest()

    def provenance(self) -> dict:
        """Everything but the words, JSON-serialisable, plus ``k``, ``dim`` and the words' hash."""
        return {
            "format": FORMAT,
            "method": self.method,
            "k": self.k,
            "dim": self.dim,
            "route": self.route,
            "trained_on": None if self.trained_on is None else list(self.trained_on),
            "params": dict(self.params),
            "seed": self.seed,
            "source": self.source,
            "sampling": dict(self.sampling),
            "extra": dict(self.extra),
            "words_sha256": self.words_sha256(),
        }

    def save(self, path) -> Path:
        """Write the vocabulary to ``path`` (an ``.npz`` file, written as named); return it."""
        from edge.npzfile import write_npz

        return write_npz(path, {"words": self.words}, self.provenance())

    @classmethod
    def load(cls, path) -> Vocabulary:
        """Read a vocabulary written by :meth:`save`; ModelError if it is not one."""
        from edge.npzfile import read_npz

        path = Path(path)
        advice = "give a vocabulary made by 'edge vocab train' or 'edge vocab import'"
        arrays, prov = read_npz(path, ("words",), "vocabulary", advice,
                                missing_advice="train one with 'edge vocab train'")
        if prov.get("format") != FORMAT:
            raise ModelError(
                f"{path}: unknown vocabulary format {prov.get('format')!r} (expected {FORMAT!r})"
            )
        if not isinstance(prov.get("method"), str):
            raise ModelError(f"{path}: the vocabulary's provenance names no method; {advice}")
        vocab = cls.from_provenance(arrays["words"], prov, path, advice)
        if prov.get("words_sha256") not in (None, vocab.words_sha256()):
            raise ModelError(f"{path}: words do not match their recorded sha256; the file is damaged")
        return vocab

    @classmethod
    def from_provenance(cls, words: np.ndarray, prov: dict, path, advice: str) -> Vocabulary:
        """The vocabulary of ``words`` with the provenance ``prov`` read from file ``path``."""
        try:
            return cls(
                words=words,
                method=prov["method"],
                trained_on=prov.get("trained_on"),
                route=prov.get("route"),
                params=prov.get("params") or {},
                seed=prov.get("seed"),
                source=prov.get("source", "kmeans"),
                sampling=prov.get("sampling") or {},
                extra=prov.get("extra") or {},
            )
        except ModelError as exc:
            raise ModelError(f"{path}: {exc}") from None
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ModelError(f"{path}: the provenance is malformed ({exc}); {advice}") from None


def _provenance_of(vocab) -> dict | None:
    if isinstance(vocab, Vocabulary):
        return vocab.provenance()
    if isinstance(vocab, dict):
        return vocab
    if hasattr(vocab, "vocabulary"):  # an edge.graphs.runtime.Encoder
        return vocab.vocabulary
    raise TypeError(f"expected a Vocabulary, a provenance dict or an Encoder, got {type(vocab)!r}")


def ensure_not_trained_on(vocab, pass_id: str | Iterable[str], allow_unknown: bool = False) -> None:
    """Refuse to match ``pass_id`` with a vocabulary whose training saw it.

    Parameters
    ----------
    vocab : a :class:`Vocabulary`, its :meth:`~Vocabulary.provenance` dict, or
        an ``edge.graphs.runtime.Encoder`` (its graph carries the provenance;
        an encoder without a vocabulary, encoding ``"none"``, always passes).
    pass_id : one query pass id, or several.
    allow_unknown : accept a vocabulary whose training passes are unknown
        (imported without ``trained_on``); by default that is refused, since
        leave-one-journey-out cannot be shown.

    Raises
    ------
    ModelError
        naming the pass, the vocabulary's route and training passes.
    """
    prov = _provenance_of(vocab)
    if prov is None:
        return
    ids = [pass_id] if isinstance(pass_id, str) else list(pass_id)
    trained = prov.get("trained_on")
    what = f"the {prov.get('method')} vocabulary (K={prov.get('k')}, route {prov.get('route')})"
    if trained is None:
        if allow_unknown:
            return
        raise ModelError(
            f"{what} does not record which passes trained it, so query pass "
            f"{', '.join(map(repr, ids))} cannot be shown to be held out; re-import it with "
            "--trained-on PASS_ID,... or train one with 'edge vocab train'"
        )
    seen = sorted(set(ids) & set(trained))
    if seen:
        raise ModelError(
            f"query pass {', '.join(map(repr, seen))} was used to train {what} "
            f"(trained on {', '.join(trained)}); train a vocabulary without it "
            "(leave-one-journey-out)"
        )
