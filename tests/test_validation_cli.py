"""Every command refuses impossible counts, durations and seeds, and names outputs it cannot write.

Each case runs ``edge`` through :func:`edge.cli.main` and expects exit status
1 with one ``edge: error:`` line that names the option and the value (no
traceback, no internal error).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from toy_passes import strip, write_pass

from edge.cli import main


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, *argv, named=()) -> str:
    code, out, err = run(capsys, *argv)
    assert code == 1, (code, out, err)
    assert "edge: error:" in err, err
    assert "Traceback" not in err and "internal error" not in err, err
    for text in named:
        assert text in err, (text, err)
    return err


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """Four toy passes, a small vocabulary, an HA model and an index of three passes."""
    from edge.graphs.build import build_model, save_model
    from edge.index import index_passes
    from edge.vocab import Vocabulary

    root = tmp_path_factory.mktemp("validation_cli")
    texture = strip(14.0, 5)
    folder = root / "passes"
    passes = [write_pass(folder, texture, k) for k in (1, 2, 3, 4)]
    rng = np.random.default_rng(0)
    words = np.abs(rng.standard_normal((16, 136))).astype(np.float32)
    words /= np.linalg.norm(words, axis=1, keepdims=True)
    vocab = Vocabulary(words, "sf_gabor", ["C1_P01", "C1_P02", "C1_P03"], "C1").save(root / "v.npz")
    model = root / "ha.onnx"
    save_model(build_model("sf_gabor", "ha", Vocabulary.load(vocab)), model)
    index = root / "site.sqlite"
    index_passes(index, passes[:3], model, show_progress=False)
    blocker = root / "a-file"
    blocker.write_text("not a directory\n")
    return {"root": root, "folder": folder, "passes": passes, "vocab": vocab, "model": model,
            "index": index, "query": passes[3], "blocker": blocker}


# -- counts, durations and seeds ------------------------------------------------------------

SYNTH = ["synth", "--corridors", "1", "--lengths", "5"]


@pytest.mark.parametrize("extra, named", [
    (["--passes", "0"], "passes=0"),
    (["--passes", "-2"], "passes=-2"),
    (["--corridors", "0"], "corridors=0"),
    (["--jobs", "0"], "jobs=0"),
    (["--jobs", "-1"], "jobs=-1"),
    (["--seed", "-1"], "seed=-1"),
    (["--stride", "0"], "stride=0"),
    (["--size", "0x0"], "size="),
    (["--size", "big"], "--size 'big'"),
    (["--lengths", "nan"], "nan"),
    (["--passes", "two"], "--passes 'two'"),
])
def test_synth_counts(tmp_path, capsys, extra, named):
    # edge.synth checks these itself, naming the argument without its dashes
    refused(capsys, *SYNTH, "--out", tmp_path / "w", *extra, named=[named])
    assert not (tmp_path / "w" / "passes").exists()


@pytest.mark.parametrize("extra, named", [
    (["--k", "0"], "--k 0"),
    (["--k", "-5"], "--k -5"),
    (["--k", "4", "--threads", "-1"], "--threads -1"),
    (["--k", "4", "--threads", "0"], "--threads 0"),
    (["--k", "4", "--seed", "-1"], "--seed -1"),
    (["--k", "4", "--seed", str(2**40)], f"--seed {2**40}"),
    (["--k", "4", "--frames-per-pass", "0"], "--frames-per-pass 0"),
    (["--k", "4", "--descriptors-per-frame", "-3"], "--descriptors-per-frame -3"),
    (["--k", "4", "--iterations", "0"], "--iterations 0"),
    (["--k", "4", "--param", "stride=0"], "stride=0"),
    (["--k", "4", "--param", "bogus=1"], "bogus"),
])
def test_vocab_train_counts(site, tmp_path, capsys, extra, named):
    refused(capsys, "vocab", "train", "--method", "sf_gabor", site["folder"], "--out",
            tmp_path / "v.npz", *extra, named=[named])
    assert not (tmp_path / "v.npz").exists()


@pytest.mark.parametrize("extra, named", [
    (["--cells", "0"], "cells must be a positive integer, got 0"),
    (["--spill", "-1"], "got -1"),
    (["--spill", "nan"], "got nan"),
    (["--seed", "-3"], "--seed -3"),
    (["--iterations", "0"], "--iterations 0"),
    (["--frames-per-pass", "0"], "--frames-per-pass 0"),
    (["--descriptors-per-frame", "0"], "--descriptors-per-frame 0"),
])
def test_vocab_cells_counts(site, tmp_path, capsys, extra, named):
    refused(capsys, "vocab", "cells", "--vocab", site["vocab"], "--out", tmp_path / "c.npz", *extra,
            named=[named])


@pytest.mark.parametrize("extra, named", [
    (["--jobs", "0"], "--jobs 0"),
    (["--jobs", "-4"], "--jobs -4"),
    (["--seed", "-1"], "--seed -1"),
    (["--k-ha", "1"], "--k-ha 1"),
    (["--k-vlad", "0"], "--k-vlad 0"),
    (["--frame-stride", "0"], "--frame-stride 0"),
    (["--tolerance", "-1"], "--tolerance -1"),
])
def test_evaluate_counts(site, tmp_path, capsys, extra, named):
    refused(capsys, "evaluate", "--world", site["folder"], "--out", tmp_path / "ev", *extra,
            named=[named])
    assert not (tmp_path / "ev" / "cache").exists()


@pytest.mark.parametrize("extra, named", [
    (["--max-frames", "-1"], "--max-frames -1"),
    (["--max-frames", "0"], "--max-frames 0"),
    (["--threads", "-1"], "--threads -1"),
    (["--threads", "0"], "--threads 0"),
    (["--fps", "0"], "--fps 0"),
    (["--fps", "-15"], "--fps -15"),
    (["--fps", "inf"], "--fps inf"),
    (["--announce-interval", "-1"], "--announce-interval -1"),
    (["--announce-interval", "nan"], "--announce-interval nan"),
])
def test_localize_counts(site, capsys, extra, named):
    refused(capsys, "localize", "--camera", site["query"], "--index", site["index"],
            "--model", site["model"], *[f"{extra[0]}={extra[1]}"], named=[named])


@pytest.mark.parametrize("extra, named", [
    (["--threads", "-1"], "--threads -1"),
    (["--threads", "0"], "--threads 0"),
])
def test_replay_counts(site, capsys, extra, named):
    refused(capsys, "replay", site["query"], "--index", site["index"], "--model", site["model"],
            f"{extra[0]}={extra[1]}", named=[named])


@pytest.mark.parametrize("argv, named", [
    (["import", "rsm", "ROOT", "--fps", "0"], "fps=0"),
    (["import", "rsm", "ROOT", "--fps", "nan"], "fps=nan"),
    (["import", "rsm", "ROOT", "--corridor", "0", "--pass", "1"], "--corridor 0"),
    (["import", "rsm", "ROOT", "--corridor", "2", "--pass", "-1"], "--pass -1"),
    (["import", "sequence", "ROOT", "--fps", "-30"], "fps=-30"),
    (["import", "sequence", "ROOT", "--pass-id", "../x"], "--pass-id '../x'"),
    (["import", "sequence", "ROOT", "--route", "a/b"], "--route 'a/b'"),
    (["import", "video", "ROOT/v.avi", "--csv", "ROOT/v.csv", "--pass-id", ".."], "--pass-id '..'"),
    (["import", "video", "ROOT/v.avi", "--csv", "ROOT/v.csv", "--metres-per-tick", "-1"],
     "--metres-per-tick -1"),
    (["import", "video", "ROOT/v.avi", "--csv", "ROOT/v.csv", "--quality", "0"], "--quality 0"),
])
def test_import_options(tmp_path, capsys, argv, named):
    argv = [a.replace("ROOT", str(tmp_path)) for a in argv]
    refused(capsys, *argv, "--out", tmp_path / "out", named=[named])
    assert not (tmp_path / "out").exists()


# -- outputs that cannot be written -----------------------------------------------------------

def _png(path: Path) -> Path:
    import cv2

    img = np.random.default_rng(1).integers(0, 255, (117, 208, 3), dtype=np.uint8)
    cv2.imwrite(str(path), img)
    return path


def test_describe_save_under_a_file(site, tmp_path, capsys):
    target = site["blocker"] / "descriptors"
    refused(capsys, "describe", "--method", "sf_gabor", _png(tmp_path / "a.png"), "--save", target,
            named=[str(target), "not a directory"])


def test_vocab_train_out_under_a_file(site, capsys):
    target = site["blocker"] / "v.npz"
    refused(capsys, "vocab", "train", "--method", "sf_gabor", "--k", "4", "--frames-per-pass", "2",
            "--descriptors-per-frame", "20", site["folder"], "--out", target,
            named=[str(target), "not a directory"])


def test_vocab_import_out_under_a_file(site, tmp_path, capsys):
    import scipy.io

    mat = tmp_path / "w.mat"
    scipy.io.savemat(mat, {"VWords": np.random.default_rng(2).random((136, 6))})
    target = site["blocker"] / "v.npz"
    refused(capsys, "vocab", "import", mat, "--method", "sf_gabor", "--out", target,
            named=[str(target), "not a directory"])


def test_graph_build_out_under_a_file(site, capsys):
    target = site["blocker"] / "m.onnx"
    refused(capsys, "graph", "build", "--method", "sf_gabor", "--encoding", "ha", "--vocab",
            site["vocab"], "--out", target, named=[str(target), "not a directory"])


def test_replay_plot_under_a_file(site, capsys):
    target = site["blocker"] / "replay.png"
    refused(capsys, "replay", site["query"], "--index", site["index"], "--model", site["model"],
            "--plot", target, named=[str(target), "not a directory"])


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_outputs_into_a_read_only_directory(site, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        refused(capsys, "graph", "build", "--method", "sf_gabor", "--encoding", "ha", "--vocab",
                site["vocab"], "--out", ro / "m.onnx", named=[str(ro), "ermission"])
        refused(capsys, "describe", "--method", "sf_gabor", _png(tmp_path / "a.png"),
                "--save", ro / "d", named=[str(ro / "d"), "ermission"])
    finally:
        ro.chmod(0o755)


def test_describe_save_keeps_no_partial_files(tmp_path, capsys):
    img = _png(tmp_path / "a.png")
    code, out, err = run(capsys, "describe", "--method", "sf_gabor", "--param", "step=3", img,
                         "--save", tmp_path / "d")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["a.npy"]
    assert np.load(tmp_path / "d" / "a.npy").shape == (2275, 136)
