"""Ground truth as place-recognition datasets ship it, read back exactly or refused clearly."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from edge.errors import EvaluationError
from edge.evaluate.groundtruth import (
    GroundTruth,
    identity,
    load_ground_truth,
    read_vpr_bench,
    vpr_bench_layout,
)
from edge.evaluate.sequences import sequence_ground_truth

N_REF, N_QUERY = 7, 5
#: The truth every format below encodes: query -> correct references (query 3 has none).
TRUTH = [[0, 1], [2], [3, 4, 5], [], [6]]


def _images(folder, n, seed):
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    for i in range(n):
        cv2.imwrite(str(folder / f"{i:07d}.jpg"), rng.integers(0, 256, (12, 16, 3), np.uint8))
    return sorted(p.name for p in folder.iterdir())


def _vpr_rows(truth, order=None):
    order = range(len(truth)) if order is None else order
    rows = np.empty((len(truth), 2), dtype=object)
    for row, q in enumerate(order):
        rows[row, 0] = q
        rows[row, 1] = list(truth[q])
    return rows


@pytest.fixture
def dataset(tmp_path):
    """A VPR-Bench folder: 7 references, 5 queries, ground_truth_new.npy (rows shuffled)."""
    root = tmp_path / "tiny_dataset"
    refs = _images(root / "ref", N_REF, 0)
    queries = _images(root / "query", N_QUERY, 1)
    np.save(root / "ground_truth_new.npy", _vpr_rows(TRUTH, order=[4, 0, 3, 1, 2]))
    return root, queries, refs


def _as_lists(gt: GroundTruth):
    return [a.tolist() for a in gt.correct]


def test_vpr_bench_layout_read_back_exactly(dataset):
    root, queries, refs = dataset
    ref, query, gt_path = vpr_bench_layout(root)
    assert (ref.name, query.name, gt_path.name) == ("ref", "query", "ground_truth_new.npy")
    gt = load_ground_truth(gt_path, queries, refs, tolerance=2)  # not widened: as shipped
    assert _as_lists(gt) == TRUTH and gt.shape == (N_QUERY, N_REF)
    assert gt.matched.tolist() == [True, True, True, False, True]
    assert gt.matrix().sum() == 7 and gt.summary()["queries_with_match"] == 4
    # the same through the sequence entry point (folders listed in natural order)
    assert _as_lists(sequence_ground_truth(ref, query, gt_path)) == TRUTH


def test_vpr_bench_entries_as_arrays_and_scalars(tmp_path):
    rows = np.empty((3, 2), dtype=object)
    rows[0] = [np.int64(0), np.array([1, 2])]
    rows[1] = [1, 4]               # one reference as a scalar
    rows[2] = [2.0, (0, 0, 3)]     # integral float index; tuple with a repeat
    np.save(tmp_path / "gt.npy", rows)
    gt = read_vpr_bench(tmp_path / "gt.npy", 3, 5)
    assert _as_lists(gt) == [[1, 2], [4], [0, 3]]


def test_a_missing_part_of_the_vpr_bench_layout_is_named(dataset):
    root, _, _ = dataset
    (root / "ground_truth_new.npy").unlink()
    with pytest.raises(EvaluationError, match="lacks ground_truth_new.npy"):
        vpr_bench_layout(root)
    with pytest.raises(EvaluationError, match="does not exist"):
        vpr_bench_layout(root / "absent")


def _malformed_vpr(tmp_path, rows, n_queries=N_QUERY):
    path = tmp_path / "ground_truth_new.npy"
    np.save(path, rows)
    with pytest.raises(EvaluationError) as err:
        read_vpr_bench(path, n_queries, N_REF)
    assert str(path) in str(err.value)
    return str(err.value)


def test_malformed_vpr_bench_files_are_refused(tmp_path):
    wide = np.empty((N_QUERY, 3), dtype=object)
    wide[:] = 0
    assert "shape (5, 3)" in _malformed_vpr(tmp_path, wide)
    assert "4 rows for 5 query images" in _malformed_vpr(tmp_path, _vpr_rows(TRUTH[:4]))
    twice = _vpr_rows(TRUTH)
    twice[4, 0] = 1
    assert "query 1 has two rows" in _malformed_vpr(tmp_path, twice)
    out_q = _vpr_rows(TRUTH)
    out_q[4, 0] = 9
    assert "names query 9, outside 0..4" in _malformed_vpr(tmp_path, out_q)
    out_r = _vpr_rows(TRUTH)
    out_r[1, 1] = [2, 7]
    assert "reference 7, outside 0..6" in _malformed_vpr(tmp_path, out_r)
    text = _vpr_rows(TRUTH)
    text[2, 1] = "3,4"
    assert "give a list of reference indices" in _malformed_vpr(tmp_path, text)
    floats = _vpr_rows(TRUTH)
    floats[2, 1] = [3.5]
    assert "expected an integer index" in _malformed_vpr(tmp_path, floats)
    numeric = np.zeros((N_QUERY, 2))
    assert "object array" in _malformed_vpr(tmp_path, numeric)
    nothing = _vpr_rows([[]] * N_QUERY)
    assert "no query has a correct reference" in _malformed_vpr(tmp_path, nothing)


class _RunsCode:
    """A pickle that would run a command when loaded by an unrestricted unpickler."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_an_object_file_that_would_run_code_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    rows = _vpr_rows(TRUTH)
    rows[0, 1] = _RunsCode(marker)
    path = tmp_path / "ground_truth_new.npy"
    np.save(path, rows, allow_pickle=True)
    with pytest.raises(EvaluationError, match="not a readable NumPy ground-truth array"):
        read_vpr_bench(path, N_QUERY, N_REF)
    assert not marker.exists()


def _truth_matrix():
    m = np.zeros((N_QUERY, N_REF), dtype=np.uint8)
    for q, refs in enumerate(TRUTH):
        m[q, refs] = 1
    return m


@pytest.mark.parametrize("form", ["npy-bool", "npy-int", "csv", "png", "png-colour"])
def test_a_matrix_in_each_format_is_read_back_exactly(tmp_path, form):
    m = _truth_matrix()
    if form == "npy-bool":
        path = tmp_path / "gt.npy"
        np.save(path, m.astype(bool))
    elif form == "npy-int":
        path = tmp_path / "gt.npy"
        np.save(path, m.astype(np.int32))
    elif form == "csv":
        path = tmp_path / "gt.csv"
        np.savetxt(path, m, fmt="%d", delimiter=",")
    else:
        path = tmp_path / "gt.png"
        img = m * np.uint8(255)
        if form == "png-colour":
            img = np.repeat(img[..., None], 3, axis=2)  # grey saved as three equal channels
        cv2.imwrite(str(path), img)
    gt = load_ground_truth(path, [f"q{i}.jpg" for i in range(N_QUERY)],
                           [f"r{i}.jpg" for i in range(N_REF)], tolerance=2)
    assert _as_lists(gt) == TRUTH
    np.testing.assert_array_equal(gt.matrix(), m.astype(bool))


def test_a_png_matrix_counts_any_non_zero_pixel(tmp_path):
    m = _truth_matrix() * np.uint8(3)  # faint but non-zero
    cv2.imwrite(str(tmp_path / "gt.png"), m)
    gt = load_ground_truth(tmp_path / "gt.png", ["q"] * N_QUERY, ["r"] * N_REF)
    assert _as_lists(gt) == TRUTH


def _refused(path, match, queries=N_QUERY, refs=N_REF, names=None):
    qn, rn = names or ([f"{i:07d}.jpg" for i in range(queries)],
                       [f"{i:07d}.jpg" for i in range(refs)])
    with pytest.raises(EvaluationError, match=match) as err:
        load_ground_truth(path, qn, rn)
    assert str(path) in str(err.value)


def test_malformed_matrices_are_refused(tmp_path):
    np.save(tmp_path / "wide.npy", np.zeros((N_QUERY, N_REF + 1)))
    _refused(tmp_path / "wide.npy", r"shape \(5, 8\); the folders need \(5, 7\)")
    np.save(tmp_path / "t.npy", _truth_matrix().T)
    _refused(tmp_path / "t.npy", "looks transposed")
    np.save(tmp_path / "flat.npy", np.zeros(N_REF))
    _refused(tmp_path / "flat.npy", "1-d array")
    scores = _truth_matrix().astype(float) * 0.7
    np.save(tmp_path / "scores.npy", scores)
    _refused(tmp_path / "scores.npy", "value 0.7 at query 0, reference 0")
    np.savetxt(tmp_path / "ragged.csv", _truth_matrix(), fmt="%d", delimiter=",")
    (tmp_path / "ragged.csv").write_text((tmp_path / "ragged.csv").read_text() + "1,0\n")
    _refused(tmp_path / "ragged.csv", "rows of")
    cv2.imwrite(str(tmp_path / "deep.png"), _truth_matrix().astype(np.uint16) * 1000)
    _refused(tmp_path / "deep.png", "uint16 image")
    colour = np.zeros((N_QUERY, N_REF, 3), np.uint8)
    colour[0, 0] = (0, 0, 255)
    cv2.imwrite(str(tmp_path / "colour.png"), colour)
    _refused(tmp_path / "colour.png", "a colour image")
    (tmp_path / "gt.txt").write_text("0 1\n")
    _refused(tmp_path / "gt.txt", "unknown ground-truth format .txt")
    (tmp_path / "empty.csv").write_text("\n")
    _refused(tmp_path / "empty.csv", "empty")
    with pytest.raises(EvaluationError, match="does not exist"):
        load_ground_truth(tmp_path / "absent.csv", ["q"], ["r"])


def _names():
    return [f"{i:07d}.jpg" for i in range(N_QUERY)], [f"{i:07d}.jpg" for i in range(N_REF)]


def test_a_correspondence_csv_by_name_and_index(tmp_path):
    qn, rn = _names()
    lines = ["query,reference"]  # a header
    for q, refs in enumerate(TRUTH):
        for j, r in enumerate(refs):
            # alternate reference names (with a folder) and indices
            lines.append(f"query/{qn[q]},{'ref/' + rn[r] if j % 2 == 0 else r}")
    (tmp_path / "pairs.csv").write_text("\n".join(lines) + "\n")
    exact = load_ground_truth(tmp_path / "pairs.csv", qn, rn, tolerance=0)
    assert _as_lists(exact) == TRUTH  # query 3 has no row: no true match
    widened = load_ground_truth(tmp_path / "pairs.csv", qn, rn, tolerance=1)
    assert _as_lists(widened) == [[0, 1, 2], [1, 2, 3], [2, 3, 4, 5, 6], [], [5, 6]]
    assert "correspondences pairs.csv" in widened.source


def test_malformed_correspondence_csvs_are_refused(tmp_path):
    qn, rn = _names()
    cases = {
        "unknown_query.csv": ("0000000.jpg,0\n0000099.jpg,1\n", r":2: query '0000099.jpg' is not"),
        "unknown_ref.csv": ("0000000.jpg,0000042.jpg\n", "reference '0000042.jpg' is neither"),
        "ref_out.csv": ("0000000.jpg,7\n", "reference index 7 is outside 0..6"),
        "three.csv": ("0000000.jpg,1,2\n", "3 fields"),
        "header_only.csv": ("query,reference\n", "no correspondence rows"),
    }
    for name, (text, match) in cases.items():
        (tmp_path / name).write_text(text)
        _refused(tmp_path / name, match, names=(qn, rn))


def test_identity_with_tolerance_and_unequal_lengths():
    gt = identity(4, 4, tolerance=1)
    assert _as_lists(gt) == [[0, 1], [0, 1, 2], [1, 2, 3], [2, 3]]
    assert "identity, +-1 frames" == gt.source
    assert _as_lists(identity(3, 3, tolerance=0)) == [[0], [1], [2]]
    with pytest.raises(EvaluationError, match="query folder has 5 images and the reference "
                       "folder 7.*--ground-truth"):
        identity(N_QUERY, N_REF)


def test_hits_of_ranked_references():
    gt = GroundTruth.from_sets(TRUTH, N_REF, "test")
    ranked = np.array([[1, 5], [0, 2], [6, 4], [0, 1], [6, 6]])
    assert gt.hits(ranked).tolist() == [[True, False], [False, True], [False, True],
                                        [False, False], [True, True]]
