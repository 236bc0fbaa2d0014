"""Vocabularies: provenance, leave-one-journey-out guard, training from passes, .mat import."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import ConfigError, InputDataError, ModelError, PassError
from edge.vocab import Vocabulary, ensure_not_trained_on, import_mat, train_vocabulary


def _vocab(trained_on=("C1_P01", "C1_P02"), k=5, dim=8):
    rng = np.random.default_rng(0)
    return Vocabulary(rng.standard_normal((k, dim)).astype(np.float32), "sf_gabor", trained_on, "C1",
                      params={"sigma": 2}, seed=3)


def test_save_load_round_trip(tmp_path):
    v = _vocab()
    path = v.save(tmp_path / "sub" / "C1_sf_gabor.npz")
    assert path.name == "C1_sf_gabor.npz"
    w = Vocabulary.load(path)
    np.testing.assert_array_equal(w.words, v.words)
    assert w.words.dtype == np.float32
    assert w.provenance() == v.provenance()
    assert (w.method, w.trained_on, w.route, w.params, w.seed, w.k, w.dim) == (
        "sf_gabor", ("C1_P01", "C1_P02"), "C1", {"sigma": 2}, 3, 5, 8)
    assert repr(w) == ("Vocabulary(sf_gabor, K=5, D=8, route=C1, trained_on=[C1_P01, C1_P02], "
                       "seed=3, source=kmeans)")


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(ModelError, match="missing.npz not found"):
        Vocabulary.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="bad.npz is not an edge vocabulary"):
        Vocabulary.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, words=np.zeros((2, 2)))
    with pytest.raises(ModelError, match="other.npz is not an edge vocabulary"):
        Vocabulary.load(other)


def test_damaged_words_are_detected(tmp_path):
    import json

    v = _vocab()
    prov = v.provenance()
    path = tmp_path / "v.npz"
    np.savez(path, words=v.words + 1, provenance=np.array(json.dumps(prov)))
    with pytest.raises(ModelError, match="do not match their recorded sha256"):
        Vocabulary.load(path)


def test_ensure_not_trained_on():
    v = _vocab()
    ensure_not_trained_on(v, "C1_P03")
    ensure_not_trained_on(v.provenance(), ["C1_P03", "C1_P04"])
    with pytest.raises(ModelError, match="query pass 'C1_P02' was used to train the sf_gabor vocabulary"):
        ensure_not_trained_on(v, "C1_P02")
    with pytest.raises(ModelError, match="'C1_P01'"):
        ensure_not_trained_on(v.provenance(), ["C1_P05", "C1_P01"])


def test_unknown_training_passes_are_refused_unless_allowed():
    v = _vocab(trained_on=None)
    with pytest.raises(ModelError, match="does not record which passes trained it"):
        ensure_not_trained_on(v, "C1_P03")
    ensure_not_trained_on(v, "C1_P03", allow_unknown=True)


def test_ensure_not_trained_on_reads_an_encoders_graph(tmp_path):
    pytest.importorskip("onnx")
    from test_graphs_artifact import toy_descriptor

    from edge.graphs.build import build_model, save_model
    from edge.graphs.runtime import load_encoder

    v = Vocabulary(np.abs(np.random.default_rng(1).standard_normal((4, 16))), "sf_gabor",
                   ["C2_P01"], "C2")
    save_model(build_model("sf_gabor", "ha", v, descriptor=toy_descriptor()), tmp_path / "m.onnx")
    enc = load_encoder(tmp_path / "m.onnx")
    ensure_not_trained_on(enc, "C2_P02")
    with pytest.raises(ModelError, match="C2_P01"):
        ensure_not_trained_on(enc, "C2_P01")


# ------------------------------------------------------------------ training from passes


def _smooth_frames(n, seed):
    import cv2

    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (n, 12, 21, 3), dtype=np.uint8)
    return [cv2.resize(s, (208, 117), interpolation=cv2.INTER_LINEAR) for s in small]


@pytest.fixture(scope="module")
def passes(tmp_path_factory):
    from edge.passes import PassWriter

    root = tmp_path_factory.mktemp("passes")
    out = []
    for route, p in (("C1", 1), ("C1", 2), ("C1", 3), ("C2", 1)):
        path = root / route / f"{route}_P0{p}.pass"
        with PassWriter(path, {"route": route, "metres_per_tick": 0.1}, durable=False) as w:
            for i, f in enumerate(_smooth_frames(6, seed=10 * p + len(route))):
                w.add_frame(f, 0.1 * i, 1.7e9 + 0.1 * i)
                w.add_wheel(0.1 * i + 0.05, i)
        out.append(path)
    return out


def test_train_records_provenance_and_is_reproducible(passes):
    kw = dict(method="dsift", k=6, seed=4, frames_per_pass=5, descriptors_per_frame=30,
              show_progress=False)
    v = train_vocabulary(passes[:2], **kw)
    assert v.words.shape == (6, 128) and v.words.dtype == np.float32
    assert v.trained_on == ("C1_P01", "C1_P02") and v.route == "C1"
    assert (v.method, v.seed, v.source) == ("dsift", 4, "kmeans")
    assert v.sampling["frames_per_pass"] == 5 and v.sampling["descriptors_per_frame"] == 30
    assert v.sampling["n_drawn"] == 2 * 5 * 30
    assert v.extra["max_iter"] == 20
    again = train_vocabulary(passes[:2], **kw)
    np.testing.assert_array_equal(again.words, v.words)
    other = train_vocabulary(passes[:2], **{**kw, "seed": 5})
    assert not np.array_equal(other.words, v.words)
    with pytest.raises(ModelError, match="C1_P01"):
        ensure_not_trained_on(v, "C1_P01")
    ensure_not_trained_on(v, "C1_P03")


def test_samples_are_drawn_with_replacement(passes):
    from edge.passes import open_pass
    from edge.vocab.train import describer, sample_pass

    describe, window = describer("dsift", {})
    # 50 draws from a 6-frame pass: frames repeat, and each draw contributes its own descriptors
    s = sample_pass(open_pass(passes[0]), describe, window, 50, 7, seed=0, show_progress=False)
    assert s.shape == (350, 128)
    again = sample_pass(open_pass(passes[0]), describe, window, 50, 7, seed=0, show_progress=False)
    np.testing.assert_array_equal(again, s)  # a pass's draws depend on the seed and its id only
    other = sample_pass(open_pass(passes[0]), describe, window, 50, 7, seed=1, show_progress=False)
    assert not np.array_equal(other, s)


def test_train_errors(passes, tmp_path):
    with pytest.raises(ConfigError, match=r"one route, but the passes are of routes \['C1', 'C2'\]"):
        train_vocabulary([passes[0], passes[3]], "dsift", 4, frames_per_pass=2,
                         descriptors_per_frame=5, show_progress=False)
    with pytest.raises(ConfigError, match="only 20 non-zero descriptors were sampled for 50 words"):
        train_vocabulary(passes[:1], "dsift", 50, frames_per_pass=2, descriptors_per_frame=10,
                         show_progress=False)
    with pytest.raises(ConfigError, match="k must be a positive integer"):
        train_vocabulary(passes[:1], "dsift", 0, show_progress=False)
    with pytest.raises(ConfigError, match="no passes given"):
        train_vocabulary([], "dsift", 4, show_progress=False)
    with pytest.raises(ConfigError, match="unknown k-means initialisation 'kpp'"):
        train_vocabulary(passes[:1], "dsift", 4, init="kpp", show_progress=False)
    with pytest.raises(ConfigError, match="unknown k-means algorithm"):
        train_vocabulary(passes[:1], "dsift", 4, algorithm="birch", show_progress=False)


def test_incomplete_pass_is_refused(tmp_path):
    from edge.passes import PassWriter

    path = tmp_path / "C1_P09.pass"
    w = PassWriter(path, {"route": "C1", "metres_per_tick": 0.1}, durable=False)
    w.add_frame(_smooth_frames(1, 0)[0], 0.0, 1.7e9)
    w.commit()
    try:
        with pytest.raises(PassError, match="C1_P09 is incomplete"):
            train_vocabulary([path], "dsift", 2, frames_per_pass=1, descriptors_per_frame=4,
                             show_progress=False)
    finally:
        w.abandon()


def test_minibatch_and_graph_engine(passes):
    pytest.importorskip("onnx")
    v = train_vocabulary(passes[:1], "dsift", 5, frames_per_pass=4, descriptors_per_frame=20,
                         algorithm="minibatch", engine="graph", init="k-means++", show_progress=False)
    assert v.source == "minibatch-kmeans" and v.sampling["engine"] == "graph"
    assert v.extra["init"] == "k-means++"
    assert v.words.shape == (5, 128)


# ------------------------------------------------------------------ MATLAB import


def test_import_mat_reads_vwords_d_by_k(tmp_path):
    import scipy.io

    rng = np.random.default_rng(2)
    vwords = rng.standard_normal((128, 40)).astype(np.float32)  # D x K, as the reference stores it
    path = tmp_path / "dict_C1.mat"
    scipy.io.savemat(path, {"VWords": vwords})
    v = import_mat(path, "dsift", trained_on=["C1_P02", "C1_P03"], route="C1")
    assert v.words.shape == (40, 128) and v.words.dtype == np.float32
    np.testing.assert_array_equal(v.words, vwords.T)
    assert v.source == "mat:dict_C1.mat" and v.trained_on == ("C1_P02", "C1_P03")
    assert v.extra["layout"] == "D x K"
    with pytest.raises(ModelError, match="C1_P03"):
        ensure_not_trained_on(v, "C1_P03")
    unknown = import_mat(path, "dsift")
    assert unknown.trained_on is None
    with pytest.raises(ModelError, match="--trained-on"):
        ensure_not_trained_on(unknown, "C1_P01")
    back = Vocabulary.load(unknown.save(tmp_path / "v.npz"))
    assert back.trained_on is None


def test_import_mat_errors(tmp_path):
    import scipy.io

    path = tmp_path / "words.mat"
    scipy.io.savemat(path, {"Centers": np.random.default_rng(0).random((128, 4), dtype=np.float32)})
    with pytest.raises(InputDataError, match=r"words.mat has no variable 'VWords' \(found: Centers\)"):
        import_mat(path, "dsift")
    v = import_mat(path, "dsift", variable="Centers")
    assert v.words.shape == (4, 128)
    scipy.io.savemat(path, {"VWords": np.zeros((50, 4), np.float32)})
    with pytest.raises(InputDataError, match="50 x 4, but dsift descriptors are 128-d"):
        import_mat(path, "dsift")
    with pytest.raises(InputDataError, match="not found"):
        import_mat(tmp_path / "nope.mat", "dsift")
    (tmp_path / "junk.mat").write_bytes(b"\x00" * 200)
    with pytest.raises(InputDataError, match="junk.mat cannot be read"):
        import_mat(tmp_path / "junk.mat", "dsift")
