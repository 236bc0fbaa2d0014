"""``edge index merge``: indexes of one site from several devices, unioned without loss or guesswork."""

from __future__ import annotations

import shutil

import pytest
from test_index_atomic_site import dump, make_site

from edge.cli import main
from edge.index.build import index_passes


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    return make_site(tmp_path_factory.mktemp("site"))


def _index(path, passes, model):
    index_passes(path, passes, model, show_progress=False)
    return path


def test_merge_is_the_index_of_all_passes(site, tmp_path, capsys):
    p1, p2, p3, p4 = site["passes"]
    ha, vlad = site["models"]["ha"], site["models"]["vlad"]
    a = _index(tmp_path / "a.sqlite", [p1, p2], ha)
    b = _index(tmp_path / "b.sqlite", [p2, p3, p4], ha)
    index_passes(b, [p3], vlad, show_progress=False)
    ref = _index(tmp_path / "ref.sqlite", [p1, p2, p3, p4], ha)
    index_passes(ref, [p3], vlad, show_progress=False)
    code = main(["index", "merge", str(a), str(b), "--out", str(tmp_path / "c.sqlite")])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "4 passes (1 in more than one input), 2 model(s)" in out
    assert dump(tmp_path / "c.sqlite") == dump(ref)
    code = main(["index", "verify", "--index", str(tmp_path / "c.sqlite")])
    assert code == 0


def test_a_pass_id_with_other_content_is_a_conflict_and_nothing_is_written(site, tmp_path, capsys):
    p1, p2 = site["passes"][:2]
    ha = site["models"]["ha"]
    a = _index(tmp_path / "a.sqlite", [p1, p2], ha)
    d = _index(tmp_path / "d.sqlite", [site["other_p02"]], ha)
    code = main(["index", "merge", str(a), str(d), "--out", str(tmp_path / "c.sqlite")])
    err = capsys.readouterr().err
    assert code == 1 and "edge: error: pass C1_P02 has other content" in err
    assert str(a) in err and str(d) in err
    assert not (tmp_path / "c.sqlite").exists()
    assert not list(tmp_path.glob(".c.sqlite*")), "no temporary is left behind"


def test_a_damaged_input_is_refused(site, tmp_path, capsys):
    p1, p2 = site["passes"][:2]
    ha = site["models"]["ha"]
    a = _index(tmp_path / "a.sqlite", [p1], ha)
    b = _index(tmp_path / "b.sqlite", [p2], ha)
    broken = tmp_path / "broken.sqlite"
    shutil.copy(b, broken)
    with open(broken, "r+b") as f:          # flip bytes inside the last page of encodings
        f.seek(-600, 2)
        chunk = f.read(64)
        f.seek(-600, 2)
        f.write(bytes(x ^ 0xFF for x in chunk))
    code = main(["index", "merge", str(a), str(broken), "--out", str(tmp_path / "c.sqlite")])
    err = capsys.readouterr().err
    assert code == 1 and f"index {broken} is damaged" in err
    assert not (tmp_path / "c.sqlite").exists()


def test_an_existing_output_or_a_repeated_input_is_refused(site, tmp_path, capsys):
    ha = site["models"]["ha"]
    a = _index(tmp_path / "a.sqlite", site["passes"][:1], ha)
    b = _index(tmp_path / "b.sqlite", site["passes"][1:2], ha)
    before = a.read_bytes()
    for argv, words in ((["index", "merge", str(a), str(b), "--out", str(a)], "exists"),
                        (["index", "merge", str(a), str(a), "--out", str(tmp_path / "x.sqlite")],
                         "given twice"),
                        (["index", "merge", str(a), "--out", str(tmp_path / "x.sqlite")],
                         "at least two")):
        assert main(argv) == 1
        assert words in capsys.readouterr().err
    assert a.read_bytes() == before
