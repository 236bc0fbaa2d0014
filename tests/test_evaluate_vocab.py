"""Leave-one-journey-out vocabularies: provenance, cache, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import EdgeError, EvaluationError
from edge.evaluate.vocabularies import check_not_trained_on, load_words, train, vocab_ref


def _samples(tmp_path, n=3, rows=60):
    rng = np.random.default_rng(2)
    paths = []
    for i in range(n):
        p = tmp_path / f"P{i}.npy"
        np.save(p, rng.standard_normal((rows, 8)).astype(np.float32))
        paths.append(p)
    return paths


def test_vocabulary_records_its_training_passes_and_is_cached(tmp_path):
    smp = _samples(tmp_path)
    ref = vocab_ref(tmp_path, "C1", "C1_P04", "sf_gabor", "ha", 5, smp, 5, seed=0)
    path = train(ref, "sf_gabor", "C1", ["C1_P01", "C1_P02", "C1_P03"], smp, 5, 5, 0)
    assert load_words(path).shape == (5, 8)
    check_not_trained_on(path, "C1_P04")  # the held-out pass: allowed
    with pytest.raises(EdgeError, match="C1_P02"):
        check_not_trained_on(path, "C1_P02")
    mtime = path.stat().st_mtime_ns
    assert train(ref, "sf_gabor", "C1", ["C1_P01", "C1_P02", "C1_P03"], smp, 5, 5, 0) == path
    assert path.stat().st_mtime_ns == mtime
    # other samples, another key and file
    other = vocab_ref(tmp_path, "C1", "C1_P04", "sf_gabor", "ha", 5, smp[:2], 5, seed=0)
    assert other.path != ref.path and other.name == ref.name


def test_too_few_samples_for_k_is_an_evaluation_error(tmp_path):
    smp = _samples(tmp_path, n=1, rows=4)
    ref = vocab_ref(tmp_path, "C1", "C1_P02", "dsift", "vlad", 10, smp, 5, seed=0)
    with pytest.raises(EvaluationError, match="4 training descriptors for K=10"):
        train(ref, "dsift", "C1", ["C1_P01"], smp, 10, 5, 0)
