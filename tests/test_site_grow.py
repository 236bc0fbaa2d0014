"""``edge localize --record`` and ``edge site grow|status|shrink`` on a toy corridor."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from test_index_atomic_site import dump, make_site
from toy_passes import PPM, strip

from edge.cli import main
from edge.index.build import index_passes
from edge.localize.record import WalkRecorder


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    site = make_site(tmp_path_factory.mktemp("grow"))
    index = site["root"] / "surveyed.sqlite"
    index_passes(index, site["passes"], site["models"]["ha"], show_progress=False)
    site["index"] = index
    site["walks"] = site["root"] / "walks"
    site["truth"] = {}
    # two wearers' walks of the surveyed corridor, in another light (no wheel)
    texture = strip(13.0, 5)
    for k, gain in ((7, 0.7), (8, 0.8)):
        site["truth"][k] = _walk(site["walks"] / f"W{k}.pass", texture, k, gain)
    # a walk of another corridor, and a walk with the lens covered
    _walk(site["walks"] / "W_other.pass", strip(13.0, 99), 9, 1.0)
    _walk(site["walks"] / "W_dark.pass", np.full_like(texture, 12), 10, 1.0)
    return site


def _walk(path, texture, k, gain, fps=4.0, length_m=12.0):
    """Record a walk along ``texture`` through the walk recorder; returns the true positions."""
    rng = np.random.default_rng(100 + k)
    n = int(length_m / 1.2 * fps)
    pos = np.minimum(np.arange(n) * 1.2 / fps * rng.uniform(0.95, 1.05), length_m)
    walk = WalkRecorder(path, site="toy", durable=False)
    for i in range(n):
        x = int(pos[i] * PPM)
        crop = texture[:, x:x + 208].astype(np.float32) * gain + rng.normal(0, 5, (117, 208, 3))
        walk.add_frame(20.0 + i / fps, np.clip(crop, 0, 255).astype(np.uint8))
    walk.close()
    return pos


def _grow(site, index, *walks, extra=()):
    return main(["site", "grow", *map(str, walks), "--index", str(index),
                 "--model", str(site["models"]["ha"]), *extra])


def test_a_recorded_walk_is_a_pass_without_a_wheel(site):
    from edge.passes import open_pass

    with open_pass(site["walks"] / "W7.pass") as r:
        assert r.complete and r.meta["source"] == "localized" and r.meta["gt_source"] == "none"
        assert len(r) == 40 and r.thumbnails([0]).shape == (1, 117, 208, 3)


def test_walks_of_the_site_grow_it_and_foreign_walks_are_refused(site, tmp_path, capsys):
    index = tmp_path / "site.sqlite"
    shutil.copy(site["index"], index)
    walks = [site["walks"] / n for n in ("W7.pass", "W8.pass", "W_other.pass", "W_dark.pass")]
    assert _grow(site, index, *walks, extra=["--report", str(tmp_path / "reports")]) == 0
    out = capsys.readouterr().out
    assert "2 of 4 walk(s) added" in out
    reports = {p.stem: json.loads(p.read_text()) for p in (tmp_path / "reports").glob("*.json")}
    assert reports["W7"]["status"] == "grown" and reports["W8"]["status"] == "grown"
    assert reports["W_other"]["status"] == "refused" and reports["W_dark"]["status"] == "refused"
    from edge.index.provenance import grown_passes
    from edge.index.store import open_index

    with open_index(index) as ix:
        grown = grown_passes(ix)
        assert {g["from_pass"] for g in grown.values()} == {"W7", "W8"}
        for pid, entry in grown.items():
            first, last = entry["frames"]
            k = int(entry["from_pass"][1:])
            placed = np.array([r[0] for r in ix.conn.execute(
                "SELECT position_m FROM frames WHERE pass_id = ? ORDER BY idx", (pid,))])
            err = np.abs(placed - site["truth"][k][first:last + 1])
            assert np.median(err) < 0.6, (pid, err)
            assert entry["placed_against"] == ["C1_P01", "C1_P02", "C1_P03", "C1_P04"]
    # the same walk again is already grown; a surveyed pass is not a walk
    assert _grow(site, index, site["walks"] / "W7.pass", site["passes"][0]) == 0
    out = capsys.readouterr().out
    assert "already grown" in out and "edge index add" in out
    assert main(["site", "status", "--index", str(index), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert len(status["surveyed"]) == 4 and len(status["grown"]) == len(grown)
    # grown passes are verified against the walks they came from
    assert main(["index", "verify", "--index", str(index)]) == 0
    assert "6 pass fingerprint(s) checked" in capsys.readouterr().out


def test_another_walk_of_the_same_name_is_refused(site, tmp_path, capsys):
    index = tmp_path / "site.sqlite"
    shutil.copy(site["index"], index)
    assert _grow(site, index, site["walks"] / "W7.pass") == 0
    again = tmp_path / "again" / "W7.pass"
    _walk(again, strip(13.0, 5), 21, 0.75)
    before = dump(index)
    assert _grow(site, index, again) == 0
    assert "from another walk of the same name" in capsys.readouterr().out
    assert dump(index) == before


def test_an_unfinished_walk_is_refused_with_what_to_do(site, tmp_path, capsys):
    from edge.passes import PassWriter

    walk = tmp_path / "W_cut.pass"
    w = PassWriter(walk, {"route": "unplaced", "source": "localized"}, durable=False)
    w.add_frame(np.zeros((117, 208, 3), np.uint8), 1.0, 2.0)
    w.abandon()
    index = tmp_path / "site.sqlite"
    shutil.copy(site["index"], index)
    assert _grow(site, index, walk) == 0
    assert "edge pass recover" in capsys.readouterr().out
    # a walk whose database is damaged is refused by name; the others still grow
    broken = tmp_path / "W_broken.pass"
    shutil.copytree(site["walks"] / "W8.pass", broken)
    (broken / "pass.sqlite").write_bytes(b"not a database" * 100)
    before = dump(index)
    assert _grow(site, index, broken, site["walks"] / "W7.pass") == 0
    out = capsys.readouterr().out
    assert "W_broken  refused" in out and "1 of 2 walk(s) added" in out
    assert dump(index) != before


def test_shrink_restores_the_index_exactly(site, tmp_path, capsys):
    index = tmp_path / "site.sqlite"
    shutil.copy(site["index"], index)
    before = dump(index)
    assert _grow(site, index, site["walks"] / "W7.pass", site["walks"] / "W8.pass") == 0
    assert dump(index) != before
    assert main(["site", "shrink", "--index", str(index), "--pass", "W7", "--dry-run"]) == 0
    assert "would remove" in capsys.readouterr().out
    assert main(["site", "shrink", "--index", str(index), "--pass", "W7"]) == 0
    assert main(["site", "shrink", "--index", str(index), "--since", "2000-01-01"]) == 0
    capsys.readouterr()
    assert dump(index) == before
    assert main(["index", "verify", "--index", str(index)]) == 0


def test_shrink_refuses_surveyed_passes_and_unknown_ids(site, tmp_path, capsys):
    index = tmp_path / "site.sqlite"
    shutil.copy(site["index"], index)
    before = dump(index)
    assert main(["site", "shrink", "--index", str(index), "--pass", "C1_P01"]) == 1
    assert "surveyed, not grown" in capsys.readouterr().err
    assert main(["site", "shrink", "--index", str(index), "--pass", "nope"]) == 1
    assert "no such grown pass" in capsys.readouterr().err
    assert main(["site", "shrink", "--index", str(index), "--since", "yesterday"]) == 1
    assert "expected a date" in capsys.readouterr().err
    assert dump(index) == before


def test_grown_passes_weigh_less_in_the_filter(site, tmp_path):
    from edge.localize.pipeline import Localizer

    index = tmp_path / "site.sqlite"
    shutil.copy(site["index"], index)
    assert _grow(site, index, site["walks"] / "W7.pass") == 0
    loc = Localizer.from_index(index, site["models"]["ha"])
    weights = loc.filter._weights
    grown = np.array([p.startswith("W7+") for p in loc.matcher.db.pass_ids])
    assert grown.any() and np.all(weights[grown] == 0.8) and np.all(weights[~grown] == 1.0)
    flat = Localizer.from_index(index, site["models"]["ha"], grown_weight=None)
    assert flat.filter._weights is None
    # frame by frame, a grown row answers only by a margin over the surveyed rows
    from edge.passes import open_pass

    with open_pass(site["walks"] / "W8.pass") as r:
        thumbs = r.thumbnails(np.arange(len(r)))
    answers = {}
    for weight in (None, 1e-6):
        single = Localizer.from_index(index, site["models"]["ha"], use_filter=False,
                                      grown_weight=weight)
        answers[weight] = [e.position_m for i, t in enumerate(thumbs)
                           for e in single.push(t, float(i))]
        rows = single.matcher.db.pass_ids
    assert len(answers[None]) == len(thumbs)
    positions = single.matcher.db.positions
    surveyed = {float(x) for x, p in zip(positions, rows, strict=True) if not p.startswith("W7+")}
    assert set(answers[1e-6]) <= surveyed            # never a grown row when it weighs nothing
    assert not set(answers[None]) <= surveyed        # unweighted, grown rows do answer


def test_localize_record_keeps_the_walk_and_its_estimates(site, tmp_path, capsys):
    from edge.passes import open_pass

    out = tmp_path / "walks"
    code = main(["localize", "--camera", str(site["passes"][3]), "--index", str(site["index"]),
                 "--model", str(site["models"]["ha"]), "--record", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    (walk,) = out.glob("W*.pass")
    with open_pass(walk) as r, open_pass(site["passes"][3]) as src:
        assert len(r) == len(src)
        np.testing.assert_array_equal(r.times(), src.times())
        np.testing.assert_array_equal(r.thumbnails([5]), src.thumbnails([5]))
        estimates = [json.loads(d) for _, kind, d in r.events() if kind == "estimate"]
        assert len(estimates) == len(src) and {"route", "position_m"} <= set(estimates[0])
        assert r.meta["localized_with"]["index"] == str(site["index"].resolve())
