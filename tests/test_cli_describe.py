"""``edge describe``, ``edge vocab`` and ``edge graph`` as a user meets them."""

from __future__ import annotations

import numpy as np
import pytest

from edge.cli import main


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    import cv2

    root = tmp_path_factory.mktemp("images")
    rng = np.random.default_rng(5)
    paths = []
    for i in range(3):
        small = rng.integers(0, 256, (10, 18, 3), dtype=np.uint8)
        img = cv2.resize(small, (416, 234), interpolation=cv2.INTER_LINEAR)
        paths.append(root / f"frame_{i}.png")
        cv2.imwrite(str(paths[-1]), img)
    return paths


def test_describe_prints_counts_and_saves_reference_descriptors(images, tmp_path, capsys):
    import cv2

    from edge.descriptors import get_method
    from edge.frames import to_thumbnail

    assert main(["describe", "--method", "dsift", *map(str, images[:2]), "--save", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"{images[0]}: 2412 descriptors x 128")
    saved = np.load(tmp_path / "frame_0.npy")
    thumb = to_thumbnail(cv2.cvtColor(cv2.imread(str(images[0])), cv2.COLOR_BGR2RGB))
    np.testing.assert_array_equal(saved, get_method("dsift").describe(thumb[None]))


def test_describe_treats_images_as_a_sequence_for_space_time_methods(images, tmp_path, capsys):
    assert main(["describe", "--method", "lw_color", *map(str, images), "--save", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split(": ")[1].split(" ->")[0] for line in lines] == ["1 descriptors x 144"] * 3
    first, middle = np.load(tmp_path / "frame_0.npy"), np.load(tmp_path / "frame_1.npy")
    assert first.shape == (1, 144) and not np.array_equal(first, middle)


def test_describe_help_explains_sequences(capsys):
    with pytest.raises(SystemExit):
        main(["describe", "--help"])
    out = capsys.readouterr().out
    assert "one video" in out and "sequence" in out and "--save" in out


@pytest.mark.parametrize("argv, message", [
    (["describe", "--method", "dsift", "missing.png"], "image missing.png not found"),
    (["describe", "--method", "surf", "x.png"], "unknown descriptor method 'surf'"),
    (["describe", "--method", "dsift", "x.png", "--param", "step"], "'step' is not KEY=VALUE"),
    (["vocab", "info", "nothere.npz"], "nothere.npz not found"),
    (["graph", "info", "nothere.onnx"], "nothere.onnx not found"),
    (["graph", "build", "--method", "dsift", "--encoding", "ha", "--out", "m.onnx"],
     "needs a vocabulary (--vocab FILE)"),
])
def test_user_mistakes_are_one_line_errors(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge: error: ") and message in err and err.count("\n") == 1


def test_undecodable_image_is_an_error(tmp_path, capsys):
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not an image")
    assert main(["describe", "--method", "dsift", str(bad)]) == 1
    assert "bad.jpg cannot be decoded" in capsys.readouterr().err


@pytest.fixture(scope="module")
def pass_dir(tmp_path_factory, images):
    import cv2

    from edge.passes import PassWriter

    root = tmp_path_factory.mktemp("site")
    for p in (1, 2):
        with PassWriter(root / f"C1_P0{p}.pass", {"route": "C1", "metres_per_tick": 0.1},
                        durable=False) as w:
            for i, path in enumerate(images):
                w.add_frame(cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB), 0.1 * i, 1.7e9 + i)
                w.add_wheel(0.1 * i + 0.05, i)
    return root


def test_vocab_train_info_then_graph_build_info(pass_dir, tmp_path, capsys):
    pytest.importorskip("onnx")
    vocab = tmp_path / "C1_dsift.npz"
    assert main(["vocab", "train", "--method", "dsift", "--k", "8", str(pass_dir), "--exclude", "C1_P02",
                 "--frames-per-pass", "3", "--descriptors-per-frame", "20", "--out", str(vocab)]) == 0
    assert "trained on C1_P01 (" in capsys.readouterr().out
    assert main(["vocab", "info", str(vocab)]) == 0
    out = capsys.readouterr().out
    assert "8 x 128" in out and "trained on C1_P01" in out and "route      C1" in out
    model = tmp_path / "dsift_ha.onnx"
    assert main(["graph", "build", "--method", "dsift", "--encoding", "ha", "--vocab", str(vocab),
                 "--out", str(model)]) == 0
    assert "dsift + ha -> (8,) chi2" in capsys.readouterr().out
    assert (tmp_path / "dsift_ha.onnx.json").is_file()
    assert main(["graph", "info", str(model)]) == 0
    out = capsys.readouterr().out
    assert "trained on C1_P01" in out and "scoring chi2" in out
    data = bytearray(model.read_bytes())
    data[100] ^= 0xFF
    model.write_bytes(bytes(data))
    assert main(["graph", "info", str(model)]) == 1
    assert "does not match its manifest" in capsys.readouterr().err


def test_vocab_size_from_encoding(pass_dir, tmp_path, capsys):
    # 256 words for VLAD: more than the 3 x 20 descriptors sampled here, so training says so
    assert main(["vocab", "train", "--method", "dsift", "--encoding", "vlad", str(pass_dir),
                 "--frames-per-pass", "1", "--descriptors-per-frame", "20",
                 "--out", str(tmp_path / "v.npz")]) == 1
    assert "for 256 words" in capsys.readouterr().err


def test_vocab_exclude_of_unknown_pass_is_an_error(pass_dir, tmp_path, capsys):
    assert main(["vocab", "train", "--method", "dsift", "--k", "2", str(pass_dir), "--exclude", "C9_P01",
                 "--out", str(tmp_path / "v.npz")]) == 1
    assert "--exclude C9_P01: no such pass" in capsys.readouterr().err


def test_vocab_import_from_mat(tmp_path, capsys):
    import scipy.io

    mat = tmp_path / "VWords_C1.mat"
    scipy.io.savemat(mat, {"VWords": np.random.default_rng(0).random((128, 6), dtype=np.float32)})
    out = tmp_path / "v.npz"
    assert main(["vocab", "import", str(mat), "--method", "sift", "--trained-on", "C1_P01, C1_P02",
                 "--route", "C1", "--out", str(out)]) == 0
    assert "6 words x 128 (dsift)" in capsys.readouterr().out
    assert main(["vocab", "info", str(out)]) == 0
    assert "trained on C1_P01, C1_P02" in capsys.readouterr().out


def test_graph_build_none_for_lw_color(tmp_path, capsys):
    pytest.importorskip("onnx")
    model = tmp_path / "lw_color.onnx"
    assert main(["graph", "build", "--method", "lw_color", "--encoding", "none", "--out", str(model)]) == 0
    assert "lw_color + none -> (144,) euclidean, window 3" in capsys.readouterr().out
    assert main(["graph", "info", str(model)]) == 0
    assert "replicate at pass ends" in capsys.readouterr().out
    assert main(["graph", "build", "--method", "sf_gabor", "--encoding", "none", "--out", str(model)]) == 1
    assert "one descriptor per frame" in capsys.readouterr().err
