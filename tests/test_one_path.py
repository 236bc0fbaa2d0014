"""One path from training to the device: the evaluation measures what the device runs.

For one held-out pass, ``edge vocab train`` + ``edge graph build`` +
``edge index add`` + ``edge replay --no-filter`` must give exactly the
per-frame best matches of the evaluation's single-frame row for that pass
and method (same vocabulary words, same encodings, same scores, same ties).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.cli import main

HELD_OUT = "C1_P02"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    from test_evaluate_pipeline import _world

    return _world(tmp_path_factory.mktemp("one_path_world"), routes=("C1",), passes=4, frames=14)


@pytest.fixture(scope="module")
def evaluated(world, tmp_path_factory):
    """The evaluation's single-frame SF_GABOR HA rows (TINY preset), route given."""
    from test_evaluate_pipeline import TINY

    from edge.evaluate.config import Row
    from edge.evaluate.dataset import list_passes
    from edge.evaluate.pipeline import evaluate

    out = tmp_path_factory.mktemp("one_path_eval")
    rows = [Row("sf_gabor", "ha", "chi2"), Row("sf_gabor", "vlad", "hellinger")]
    res = json.loads(evaluate(out, list_passes(world), rows, TINY, jobs=1, seed=0,
                              route_id=False).read_text())
    return out / "cache", {f"{r['method']}-{r['encoding']}": r for r in res["rows"]}


def _device(world, tmp_path, encoding: str, k: int):
    """The vocabulary words, the held-out pass's encodings in the index, and the best-match
    positions of its every frame, as the device answers."""
    from test_evaluate_pipeline import TINY

    from edge.replay import replay

    vocab, model, index = tmp_path / "v.npz", tmp_path / "m.onnx", tmp_path / "site.sqlite"
    assert main(["vocab", "train", str(world / "C1"), "--exclude", HELD_OUT, "--method",
                 "sf_gabor", "--k", str(k), "--seed", "0",
                 "--frames-per-pass", str(TINY.frames_per_pass),
                 "--descriptors-per-frame", str(TINY.descriptors_per_frame),
                 "--iterations", str(TINY.kmeans_iterations), "--engine", "graph",
                 "--out", str(vocab)]) == 0
    assert main(["graph", "build", "--method", "sf_gabor", "--encoding", encoding,
                 "--vocab", str(vocab), "--out", str(model)]) == 0
    assert main(["index", "add", str(world / "C1"), "--index", str(index),
                 "--model", str(model)]) == 0
    result = replay(world / "C1" / f"{HELD_OUT}.pass", index, model, use_filter=False)
    assert result.excluded_self
    from edge.index.build import model_sha256
    from edge.index.store import open_index
    from edge.vocab.model import Vocabulary

    with open_index(index) as ix:
        db = ix.load_encodings(model_sha256(model))
    rows = db.to_dense()[db.pass_ids == HELD_OUT]
    return Vocabulary.load(vocab).words, rows, result.match_position


def _evaluation(cache, row: dict, encoding: str, k: int):
    """The same three things from the evaluation's cache and match file."""
    from edge.vocab.model import Vocabulary

    name = f"C1-minus-{HELD_OUT}-{encoding}{k}"
    (vocab,) = (cache / "vocabularies" / "sf_gabor").glob(f"{name}-*.npz")
    (codes,) = (cache / "encodings" / "sf_gabor" / HELD_OUT).glob(f"{name}-*.npy")
    match = next(m for m in row["matches"] if m["query"] == HELD_OUT)
    with np.load(match["path"]) as z:
        best = z["db_pos"][z["best_all"]]
    return Vocabulary.load(vocab).words, np.load(codes), best


@pytest.mark.parametrize("encoding, k", [("ha", 64), ("vlad", 4)])
def test_device_answers_the_evaluations_best_matches(world, evaluated, tmp_path, encoding, k):
    cache, rows = evaluated
    want_words, want_codes, want_best = _evaluation(cache, rows[f"sf_gabor-{encoding}"],
                                                    encoding, k)
    words, codes, best = _device(world, tmp_path, encoding, k)
    np.testing.assert_array_equal(words, want_words)  # one sampling, one k-means
    np.testing.assert_array_equal(codes, want_codes)  # one encoder: the device's graph
    assert want_best.shape == best.shape == (14,)
    np.testing.assert_array_equal(best, want_best)  # one scoring, ties broken alike
