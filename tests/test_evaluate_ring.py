"""The evaluation describes space-time methods as the device does: through its ring.

ST_GABOR, ST_GAUSS and HOG3D are built as ring models (``edge.graphs.ring_build``)
and the device's stream encoder keeps their channel maps in a ring; the
evaluation's encodings go the same way (``edge.evaluate.features.RingDescriber``).
Checked here: its descriptors against the NumPy reference and the whole-window
graph (the parity tolerance of the graphs, 1e-4), one channel map computed per
frame of a pass, the encodings against the device's own ring model run by
``edge.graphs.stream.encode_pass``, and cache keys that name the graphs.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")

from test_graphs_lobe_parity import _synthetic  # noqa: E402

from edge.descriptors import get_method  # noqa: E402
from edge.evaluate import features  # noqa: E402

RING_METHODS = ("st_gabor", "st_gauss", "hog3d")
#: |graph - reference|, as the parity tests of the descriptor graphs.
REF_TOL = 1e-4


@pytest.fixture(scope="module")
def one_pass(tmp_path_factory):
    from test_evaluate_pipeline import _world

    from edge.evaluate.dataset import list_passes

    world = _world(tmp_path_factory.mktemp("ring-world"), routes=("C1",), passes=1, frames=12)
    return list_passes(world)[0]


@pytest.mark.parametrize("name", RING_METHODS)
def test_ring_descriptors_equal_the_reference_and_the_whole_window_graph(name):
    window = get_method(name).WINDOW
    thumbs = _synthetic("scene", 6, seed=4)
    frames = np.array([0, 2, 5])                  # both padded ends and a stride
    assert features.uses_ring(name) and not features.uses_ring(name, "reference")
    ring = list(features._describe_all(name, thumbs, frames))
    windows = features.frame_windows(len(thumbs), window, name)
    whole = features.describer(name, "graph")
    ref = get_method(name)
    for i, got in zip(frames, ring, strict=True):
        d_ref = float(np.abs(got - ref.describe(thumbs[windows[i]])).max())
        d_whole = float(np.abs(got - whole(thumbs[windows[i]])).max())
        assert d_ref < REF_TOL and d_whole < REF_TOL, (name, i, d_ref, d_whole)


def test_each_frame_of_a_pass_computes_one_channel_map(monkeypatch):
    """Stride 1 over 10 frames: the start computes the first window's maps, then one a frame."""
    rd = features.ring_describer("hog3d")
    ring = rd.stream()
    counted = []
    monkeypatch.setattr(rd, "stream", lambda: ring)
    thumbs = _synthetic("scene", 10, seed=5)
    for _ in features._describe_all("hog3d", thumbs, np.arange(10)):
        counted.append(ring.computed)
    steps = np.diff(counted)
    assert counted[0] <= ring.maps and (steps <= 1).all(), counted
    windows = features.frame_windows(10, rd.window, "hog3d")
    names = {tuple(w[j:j + ring.span]) for w in windows for j in range(ring.maps)}
    assert ring.computed == len(names), "each map (named by its frames) computed once"


@pytest.mark.parametrize("name", ["hog3d"])
def test_encodings_are_the_device_ring_models(name, one_pass, tmp_path):
    """The evaluation's HA encodings of a pass equal ``edge index add``'s (the ring model)."""
    from edge.evaluate.vocabularies import VocabRef
    from edge.graphs.build import build_model, save_model
    from edge.graphs.runtime import load_encoder
    from edge.graphs.stream import encode_pass as device_encode_pass
    from edge.vocab.model import Vocabulary

    rng = np.random.default_rng(0)
    thumbs = _synthetic("scene", 8, seed=6)
    desc = np.concatenate(list(features._describe_all(name, thumbs, np.arange(0, 8, 3))))
    desc = desc[np.linalg.norm(desc, axis=1) > 0]
    words = desc[rng.choice(len(desc), 24, replace=False)]
    vocab = Vocabulary(words=words.astype(np.float32), method=name, trained_on=["other"],
                       route="C1", seed=0)
    vpath = vocab.save(tmp_path / "v.npz")
    model = build_model(name, "ha", vocab)
    assert model.metadata_props and any(p.key == "edge.ring" for p in model.metadata_props)
    save_model(model, tmp_path / "m.onnx")
    device = device_encode_pass(load_encoder(tmp_path / "m.onnx"), one_pass.path,
                                show_progress=False)
    ref = VocabRef(name="C1-ha24", encoding="ha", path=str(vpath), key="ring-test")
    [path] = features.encode_pass(tmp_path / "cache", one_pass, name, [ref])
    ours = np.load(path)
    assert ours.shape == device.shape
    # the same words to float32 rounding: a descriptor within it of two words may move
    moved = np.abs(ours - device).sum() / 2
    assert moved <= 0.001 * device.sum(), (moved, device.sum())


def test_cache_keys_name_the_graphs(one_pass, tmp_path, monkeypatch):
    """An encoding described by other graphs (the whole-window graph, an edited graph) is
    never taken for this one's."""
    from edge.evaluate.vocabularies import VocabRef

    ref = VocabRef(name="v", encoding="ha", path="v.npz", key="k")
    for m in RING_METHODS:
        assert features.graph_key(m)["graph"].startswith("ring:")
    for m in ("sf_gabor", "dsift", "lw_color"):
        assert features.graph_key(m)["graph"].startswith("window:")
    assert features.graph_key("st_gabor", "reference") == {}
    ring = features.encoding_path(tmp_path, one_pass, "st_gabor", ref)
    raw = features.encoding_path(tmp_path, one_pass, "lw_color", None)
    reference = features.encoding_path(tmp_path, one_pass, "st_gabor", ref, backend="reference")
    assert len({ring, reference}) == 2
    monkeypatch.setattr(features, "graph_key", lambda m, b="graph", params=(): {"graph": "ring:edited"})
    assert features.encoding_path(tmp_path, one_pass, "st_gabor", ref) != ring
    assert features.encoding_path(tmp_path, one_pass, "lw_color", None) != raw


def test_fast_path_default_is_every_ha_chi2_method(tmp_path, capsys, monkeypatch):
    import edge.evaluate.run as run_module
    from edge.cli import main
    from edge.evaluate.config import DEFAULT_FAST_PATH, PATCH_METHODS, add_fast_rows, select_rows

    seen = {}
    monkeypatch.setattr(run_module, "run_passes", lambda *a, **kw: seen.update(kw) or "report")
    assert main(["evaluate", "--synthetic", "mini", "--out", str(tmp_path / "o")]) == 0
    assert seen["fast_path"] == DEFAULT_FAST_PATH == "all"
    rows = add_fast_rows(select_rows(""), seen["fast_path"])
    fast = {(r.method, r.fast) for r in rows if r.fast}
    assert fast == {(m, f) for m in PATCH_METHODS for f in ("cells", "cells+projected")}


def test_the_plan_costs_ring_encodings_at_the_ring_rate(one_pass):
    from edge.evaluate.config import select_rows
    from edge.evaluate.plan import _stream_rate, count_tasks
    from edge.evaluate.run import make_preset

    rows = select_rows("hog3d:ha,sf_gabor:ha")
    import dataclasses

    other = dataclasses.replace(one_pass, pass_id="C1_P02")
    tasks = count_tasks([one_pass, other], rows, make_preset("mini"), route_id=False)
    keys = {t.stage: set() for t in tasks}
    for t in tasks:
        keys[t.stage].update(k for k, _ in t.parts if k.split("/")[0] in ("describe", "stream"))
    assert keys["samples"] == {"describe/hog3d", "describe/sf_gabor"}
    assert keys["encodings"] == {"stream/hog3d", "describe/sf_gabor"}
    thumbs = _synthetic("scene", 16, seed=7)
    assert _stream_rate("hog3d", thumbs, 2) > 0


@pytest.mark.parametrize("name", ["sf_gabor", "hog3d"])
def test_fast_rows_are_the_device_fast_models_on_their_grid(name, one_pass, tmp_path):
    """A fast row's encodings (word cells, the fast grid of ``fast_params``) equal those of
    the fast model ``edge graph build --cells --param stride=4`` makes, and are kept apart
    from the same cells on the vocabulary's own grid."""
    from edge.evaluate.vocabularies import VocabRef, cells_ref
    from edge.graphs.build import save_model
    from edge.graphs.cells import build_cells_model
    from edge.graphs.runtime import load_encoder
    from edge.graphs.stream import encode_pass as device_encode_pass
    from edge.vocab.cells import fast_params, word_cells
    from edge.vocab.model import Vocabulary

    rng = np.random.default_rng(1)
    thumbs = _synthetic("scene", 8, seed=7)
    desc = np.concatenate(list(features._describe_all(name, thumbs, np.arange(0, 8, 3))))
    desc = desc[np.linalg.norm(desc, axis=1) > 0]
    vocab = Vocabulary(words=desc[rng.choice(len(desc), 40, replace=False)].astype(np.float32),
                       method=name, trained_on=["other"], route="C1", seed=0)
    vpath = vocab.save(tmp_path / "v.npz")
    exact = VocabRef(name="C1-ha40", encoding="ha", path=str(vpath), key="grid-test")
    fast = cells_ref(exact, 4, seed=0, params=fast_params(name))
    same_grid = cells_ref(exact, 4, seed=0)
    assert fast.params == tuple(fast_params(name).items()) and fast.key != same_grid.key
    assert features.encoding_path(tmp_path, one_pass, name, fast) \
        != features.encoding_path(tmp_path, one_pass, name, same_grid)
    cells = word_cells(vocab, cells=4, seed=0, spill=0.0)  # as cells_ref without samples
    save_model(build_cells_model(name, "ha", cells, params=fast_params(name)), tmp_path / "f.onnx")
    device = device_encode_pass(load_encoder(tmp_path / "f.onnx"), one_pass.path,
                                show_progress=False)
    ours, own_grid = (np.load(p) for p in features.encode_pass(tmp_path / "cache", one_pass, name,
                                                               [fast, same_grid]))
    assert ours.shape == device.shape
    assert ours.sum() < own_grid.sum()  # fewer descriptors vote on the sparser grid
    moved = np.abs(ours - device).sum() / 2  # float32 rounding may move a tied vote
    assert moved <= 0.001 * device.sum(), (moved, device.sum())
