"""Model artifacts: build, manifest, hash check, refusal of external data and custom operators."""

from __future__ import annotations

import json

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper  # noqa: E402

from edge.errors import ConfigError, ModelError  # noqa: E402
from edge.graphs.artifact import (  # noqa: E402
    check_model_bytes,
    manifest_path,
    read_verified,
    scan_model,
    sha256_bytes,
)
from edge.graphs.build import build_model, save_model  # noqa: E402
from edge.graphs.builder import GraphBuilder  # noqa: E402
from edge.vocab import Vocabulary  # noqa: E402


def toy_descriptor(window: int = 1, dim: int = 16, seed: int = 0, stride: int = 8, single: bool = False):
    """A small descriptor graph with the edge contract: ``frames (W,117,208,3) uint8 ->
    descriptors (N, dim)`` L2-normalised rows (a random strided conv on grey, ReLU).
    ``single`` pools to one descriptor per frame (like LW_COLOR)."""
    rng = np.random.default_rng(seed)
    g = GraphBuilder("toy")
    x = g.input("frames", TensorProto.UINT8, [window, 117, 208, 3])
    f = g.op("Cast", [x], to=TensorProto.FLOAT)
    f = g.op("ReduceMean", [f], axes=[3], keepdims=0)
    f = g.op("Unsqueeze", [f, g.const(np.array([0], np.int64))])
    w = g.const(rng.standard_normal((dim, window, 8, 8)).astype(np.float32))
    y = g.op("Relu", [g.op("Conv", [f, w], strides=[stride, stride])])
    if single:
        y = g.op("ReduceMean", [y], axes=[2, 3], keepdims=1)
    y = g.op("Transpose", [g.op("Reshape", [y, g.const(np.array([dim, -1], np.int64))])], perm=[1, 0])
    n = g.op("Max", [g.op("ReduceL2", [y], axes=[1], keepdims=1), g.const(np.array([1e-12], np.float32))])
    g.output(g.op("Div", [y, n]), "descriptors", TensorProto.FLOAT, [1 if single else "N", dim])
    return g.model()


def toy_vocab(k: int = 12, dim: int = 16, method: str = "sf_gabor", seed: int = 0) -> Vocabulary:
    rng = np.random.default_rng(seed)
    return Vocabulary(np.abs(rng.standard_normal((k, dim))).astype(np.float32), method,
                      ["C1_P01", "C1_P02"], "C1", params={}, seed=seed)


def _write_with_manifest(model, path):
    """Save any model with a manifest whose hash is right (bypassing edge's own write checks)."""
    data = model.SerializeToString()
    path.write_bytes(data)
    manifest_path(path).write_text(json.dumps({
        "format": "edge-model-manifest/1", "sha256": sha256_bytes(data), "size": len(data),
        "metadata": {p.key: p.value for p in model.metadata_props}}))


@pytest.fixture()
def built(tmp_path):
    model = build_model("sf_gabor", "ha", toy_vocab(), descriptor=toy_descriptor())
    path = tmp_path / "toy_ha.onnx"
    return path, save_model(model, path)


def test_manifest_describes_the_model(built):
    path, manifest = built
    data = path.read_bytes()
    assert manifest == json.loads(manifest_path(path).read_text())
    assert manifest["sha256"] == sha256_bytes(data) and manifest["size"] == len(data)
    assert manifest["external_data"] == "none"
    assert manifest["op_domains"] == [""]
    assert {"MatMul", "ArgMax", "ScatterElements", "Conv"} <= set(manifest["op_types"])
    assert manifest["inputs"] == [{"name": "frames", "dtype": "uint8", "shape": [1, 117, 208, 3]}]
    assert manifest["outputs"] == [{"name": "encoding", "dtype": "float", "shape": [12]}]
    meta = manifest["metadata"]
    assert meta["edge.method"] == "sf_gabor" and meta["edge.encoding"] == "ha"
    assert meta["edge.scoring"] == "chi2" and meta["edge.window"] == "1"
    assert meta["edge.dim"] == "12" and meta["edge.words"] == "12"
    prov = json.loads(meta["edge.vocabulary"])
    assert prov["trained_on"] == ["C1_P01", "C1_P02"] and prov["route"] == "C1"


def test_scan_reads_what_onnx_reads(built):
    path, _ = built
    model = onnx.load(str(path))
    scan = scan_model(path.read_bytes())
    assert scan["op_types"] == sorted({n.op_type for n in model.graph.node})
    assert scan["metadata"] == {p.key: p.value for p in model.metadata_props}
    assert scan["opset_imports"] == [{"domain": o.domain, "version": o.version} for o in model.opset_import]
    assert scan["external_tensors"] == []


def test_verified_read_accepts_the_untouched_model(built):
    path, manifest = built
    data, m = read_verified(path)
    assert data == path.read_bytes() and m == manifest


def test_one_changed_byte_is_refused(built):
    path, _ = built
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(ModelError, match=r"toy_ha\.onnx.*does not match its manifest"):
        read_verified(path)


def test_missing_manifest_is_refused(built):
    path, _ = built
    manifest_path(path).unlink()
    with pytest.raises(ModelError, match="no manifest toy_ha.onnx.json"):
        read_verified(path)


def test_missing_model_names_the_file(tmp_path):
    with pytest.raises(ModelError, match="nothere.onnx not found"):
        read_verified(tmp_path / "nothere.onnx")


def test_model_with_external_data_is_refused_even_with_a_right_hash(tmp_path):
    from onnx.external_data_helper import convert_model_to_external_data

    model = toy_descriptor()
    convert_model_to_external_data(model, all_tensors_to_one_file=True, location="weights.bin",
                                   size_threshold=0)
    path = tmp_path / "external.onnx"
    _write_with_manifest(model, path)
    with pytest.raises(ModelError, match=r"external\.onnx keeps tensors as external data"):
        read_verified(path)


def _custom_model(inside_if: bool = False):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [2])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [2])
    custom = helper.make_node("FancyOp", ["x"], ["y"], domain="com.example")
    if inside_if:
        branch = helper.make_graph([custom], "b", [], [y])
        cond = helper.make_tensor_value_info("c", TensorProto.BOOL, [])
        node = helper.make_node("If", ["c"], ["y"], then_branch=branch, else_branch=branch)
        graph = helper.make_graph([node], "g", [cond, x], [y])
    else:
        graph = helper.make_graph([custom], "g", [x], [y])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17),
                                                   helper.make_opsetid("com.example", 1)])


@pytest.mark.parametrize("inside_if", [False, True], ids=["top-level", "in-subgraph"])
def test_model_with_custom_domain_op_is_refused(tmp_path, inside_if):
    path = tmp_path / "custom.onnx"
    _write_with_manifest(_custom_model(inside_if), path)
    with pytest.raises(ModelError, match=r"custom\.onnx uses custom operators.*'com\.example'"):
        read_verified(path)


def test_custom_op_in_subgraph_is_found_by_the_scan():
    model = _custom_model(inside_if=True)
    del model.opset_import[1:]  # hide the domain from the opset list: the node still tells
    scan = scan_model(model.SerializeToString())
    assert "com.example" in scan["op_domains"] and "FancyOp" in scan["op_types"]
    with pytest.raises(ModelError, match="com.example"):
        check_model_bytes(model.SerializeToString(), "m.onnx")


def test_garbage_bytes_are_not_a_model(tmp_path):
    with pytest.raises(ModelError, match="not a valid ONNX model"):
        check_model_bytes(b"\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff", "junk.onnx")
    with pytest.raises(ModelError, match="not a valid ONNX model"):
        check_model_bytes(b"", "empty.onnx")


def test_save_refuses_to_write_a_model_the_device_would_refuse(tmp_path):
    with pytest.raises(ModelError, match="custom operators"):
        save_model(_custom_model(), tmp_path / "c.onnx")
    assert not (tmp_path / "c.onnx").exists()


def test_vlad_and_none_models_describe_themselves(tmp_path):
    vlad = build_model("dsift", "vlad", toy_vocab(4, method="dsift"), descriptor=toy_descriptor(window=1))
    meta = {p.key: p.value for p in vlad.metadata_props}
    assert (meta["edge.scoring"], meta["edge.dim"]) == ("hellinger", str(4 * 16))
    none = build_model("lw_color", "none", descriptor=toy_descriptor(window=3, single=True))
    meta = {p.key: p.value for p in none.metadata_props}
    assert (meta["edge.scoring"], meta["edge.dim"], meta["edge.window"]) == ("euclidean", "16", "3")
    assert json.loads(meta["edge.vocabulary"]) is None


def test_build_errors_name_the_problem():
    desc = toy_descriptor()
    with pytest.raises(ConfigError, match="needs a vocabulary"):
        build_model("sf_gabor", "ha", None, descriptor=desc)
    with pytest.raises(ConfigError, match="unknown encoding 'bow'"):
        build_model("sf_gabor", "bow", toy_vocab(), descriptor=desc)
    with pytest.raises(ConfigError, match="unknown descriptor method 'surf'"):
        build_model("surf", "ha", toy_vocab(), descriptor=desc)
    with pytest.raises(ModelError, match="trained on dsift descriptors, not sf_gabor"):
        build_model("sf_gabor", "ha", toy_vocab(method="dsift"), descriptor=desc)
    with pytest.raises(ModelError, match="20-d but sf_gabor descriptors are 16-d"):
        build_model("sf_gabor", "ha", toy_vocab(dim=20), descriptor=desc)
    with pytest.raises(ModelError, match="parameters"):
        build_model("sf_gabor", "ha", toy_vocab(), params={"sigma": 3}, descriptor=desc)
    with pytest.raises(ConfigError, match="one descriptor per frame"):
        build_model("sf_gabor", "none", descriptor=desc)
    with pytest.raises(ConfigError, match="takes no vocabulary"):
        build_model("lw_color", "none", toy_vocab(), descriptor=desc)
