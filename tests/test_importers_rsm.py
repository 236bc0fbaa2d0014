"""RSM importer: the real ground-truth file with frames made here; malformed input."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from edge.errors import InputDataError, PassError
from edge.importers import import_rsm
from edge.passes import open_pass
from edge.passes.codec import encode_jpeg
from edge.passes.export import export_rsm


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")


def _make_frames(folder, names, seed=0):
    folder.mkdir(parents=True)
    import cv2

    rng = np.random.default_rng(seed)  # camera-like: smooth structure, not pixel noise
    small = rng.integers(0, 256, (15, 26, 3), dtype=np.uint8)
    base = cv2.resize(small, (208, 117), interpolation=cv2.INTER_LINEAR)
    for k, name in enumerate(names):
        img = np.roll(base, 3 * k, axis=1)
        (folder / name).write_bytes(encode_jpeg(img, 90))


@pytest.fixture
def rsm_root(tmp_path, shared_data):
    """A one-pass RSM tree: the real C2 P5 ground truth and 687 frames made here."""
    root = tmp_path / "rsm"
    csv = shared_data / "rsm" / "ground_truth_C2_P5.csv"
    names = [line.split(",")[0] for line in csv.read_text().splitlines()[1:]]
    _make_frames(root / "C2" / "videos" / "5" / "frames_resized_w208p", names)
    shutil.copy(csv, root / csv.name)
    return root


def test_real_ground_truth_imports_in_metres(rsm_root, tmp_path, shared_data):
    [path] = import_rsm(rsm_root, tmp_path / "out")
    assert path == tmp_path / "out" / "C2" / "C2_P05.pass"
    lines = (shared_data / "rsm" / "ground_truth_C2_P5.csv").read_text().splitlines()[1:]
    cm = np.array([float(line.split(",")[1]) for line in lines])
    with open_pass(path) as p:
        assert len(p) == 687 and p.complete
        assert p.meta["route"] == "C2" and p.meta["pass_id"] == "C2_P05" and p.meta["site"] == "rsm"
        assert np.allclose(p.positions(), cm / 100.0)
        assert p.positions()[-1] == pytest.approx(30.62)
        assert np.allclose(p.times(), np.arange(687) / 30.0)
        assert "synthesized" in p.meta["timestamps"]
        frame = rsm_root / "C2" / "videos" / "5" / "frames_resized_w208p" / "00100.jpg"
        assert p.jpeg(99) == frame.read_bytes()
        # export gives the original layout back, byte for byte
        csv = export_rsm(p, tmp_path / "again")
    assert csv.read_text().splitlines()[1:] == lines
    exported = tmp_path / "again" / "C2" / "videos" / "5" / "frames_resized_w208p" / "00100.jpg"
    assert exported.read_bytes() == frame.read_bytes()


def _small_tree(tmp_path, rows, csv_in_corridor=False, frames=None):
    root = tmp_path / "rsm"
    names = frames if frames is not None else [r.split(",")[0] for r in rows[1:]]
    _make_frames(root / "C1" / "videos" / "3" / "frames_resized_w208p", names)
    where = root / "C1" if csv_in_corridor else root
    (where / "ground_truth_C1_P3.csv").write_text("\n".join(rows) + "\n")
    return root


def test_csv_in_the_corridor_folder_and_filters(tmp_path):
    root = _small_tree(tmp_path, ["Filename,position", "00001.jpg,0", "00002.jpg,12.5"],
                       csv_in_corridor=True)
    [path] = import_rsm(root, tmp_path / "out", corridor=1, pass_no=3, fps=25)
    with open_pass(path) as p:
        assert p.positions().tolist() == [0.0, 0.125]
        assert p.times().tolist() == [0.0, 0.04] and p.meta["fps"] == 25
    with pytest.raises(InputDataError, match="matching the corridor/pass"):
        import_rsm(root, tmp_path / "out2", corridor=4)
    with pytest.raises(PassError, match="already exists"):
        import_rsm(root, tmp_path / "out")


@pytest.mark.parametrize(
    "rows, frames, message",
    [
        (["Filename,position", "00001.jpg,0", "00002.jpg,abc"], None,
         r"ground_truth_C1_P3.csv:3: position 'abc' is not a finite number"),
        (["Filename,position", "00001.jpg,0", "00002.jpg"], None,
         r"ground_truth_C1_P3.csv:3: 1 fields, the header has 2"),
        (["Filename,pos", "00001.jpg,0"], None, r"ground_truth_C1_P3.csv:1: header 'Filename,pos'"),
        (["Filename,position", "00001.jpg,0", "00009.jpg,1"], ["00001.jpg"],
         r"ground_truth_C1_P3.csv:3: frame 00009.jpg is not in"),
        (["Filename,position", "00001.jpg,0"], ["00001.jpg", "00002.jpg"],
         r"1 frame\(s\) have no row in .*first: 00002.jpg"),
        (["Filename,position", "00001.jpg,0", "00001.jpg,5"], ["00001.jpg"],
         r"ground_truth_C1_P3.csv:3: 00001.jpg is listed again \(first on line 2\)"),
        (["Filename,position"], [], r"no rows"),
    ],
)
def test_malformed_input_names_file_and_line(tmp_path, rows, frames, message):
    root = _small_tree(tmp_path, rows, frames=frames)
    with pytest.raises(InputDataError, match=message):
        import_rsm(root, tmp_path / "out", corridor=1, pass_no=3)
    assert not (tmp_path / "out" / "C1" / "C1_P03.pass").exists()


def test_corrupt_frame_names_the_file_and_leaves_nothing(tmp_path):
    root = _small_tree(tmp_path, ["Filename,position", "00001.jpg,0", "00002.jpg,1"])
    bad = root / "C1" / "videos" / "3" / "frames_resized_w208p" / "00002.jpg"
    bad.write_bytes(bad.read_bytes()[:20])
    with pytest.raises(InputDataError, match=r"00002.jpg"):
        import_rsm(root, tmp_path / "out")
    assert not (tmp_path / "out" / "C1" / "C1_P03.pass").exists()


def test_missing_pieces(tmp_path):
    with pytest.raises(InputDataError, match="RSM dataset folder not found"):
        import_rsm(tmp_path / "nothing", tmp_path / "out")
    (tmp_path / "rsm").mkdir()
    with pytest.raises(InputDataError, match="ground truth of corridor 1 pass 2 not found"):
        import_rsm(tmp_path / "rsm", tmp_path / "out", corridor=1, pass_no=2)
    (tmp_path / "rsm" / "ground_truth_C1_P2.csv").write_text("Filename,position\n00001.jpg,0\n")
    with pytest.raises(InputDataError, match="frames_resized_w208p: frames folder of corridor 1"):
        import_rsm(tmp_path / "rsm", tmp_path / "out")
