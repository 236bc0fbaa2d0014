"""Image-sequence importer: real Nordland traversals (identity correspondence) and CSVs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.errors import ConfigError, InputDataError
from edge.frames import to_thumbnail
from edge.importers import import_sequence
from edge.passes import open_pass


@pytest.fixture(autouse=True)
def _quiet(monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")


def test_nordland_summer_and_winter_correspond_by_identity(shared_data, tmp_path):
    paths = [import_sequence(shared_data / "nordland" / season, tmp_path / "out", fps=2.5)
             for season in ("summer", "winter")]
    assert [p.name for p in paths] == ["summer.pass", "winter.pass"]
    readers = [open_pass(p) for p in paths]
    try:
        for r in readers:
            assert len(r) == 1200 and r.complete
            assert r.meta["route"] == "nordland" and r.meta["position_unit"] == "frame"
            assert (r.meta["width"], r.meta["height"]) == (64, 32)
            assert r.positions().tolist() == list(range(1200))
            assert r.times()[1] == pytest.approx(0.4)
        summer, winter = readers
        assert summer.meta["pass_id"] == "summer" and winter.meta["pass_id"] == "winter"
        # thumbnails are made from the PNG's pixels (no JPEG loss in between)
        png = cv2.imread(str(shared_data / "nordland" / "winter" / "images-00510.png"))
        assert np.array_equal(winter.thumbnails([50])[0], to_thumbnail(png[..., ::-1].copy()))
    finally:
        for r in readers:
            r.close()


def _folder(tmp_path, names, size=(20, 30)):
    folder = tmp_path / "route" / "trav"
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for name in names:
        cv2.imwrite(str(folder / name), rng.integers(0, 256, (*size, 3), dtype=np.uint8))
    return folder


def test_natural_order_and_csv_correspondences(tmp_path):
    folder = _folder(tmp_path, ["f10.png", "f2.png", "f1.jpg"])
    csv = tmp_path / "corr.csv"
    csv.write_text("Filename,position\nf10.png,7.5\nf1.jpg,1\nf2.png,2.25\n")
    path = import_sequence(folder, tmp_path / "out", correspondences=csv, unit="m",
                           pass_id="t1", route="r")
    with open_pass(path) as p:
        assert p.positions().tolist() == [1.0, 2.25, 7.5]  # f1, f2, f10
        assert p.meta["position_unit"] == "m" and p.meta["route"] == "r"
        assert p.jpeg(0) == (folder / "f1.jpg").read_bytes()  # JPEG files kept unchanged


@pytest.mark.parametrize(
    "text, message",
    [
        ("Filename,position\na.png,1\nb.png,x\n", r"corr.csv:3: position 'x' is not a finite"),
        ("Filename,position\na.png,1\n", r"corr.csv: no row for 1 image\(s\).*first: b.png"),
        ("Filename,position\na.png,1\nc.png,2\n", r"corr.csv:3: c.png is not an image of"),
        ("Filename,position\na.png,1\na.png,2\n", r"corr.csv:3: a.png is listed again"),
        ("Name,position\na.png,1\n", r"corr.csv:1: header"),
        ("", r"corr.csv: the file is empty"),
    ],
)
def test_bad_correspondence_csv(tmp_path, text, message):
    folder = _folder(tmp_path, ["a.png", "b.png"])
    (tmp_path / "corr.csv").write_text(text)
    with pytest.raises(InputDataError, match=message):
        import_sequence(folder, tmp_path / "out", correspondences=tmp_path / "corr.csv")
    assert not (tmp_path / "out" / "trav.pass").exists()


def test_bad_folders_and_options(tmp_path):
    with pytest.raises(InputDataError, match="image folder not found"):
        import_sequence(tmp_path / "none", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputDataError, match="no image files"):
        import_sequence(tmp_path / "empty", tmp_path / "out")
    folder = _folder(tmp_path, ["a.png"])
    with pytest.raises(ConfigError, match="identity correspondence counts frames"):
        import_sequence(folder, tmp_path / "out", unit="m")
    with pytest.raises(ConfigError, match="fps=0"):
        import_sequence(folder, tmp_path / "out", fps=0)
    (folder / "z.png").write_bytes(b"not an image")
    with pytest.raises(InputDataError, match="z.png: not a readable image file"):
        import_sequence(folder, tmp_path / "out")


def test_mixed_sizes_name_the_file(tmp_path):
    folder = _folder(tmp_path, ["a.png"])
    cv2.imwrite(str(folder / "b.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputDataError, match=r"b.png: frame 1 is 10x10 but earlier frames are 30x20"):
        import_sequence(folder, tmp_path / "out")
    assert not (tmp_path / "out" / "trav.pass").exists()
