"""Traversals with ground truth in frames (imported image sequences) in the index and in replay."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge.cli import main


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """Two traversals of one textured corridor as image folders, imported as passes, and a model."""
    import cv2

    from edge.graphs.build import build_model, save_model
    from edge.importers.sequence import import_sequence
    from edge.vocab import train_vocabulary

    root = tmp_path_factory.mktemp("pair")
    rng = np.random.default_rng(1)
    pano = cv2.resize(rng.integers(0, 256, (117, 80, 3)).astype(np.float32), (208 * 5, 117),
                      interpolation=cv2.INTER_CUBIC)
    passes = {}
    for name, gain in (("day", 1.0), ("dusk", 0.8)):
        folder = root / "corridor" / name
        folder.mkdir(parents=True)
        for i in range(24):
            col = int(i / 23 * (pano.shape[1] - 208))
            img = pano[:, col:col + 208] * gain + rng.normal(0, 4, (117, 208, 3))
            cv2.imwrite(str(folder / f"{i:04d}.png"), np.clip(img, 0, 255).astype(np.uint8))
        passes[name] = import_sequence(folder, root / "passes", route="corridor", pass_id=name)
    vocab = train_vocabulary([passes["day"]], "sf_gabor", k=16, frames_per_pass=8,
                             descriptors_per_frame=50, engine="graph", show_progress=False)
    model = root / "model.onnx"
    save_model(build_model("sf_gabor", "ha", vocab), model)
    return {"root": root, "passes": passes, "model": model}


def _index_day(capsys, pair, index, *scale) -> tuple[int, str, str]:
    """``edge index add`` of the day traversal into ``index`` with the scale options given."""
    return run(capsys, "index", "add", pair["passes"]["day"], "--index", index,
               "--model", pair["model"], *scale)


def _positions(index) -> list[float]:
    from edge.index.store import open_index

    with open_index(index) as ix:
        return [f[0] for f in ix.conn.execute("SELECT position_m FROM frames ORDER BY idx")]


def test_index_refuses_frames_without_a_scale_naming_the_options(pair, tmp_path, capsys):
    code, _, err = _index_day(capsys, pair, tmp_path / "i.sqlite")
    assert code == 1
    assert "ground truth in 'frame'" in err and "--metres-per-frame" in err and "--route-length" in err


def test_frames_indexed_with_a_scale_and_replayed_in_metres(pair, tmp_path, capsys):
    from edge.index.store import open_index

    index = tmp_path / "site.sqlite"
    code, out, err = _index_day(capsys, pair, index, "--metres-per-frame", "0.5")
    assert code == 0, err
    with open_index(index) as ix:
        row = ix.passes("corridor")[0]
        placed = json.loads(row["meta_json"])["positions_from_frames"]
    pos = _positions(index)
    assert placed == {"metres_per_frame": 0.5, "route_length_m": None}
    assert pos == pytest.approx(np.arange(24) * 0.5)
    # the other traversal replays against it, in metres, with the index's scale
    code, out, err = run(capsys, "replay", pair["passes"]["dusk"], "--index", index,
                         "--model", pair["model"], "--no-filter", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["frames"] == 24 and summary["mean_m"] < 3.0
    # the same again with another scale is refused; the same scale is skipped
    code, _, err = _index_day(capsys, pair, index, "--metres-per-frame", "0.25")
    assert code == 1 and "0.5 metres per frame" in err
    code, out, _ = _index_day(capsys, pair, index, "--metres-per-frame", "0.5")
    assert code == 0 and "already indexed" in out


def test_route_length_places_the_last_frame_at_that_length(pair, tmp_path, capsys):
    index = tmp_path / "len.sqlite"
    code, _, err = _index_day(capsys, pair, index, "--route-length", "46")
    assert code == 0, err
    pos = _positions(index)
    assert pos[0] == 0 and pos[-1] == pytest.approx(46.0)
    code, out, err = run(capsys, "replay", pair["passes"]["dusk"], "--index", index,
                         "--model", pair["model"], "--no-filter", "--json")
    assert code == 0, err


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_a_scale_that_is_not_a_positive_number_is_refused(pair, tmp_path, capsys, value):
    code, _, err = _index_day(capsys, pair, tmp_path / "x.sqlite", "--metres-per-frame", value)
    assert code == 1 and f"--metres-per-frame {float(value)}" in err
    assert not (tmp_path / "x.sqlite").exists()
