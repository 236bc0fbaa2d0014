"""Bad input files end as one ``edge: error:`` line naming the file: images, vocabularies,
descriptor parameters, ground truth; ground truth that goes backwards is warned of (or refused
with ``--strict``); an incomplete pass left out of an evaluation is named."""

from __future__ import annotations

import io
import json
import random

import cv2
import numpy as np
import pytest

from edge.cli import main
from edge.errors import ConfigError, InputDataError, ModelError
from edge.passes import open_pass
from edge.vocab import Vocabulary


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")


def refused(capsys, argv, *named) -> str:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 1, (code, out, err)
    assert "edge: error:" in err and "Traceback" not in err and "internal error" not in err, err
    for text in named:
        assert str(text) in err, (text, err)
    return err


def _image(path, seed=0):
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), rng.integers(0, 256, (117, 208, 3), dtype=np.uint8))
    return path


GARBAGE = {
    "empty": b"",
    "text": b"this is not an image\n" * 20,
    "random": bytes(random.Random(3).randrange(256) for _ in range(3000)),
    "jpeg-header-only": b"\xff\xd8\xff\xe0" + b"\x00" * 40,
    "png-header-only": b"\x89PNG\r\n\x1a\n" + b"\x00" * 30,
}


# -- images -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", sorted(GARBAGE))
@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_import_sequence_bad_image(tmp_path, capsys, kind, suffix):
    folder = tmp_path / "nordland" / "summer"
    _image(folder / f"00001{suffix}")
    bad = folder / f"00002{suffix}"
    bad.write_bytes(GARBAGE[kind])
    _image(folder / f"00003{suffix}", 1)
    refused(capsys, ["import", "sequence", folder, "--out", tmp_path / "out"], bad)
    assert not (tmp_path / "out" / "summer.pass").exists()  # nothing half-written is left


@pytest.mark.parametrize("kind", ["empty", "random", "jpeg-header-only"])
def test_import_rsm_bad_image(tmp_path, capsys, kind):
    root = tmp_path / "rsm"
    frames = root / "C4" / "videos" / "2" / "frames_resized_w208p"
    _image(frames / "00001.jpg")
    (frames / "00002.jpg").write_bytes(GARBAGE[kind])
    (root / "ground_truth_C4_P2.csv").write_text("Filename,position\n00001.jpg,0\n00002.jpg,50\n")
    refused(capsys, ["import", "rsm", root, "--out", tmp_path / "out"], frames / "00002.jpg")
    assert not (tmp_path / "out" / "C4" / "C4_P02.pass").exists()


@pytest.mark.parametrize("kind", sorted(GARBAGE))
def test_describe_bad_image(tmp_path, capsys, kind):
    bad = tmp_path / "bad.png"
    bad.write_bytes(GARBAGE[kind])
    refused(capsys, ["describe", "--method", "dsift", _image(tmp_path / "ok.png"), bad], bad)


def test_describe_directory_as_image(tmp_path, capsys):
    refused(capsys, ["describe", "--method", "dsift", tmp_path], tmp_path, "directory")


# -- descriptor parameters --------------------------------------------------------------------

@pytest.mark.parametrize("method, param, expected", [
    ("sf_gabor", "step=3", 2275), ("sf_gabor", "stride=3", 2275), ("sf_gabor", "step=6", 594),
    ("dsift", "step=3", 2412), ("dsift", "stride=6", 612),
])
def test_describe_step_works_for_grid_methods(tmp_path, capsys, method, param, expected):
    img = _image(tmp_path / "a.png")
    assert main(["describe", "--method", method, "--param", param, str(img)]) == 0
    assert f"{expected} descriptors" in capsys.readouterr().out


@pytest.mark.parametrize("method, param, named", [
    ("sf_gabor", "sigma=2", ("'sigma'", "border=6", "stride=3", "lobe_form=")),
    ("dsift", "border=3", ("'border'", "step=3", "bin_size=3", "smooth=1.2")),
    ("lw_color", "step=3", ("'step'", "absolute=False")),
    ("sf_gabor", "stride=abc", ("stride='abc'", "integer")),
    ("sf_gabor", "stride=2.5", ("stride=2.5", "integer")),
    ("sf_gabor", "stride=0", ("stride=0", "1 or more")),
    ("sf_gabor", "border=-1", ("border=-1",)),
    ("sf_gabor", "border=500", ("border 500",)),
    ("sf_gabor", "lobe_form=round", ("lobe_form='round'", "reference, paper")),
    ("dsift", "smooth=NaN", ("smooth=nan", "finite")),
    ("dsift", "clip=true", ("clip=True",)),
    ("dsift", "matlab_cap=1", ("matlab_cap=1", "true or false")),
    ("dsift", "bin_size=100", ("bin_size",)),
    ("st_gabor", "undefined_azimuth=up", ("undefined_azimuth='up'", "zero, bin0")),
    ("hog3d", "step=-2", ("step=-2",)),
])
def test_describe_bad_params_are_named(tmp_path, capsys, method, param, named):
    img = _image(tmp_path / "a.png")
    refused(capsys, ["describe", "--method", method, "--param", param, img], *named)


def test_describe_param_given_twice(tmp_path, capsys):
    img = _image(tmp_path / "a.png")
    refused(capsys, ["describe", "--method", "sf_gabor", "--param", "step=3", "--param", "stride=3",
                     img], "twice")
    refused(capsys, ["describe", "--method", "dsift", "--param", "step=3", "--param", "step=4",
                     img], "twice")


def test_dsift_smooth_null_is_allowed():
    from edge.descriptors import check_params

    assert check_params("dsift", {"smooth": None, "stride": 4}) == {"smooth": None, "step": 4}
    with pytest.raises(ConfigError, match="stride=null"):
        check_params("sf_gabor", {"stride": None})


def test_graph_build_checks_params_too(tmp_path, capsys):
    refused(capsys, ["graph", "build", "--method", "sf_gabor", "--encoding", "ha", "--vocab",
                     tmp_path / "missing.npz", "--param", "sigma=3", "--out", tmp_path / "m.onnx"],
            "'sigma'", "stride=3")


# -- vocabularies -----------------------------------------------------------------------------

def _vocab_file(tmp_path, words, prov=None, name="v.npz"):
    path = tmp_path / name
    prov = {"format": "edge-vocabulary/1", "method": "sf_gabor"} if prov is None else prov
    np.savez(path, words=words, provenance=np.array(json.dumps(prov)))
    return path


def _good_words(k=6, d=136, seed=0):
    return np.random.default_rng(seed).random((k, d)).astype(np.float32)


def _bad_vocabularies(tmp_path):
    out = {}
    (tmp_path / "empty.npz").write_bytes(b"")
    out["empty"] = tmp_path / "empty.npz"
    (tmp_path / "text.npz").write_text("words\n")
    out["text"] = tmp_path / "text.npz"
    (tmp_path / "random.npz").write_bytes(GARBAGE["random"])
    out["random"] = tmp_path / "random.npz"
    (tmp_path / "zip.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 100)
    out["zip"] = tmp_path / "zip.npz"
    np.save(tmp_path / "array.npy", _good_words())
    (tmp_path / "array.npy").rename(tmp_path / "array.npz")
    out["array"] = tmp_path / "array.npz"
    np.savez(tmp_path / "other.npz", centres=_good_words())
    out["other"] = tmp_path / "other.npz"
    out["list-provenance"] = _vocab_file(tmp_path, _good_words(), [1, 2], "list.npz")
    out["no-method"] = _vocab_file(tmp_path, _good_words(), {"format": "edge-vocabulary/1"}, "nm.npz")
    out["bad-trained-on"] = _vocab_file(tmp_path, _good_words(), {
        "format": "edge-vocabulary/1", "method": "sf_gabor", "trained_on": 7}, "tr.npz")
    out["text-words"] = _vocab_file(tmp_path, np.array([["a", "b"]]), None, "tw.npz")
    out["zero-words"] = _vocab_file(tmp_path, np.zeros((4, 136), np.float32), None, "zero.npz")
    dup = _good_words()
    dup[4] = dup[1]
    out["duplicated-words"] = _vocab_file(tmp_path, dup, None, "dup.npz")
    good = Vocabulary(_good_words(20), "sf_gabor", ["C1_P01"], "C1").save(tmp_path / "good.npz")
    data = good.read_bytes()
    (tmp_path / "truncated.npz").write_bytes(data[: len(data) // 2])
    out["truncated"] = tmp_path / "truncated.npz"
    return out


BAD_VOCABULARIES = ["empty", "text", "random", "zip", "array", "other", "list-provenance",
                    "no-method", "bad-trained-on", "text-words", "zero-words", "duplicated-words",
                    "truncated"]


@pytest.mark.parametrize("kind", BAD_VOCABULARIES)
def test_bad_vocabulary_files(tmp_path, capsys, kind):
    path = _bad_vocabularies(tmp_path)[kind]
    with pytest.raises(ModelError, match=str(path)):
        Vocabulary.load(path)
    refused(capsys, ["vocab", "info", path], path)
    refused(capsys, ["graph", "build", "--method", "sf_gabor", "--encoding", "ha", "--vocab", path,
                     "--out", tmp_path / "m.onnx"], path)
    assert not (tmp_path / "m.onnx").exists()


def test_damaged_vocabularies_never_escape_as_other_errors(tmp_path):
    good = Vocabulary(_good_words(20), "sf_gabor", ["C1_P01"], "C1").save(tmp_path / "good.npz")
    np.savez_compressed(tmp_path / "z.npz", words=_good_words(20),
                        provenance=np.array('{"format": "edge-vocabulary/1", "method": "sf_gabor"}'))
    rng = random.Random(7)
    for base in (good.read_bytes(), (tmp_path / "z.npz").read_bytes()):
        for trial in range(150):
            data = bytearray(base)
            if trial % 2:
                data = data[: rng.randrange(len(data))]
            else:
                for _ in range(6):
                    data[rng.randrange(len(data))] = rng.randrange(256)
            path = tmp_path / "damaged.npz"
            path.write_bytes(bytes(data))
            try:
                Vocabulary.load(path)
            except ModelError:
                pass


def test_zero_and_duplicated_words_are_named():
    words = _good_words(10)
    words[[2, 7]] = 0
    with pytest.raises(ModelError, match=r"2 all-zero word\(s\) of 10 \(words 2, 7"):
        Vocabulary(words, "sf_gabor", None)
    words = _good_words(10)
    words[5] = words[0]
    words[9] = words[3]
    with pytest.raises(ModelError, match=r"2 duplicated word\(s\) of 10 \(words 5, 9"):
        Vocabulary(words, "sf_gabor", None)
    Vocabulary(_good_words(10), "sf_gabor", None)  # distinct non-zero words are fine


@pytest.mark.filterwarnings("ignore:Number of distinct clusters")
def test_training_that_gives_duplicated_words_is_refused(monkeypatch):
    from edge.vocab import train as train_mod

    class Reader:
        meta = {"pass_id": "C1_P01", "route": "C1", "complete": True}

        def __len__(self):
            return 4

        def thumbnails(self, idx):
            return np.full((len(idx), 117, 208, 3), 128, np.uint8)

    flat = np.tile(np.eye(1, 136, 0, dtype=np.float32), (50, 1))  # one distinct descriptor
    monkeypatch.setattr(train_mod, "describer", lambda *a, **k: ((lambda frames: flat), 1))
    with pytest.raises(ModelError, match=r"duplicated word.*fewer words \(--k\)"):
        train_mod.train_vocabulary([Reader()], "sf_gabor", 3, frames_per_pass=4,
                                   descriptors_per_frame=10, show_progress=False)


def _mat(path, **variables):
    import scipy.io

    scipy.io.savemat(path, variables)
    return path


@pytest.mark.parametrize("kind", ["empty", "random", "truncated", "text", "zero", "duplicated",
                                  "complex", "cell"])
def test_bad_mat_files(tmp_path, capsys, kind):
    path = tmp_path / f"{kind}.mat"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "random":
        path.write_bytes(GARBAGE["random"])
    elif kind == "text":
        path.write_text("VWords = [1 2 3]\n")
    elif kind == "truncated":
        buf = io.BytesIO()
        import scipy.io

        scipy.io.savemat(buf, {"VWords": np.random.default_rng(0).random((136, 20))})
        path.write_bytes(buf.getvalue()[:300])
    elif kind == "zero":
        _mat(path, VWords=np.zeros((136, 5)))
    elif kind == "duplicated":
        w = np.random.default_rng(0).random((136, 5))
        w[:, 3] = w[:, 0]
        _mat(path, VWords=w)
    elif kind == "complex":
        _mat(path, VWords=np.random.default_rng(0).random((136, 5)) + 1j)
    elif kind == "cell":
        _mat(path, VWords=np.array([["a"], ["b"]], dtype=object))
    refused(capsys, ["vocab", "import", path, "--method", "sf_gabor", "--out", tmp_path / "v.npz"],
            path)
    assert not (tmp_path / "v.npz").exists()


def test_damaged_mat_files_never_escape_as_other_errors(tmp_path):
    import scipy.io

    from edge.vocab import import_mat

    buf = io.BytesIO()
    scipy.io.savemat(buf, {"VWords": np.random.default_rng(0).random((136, 20))},
                     do_compression=True)
    base = buf.getvalue()
    rng = random.Random(11)
    for trial in range(120):
        data = bytearray(base)
        if trial % 2:
            data = data[: rng.randrange(1, len(data))]
        else:
            for _ in range(5):
                data[rng.randrange(len(data))] = rng.randrange(256)
        path = tmp_path / "damaged.mat"
        path.write_bytes(bytes(data))
        try:
            import_mat(path, "sf_gabor")
        except (InputDataError, ModelError):
            pass


# -- ground truth that goes backwards ---------------------------------------------------------

def _sequence(tmp_path, n=4):
    folder = tmp_path / "nordland" / "summer"
    for k in range(n):
        _image(folder / f"{k + 1:05d}.png", k)
    return folder


def test_sequence_positions_backwards_warn(tmp_path, capsys):
    folder = _sequence(tmp_path)
    csv = tmp_path / "gt.csv"
    csv.write_text("Filename,position\n00001.png,0\n00002.png,2\n00003.png,1.5\n00004.png,3\n")
    assert main(["import", "sequence", str(folder), "--correspondences", str(csv), "--unit", "m",
                 "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "edge: warning:" in err and f"{csv}:4" in err and "backwards at 1 place" in err, err
    assert "--strict" in err
    with open_pass(tmp_path / "out" / "summer.pass") as p:
        assert p.positions().tolist() == [0.0, 2.0, 1.5, 3.0]


def test_sequence_positions_backwards_strict(tmp_path, capsys):
    folder = _sequence(tmp_path)
    csv = tmp_path / "gt.csv"
    csv.write_text("Filename,position\n00001.png,0\n00002.png,2\n00003.png,1.5\n00004.png,1\n")
    refused(capsys, ["import", "sequence", folder, "--correspondences", csv, "--unit", "m",
                     "--strict", "--out", tmp_path / "out"], f"{csv}:4", "backwards at 2 places")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_rsm_positions_backwards(tmp_path, capsys):
    root = tmp_path / "rsm"
    frames = root / "C4" / "videos" / "2" / "frames_resized_w208p"
    for k in range(3):
        _image(frames / f"{k + 1:05d}.jpg", k)
    csv = root / "ground_truth_C4_P2.csv"
    csv.write_text("Filename,position\n00001.jpg,100\n00002.jpg,50\n00003.jpg,150\n")
    refused(capsys, ["import", "rsm", root, "--strict", "--out", tmp_path / "strict"],
            f"{csv}:3", "50 cm after 100 cm")
    assert main(["import", "rsm", str(root), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "edge: warning:" in err and f"{csv}:3" in err


def _video(tmp_path, n=4):
    video = tmp_path / "walk.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5.0, (32, 32))
    for k in range(n):
        w.write(np.full((32, 32, 3), 40 * k, np.uint8))
    w.release()
    return video


def test_video_positions_backwards(tmp_path, capsys):
    video = _video(tmp_path)
    csv = tmp_path / "v.csv"
    csv.write_text("position\n0\n1\n0.5\n2\n")
    refused(capsys, ["import", "video", video, "--csv", csv, "--strict", "--out", tmp_path / "s"],
            f"{csv}:4")
    assert main(["import", "video", str(video), "--csv", str(csv), "--out", str(tmp_path / "o")]) == 0
    assert f"{csv}:4" in capsys.readouterr().err


def test_video_wheel_ticks_backwards(tmp_path, capsys):
    video = _video(tmp_path)
    csv = tmp_path / "v.csv"
    csv.write_text("t\n0\n0.2\n0.4\n0.6\n")
    wheel = tmp_path / "wheel.csv"
    wheel.write_text("t,ticks\n0,0\n0.1,5\n0.3,3\n0.5,9\n")
    refused(capsys, ["import", "video", video, "--csv", csv, "--wheel", wheel, "--metres-per-tick",
                     "0.01", "--strict", "--out", tmp_path / "s"], f"{wheel}:4", "ticks")
    assert main(["import", "video", str(video), "--csv", str(csv), "--wheel", str(wheel),
                 "--metres-per-tick", "0.01", "--out", str(tmp_path / "o")]) == 0
    assert f"{wheel}:4" in capsys.readouterr().err


def test_monotonic_ground_truth_gives_no_warning(tmp_path, capsys):
    folder = _sequence(tmp_path)
    csv = tmp_path / "gt.csv"
    csv.write_text("Filename,position\n00001.png,0\n00002.png,1\n00003.png,1\n00004.png,3\n")
    assert main(["import", "sequence", str(folder), "--correspondences", str(csv), "--unit", "m",
                 "--strict", "--out", str(tmp_path / "out")]) == 0
    assert "warning" not in capsys.readouterr().err


def test_sequence_names_from_folders_must_be_safe(tmp_path, capsys):
    folder = tmp_path / "my data" / "summer run"
    for k in range(2):
        _image(folder / f"{k}.png", k)
    refused(capsys, ["import", "sequence", folder, "--out", tmp_path / "out"], "summer run",
            "--pass-id")
    refused(capsys, ["import", "sequence", folder, "--pass-id", "summer", "--out", tmp_path / "out"],
            "my data", "--route")
    assert main(["import", "sequence", str(folder), "--pass-id", "summer", "--route", "mine",
                 "--out", str(tmp_path / "out")]) == 0


# -- an evaluation leaves out incomplete passes, by name --------------------------------------

def test_evaluate_names_each_incomplete_pass(tmp_path, capsys):
    from toy_passes import strip, write_pass

    from edge.evaluate.dataset import list_passes
    from edge.passes import PassWriter

    world = tmp_path / "world"
    texture = strip(6.0, 1)
    write_pass(world, texture, 1, length_m=6.0)
    write_pass(world, texture, 2, length_m=6.0)
    cut = world / "C1_P03.pass"
    w = PassWriter(cut, {"route": "C1", "site": "toy", "fps": 4.0}, durable=False)
    w.add_frame(texture[:, :208].copy(), 1.0, 1.7e9)
    w.commit()  # never closed: the recording was cut off
    warnings = []
    passes = list_passes(world, warn=warnings.append)
    assert [p.pass_id for p in passes] == ["C1_P01", "C1_P02"]
    assert len(warnings) == 1
    assert str(cut) in warnings[0] and f"edge pass recover {cut}" in warnings[0]
    list_passes(world)
    err = capsys.readouterr().err
    assert f"edge: warning: pass {cut} is incomplete" in err and "edge pass recover" in err
