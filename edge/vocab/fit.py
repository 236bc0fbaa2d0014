"""The one k-means step from descriptor samples to a :class:`~edge.vocab.Vocabulary`.

``edge vocab train`` (:func:`edge.vocab.train.train_vocabulary`), the
evaluation's leave-one-journey-out vocabularies
(:mod:`edge.evaluate.vocabularies`) and the benchmarks all end here, so a
vocabulary trained for the device and one trained by ``edge evaluate`` on
the same passes are the same words (docs/METHOD.md, "Vocabularies and
encodings"):

- the samples of each training pass are drawn by
  :func:`edge.vocab.train.sample_pass` (seeded by the seed and the pass id);
- they are joined in the order of the pass ids, whatever order the caller
  gives them in;
- zero-norm descriptors (flat patches) are left out, as the encoders leave
  them out;
- k-means is :func:`kmeans`: Lloyd, one run, ``max_iter`` iterations,
  initialised from K distinct samples (VLFeat's default), scikit-learn's
  default tolerance.

Build-time only: needs scikit-learn.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from edge.errors import ConfigError
from edge.vocab.model import Vocabulary, check_words

ALGORITHMS = ("kmeans", "minibatch")
INITS = ("random", "k-means++")


def kmeans(samples: np.ndarray, k: int, seed: int, max_iter: int = 20, algorithm: str = "kmeans",
           init: str = "random", threads: int | None = 1):
    """k-means centres ``(k, D) float32`` of ``samples (M, D)`` and facts about the run.

    ``threads`` limits BLAS/OpenMP threads during the fit (None: the libraries'
    default; oversubscribed OpenMP threads on a shared machine made the same
    fit about 20 times slower).
    """
    from sklearn.cluster import KMeans, MiniBatchKMeans
    from threadpoolctl import threadpool_limits

    if init not in INITS:
        raise ConfigError(f"unknown k-means initialisation {init!r}; choose one of {', '.join(INITS)}")
    if algorithm == "kmeans":
        km = KMeans(n_clusters=k, init=init, n_init=1, max_iter=max_iter, random_state=seed)
    elif algorithm == "minibatch":
        km = MiniBatchKMeans(n_clusters=k, init=init, n_init=1, max_iter=max_iter,
                             batch_size=max(4096, 4 * k), random_state=seed)
    else:
        raise ConfigError(f"unknown k-means algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    with threadpool_limits(limits=threads):
        km.fit(samples)
    facts = {"algorithm": type(km).__name__, "init": init, "max_iter": max_iter,
             "n_iter": int(km.n_iter_), "inertia": float(km.inertia_)}
    return km.cluster_centers_.astype(np.float32), facts


def join_samples(samples_by_pass: Mapping[str, np.ndarray]) -> tuple[np.ndarray, int, list[str]]:
    """The training samples of all passes, in pass-id order, without zero-norm rows.

    Returns ``(samples (M, D) float32, rows drawn before dropping, pass ids)``.
    """
    if not samples_by_pass:
        raise ConfigError("no passes given to train a vocabulary from")
    ids = sorted(samples_by_pass)
    drawn = np.concatenate([np.asarray(samples_by_pass[p], dtype=np.float32) for p in ids])
    kept = drawn[np.einsum("ij,ij->i", drawn, drawn) > 0]
    return kept, int(len(drawn)), ids


def fit_vocabulary(samples_by_pass: Mapping[str, np.ndarray], method: str, k: int, seed: int,
                   route: str, params: dict | None = None, max_iter: int = 20,
                   algorithm: str = "kmeans", init: str = "random", threads: int | None = 1,
                   sampling: dict | None = None, extra: dict | None = None) -> Vocabulary:
    """k-means of the joined samples (module docstring) as a :class:`Vocabulary`.

    Parameters
    ----------
    samples_by_pass : pass id -> that pass's ``(n, D)`` samples (zero rows allowed).
    method, params : the descriptor method and its parameters.
    k, seed, max_iter, algorithm, init, threads : as :func:`kmeans`.
    route : the route the passes belong to.
    sampling : how the samples were drawn (recorded in the provenance; ``n_drawn``
        and ``n_samples`` are added).
    extra : more facts for the provenance (the k-means facts are added).

    Raises
    ------
    ConfigError
        when fewer non-zero samples than ``k`` were drawn.
    ModelError
        when k-means gives zero or repeated words (fewer distinct samples than ``k``).
    """
    samples, drawn, ids = join_samples(samples_by_pass)
    if len(samples) < k:
        raise ConfigError(
            f"only {len(samples)} non-zero descriptors were sampled for {k} words; sample more "
            "(frames_per_pass, descriptors_per_frame) or use fewer words"
        )
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"unknown k-means algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    words, facts = kmeans(samples, int(k), int(seed), int(max_iter), algorithm, init, threads)
    check_words(words, f"k-means of {len(samples)} descriptors into {k} words",
                advice=f"the samples hold fewer than {k} distinct descriptors; use fewer words "
                "(--k) or sample more frames and descriptors (--frames-per-pass, "
                "--descriptors-per-frame) from more varied passes")
    return Vocabulary(
        words=words, method=method, trained_on=ids, route=route, params=dict(params or {}),
        seed=int(seed), source="kmeans" if algorithm == "kmeans" else "minibatch-kmeans",
        sampling={**dict(sampling or {}), "n_drawn": drawn, "n_samples": int(len(samples))},
        extra={**dict(extra or {}), **facts},
    )
