"""The fast path from the command line: `edge vocab cells`, `edge graph build --cells`,
`edge localize/replay --query`, and each refusal.

One small corridor (a strip of texture the camera slides along, 24 px per
metre), four real passes; a real SF_GABOR vocabulary trained by
`edge vocab train` on three of them, real ONNX models (exact HA, the cells
model, VLAD, LW_COLOR), a real SQLite index and onnxruntime sessions.  The
fourth pass is the held-out query.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from toy_passes import strip, write_pass

from edge.cli import main

REPO = Path(__file__).resolve().parent.parent


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """Passes, vocabulary, cells, models and index, made through the CLI where the CLI makes them."""
    from edge.graphs.build import build_model, save_model
    from edge.index import index_passes
    from edge.vocab import Vocabulary

    root = tmp_path_factory.mktemp("fastcli")
    texture = strip(14.0, 3)
    folder = root / "passes"
    passes = [write_pass(folder, texture, k) for k in (1, 2, 3, 4)]
    vocab = root / "C1_ha48.npz"
    assert main(["vocab", "train", "--method", "sf_gabor", "--k", "48", "--frames-per-pass", "16",
                 "--descriptors-per-frame", "60", "--engine", "graph", "--iterations", "10",
                 str(folder), "--exclude", "C1_P04", "--out", str(vocab)]) == 0
    cells = root / "C1_cells.npz"
    assert main(["vocab", "cells", "--vocab", str(vocab), "--passes", str(folder),
                 "--exclude", "C1_P04", "--cells", "6", "--out", str(cells)]) == 0
    fast = root / "fast.onnx"
    assert main(["graph", "build", "--method", "sf_gabor", "--encoding", "ha", "--vocab", str(vocab),
                 "--cells", str(cells), "--out", str(fast)]) == 0
    v = Vocabulary.load(vocab)
    models = {"fast": fast, "vlad": root / "vlad.onnx", "lw": root / "lw.onnx"}
    save_model(build_model("sf_gabor", "vlad", v), models["vlad"])
    save_model(build_model("lw_color", "none"), models["lw"])
    index = root / "site.sqlite"
    assert main(["index", "add", *map(str, passes[:3]), "--index", str(index),
                 "--model", str(fast)]) == 0
    for name in ("vlad", "lw"):
        index_passes(index, passes[:3], models[name], show_progress=False)
    return {"root": root, "folder": folder, "passes": passes, "vocab": vocab, "cells": cells,
            "models": models, "index": index, "query": passes[3]}


# ------------------------------------------------------------------ edge vocab cells


def test_vocab_cells_spill_from_the_training_descriptors(site, capsys):
    from edge.vocab import Vocabulary
    from edge.vocab.cells import WordCells, training_descriptors, word_cells
    from edge.vocab.fit import kmeans

    out_path = site["root"] / "cells_again.npz"
    code, out, err = run(capsys, "vocab", "cells", "--vocab", site["vocab"], "--passes",
                         *site["passes"][:3], "--cells", "6", "--spill", "1.0", "--out", out_path)
    assert code == 0, err
    vocab = Vocabulary.load(site["vocab"])
    cells = WordCells.load(out_path)
    assert len(cells.centres) == 6 and cells.vocabulary.words_sha256() == vocab.words_sha256()
    assert len(cells.spill) > 0
    m = re.search(r"6 cells of 48 words x 136 \(sf_gabor\), (\d+) spilled memberships", out)
    assert m and int(m.group(1)) == len(cells.spill)
    # the descriptors are the very ones that trained the vocabulary (same sampling and seed)
    m = re.search(r"from (\d+) descriptors of C1_P01, C1_P02, C1_P03: ([\d.]+) words searched "
                  r"per descriptor on average, agreement with exact HA ([\d.]+)", out)
    assert m, out
    assert int(m.group(1)) == vocab.sampling["n_samples"]
    d, ids = training_descriptors(vocab, site["passes"][:3], show_progress=False)
    assert ids == ("C1_P01", "C1_P02", "C1_P03") and len(d) == int(m.group(1))
    words, _ = kmeans(d, vocab.k, vocab.seed, vocab.extra["max_iter"])   # they retrain its words
    np.testing.assert_array_equal(words, vocab.words)
    assert float(m.group(2)) == pytest.approx(cells.mean_words_searched(d), abs=0.05)
    assert float(m.group(3)) == pytest.approx(cells.agreement(d), abs=5e-4)
    assert float(m.group(2)) < vocab.k                      # fewer words than the flat search
    np.testing.assert_array_equal(cells.spill, word_cells(vocab, cells=6, descriptors=d).spill)
    # the spill raises the agreement over cells without it
    bare = word_cells(vocab, cells=6, spill=0.0)
    assert cells.agreement(d) > bare.agreement(d) + 0.02
    # and the fixture's run (a folder with --exclude) made the same cells
    same = WordCells.load(site["cells"])
    np.testing.assert_array_equal(same.spill, cells.spill)


def test_vocab_cells_spill_from_the_words_alone(site, capsys):
    from edge.vocab.cells import WordCells

    out_path = site["root"] / "cells_words.npz"
    code, out, err = run(capsys, "vocab", "cells", "--vocab", site["vocab"], "--cells", "6",
                         "--spill", "0.5", "--out", out_path)
    assert code == 0, err
    cells = WordCells.load(out_path)
    assert len(cells.spill) == 24                           # 0.5 x 48 words
    assert "24 spilled memberships" in out and "from the words alone" in out
    assert "agreement" in out and "words searched per descriptor on average" not in out
    from_descriptors = WordCells.load(site["cells"])
    assert not np.array_equal(np.sort(cells.spill[:, 1]), np.sort(from_descriptors.spill[:24, 1]))


def test_vocab_cells_refusals(site, capsys, tmp_path):
    from edge.vocab import Vocabulary

    code, _, err = run(capsys, "vocab", "cells", "--vocab", site["vocab"], "--passes",
                       site["passes"][0], site["query"], "--out", tmp_path / "c.npz")
    assert code == 1
    assert err.startswith("edge: error: pass C1_P04 did not train the sf_gabor vocabulary")
    assert "trained on C1_P01, C1_P02, C1_P03" in err and "Traceback" not in err
    assert not (tmp_path / "c.npz").exists()

    code, _, err = run(capsys, "vocab", "cells", "--vocab", tmp_path / "none.npz", "--out",
                       tmp_path / "c.npz")
    assert code == 1 and err.startswith("edge: error: vocabulary file") and "none.npz" in err

    code, _, err = run(capsys, "vocab", "cells", "--vocab", site["vocab"], "--exclude", "C1_P01",
                       "--out", tmp_path / "c.npz")
    assert code == 1 and "--exclude" in err and "--passes" in err

    code, _, err = run(capsys, "vocab", "cells", "--vocab", site["vocab"], "--passes",
                       tmp_path / "nothing.pass", "--out", tmp_path / "c.npz")
    assert code == 1 and "nothing.pass" in err

    code, _, err = run(capsys, "vocab", "cells", "--vocab", site["vocab"], "--cells", "0",
                       "--out", tmp_path / "c.npz")
    assert code == 1 and "cells must be a positive integer" in err

    v = Vocabulary.load(site["vocab"])
    unknown = tmp_path / "imported.npz"
    Vocabulary(v.words, "sf_gabor", trained_on=None, route="C1").save(unknown)
    code, _, err = run(capsys, "vocab", "cells", "--vocab", unknown, "--passes", site["passes"][0],
                       "--out", tmp_path / "c.npz")
    assert code == 1 and "does not record which passes trained it" in err


# ------------------------------------------------------------------ edge graph build --cells


def test_graph_build_cells_model_encodes_with_the_cells(site, capsys, tmp_path):
    from edge.graphs.artifact import read_manifest
    from edge.graphs.runtime import load_encoder
    from edge.passes import open_pass
    from edge.vocab.cells import WordCells
    from edge.vocab.train import describer

    alone = tmp_path / "fast_alone.onnx"
    code, out, err = run(capsys, "graph", "build", "--method", "sf_gabor", "--encoding", "ha",
                         "--cells", site["cells"], "--out", alone)
    assert code == 0, err
    assert "sf_gabor + ha_cells (6 cells) -> (48,) chi2" in out
    # without --vocab the same model as with it: the cells file holds the words
    assert read_manifest(alone)["sha256"] == read_manifest(site["models"]["fast"])["sha256"]
    enc = load_encoder(site["models"]["fast"])
    assert enc.encoding == "ha_cells" and enc.scoring == "chi2"
    cells = WordCells.load(site["cells"])
    describe, _ = describer("sf_gabor", {}, "graph")
    with open_pass(site["query"]) as p:
        frames = p.thumbnails(np.arange(3))
    for f in frames:
        np.testing.assert_array_equal(enc.encode(f[None]), cells.encode(describe(f[None])))
    code, out, _ = run(capsys, "graph", "info", site["models"]["fast"])
    assert code == 0 and "encoding   ha_cells (48 words)" in out


def test_graph_build_cells_refusals(site, capsys, tmp_path):
    from edge.vocab import Vocabulary

    out = tmp_path / "m.onnx"
    base = ["graph", "build", "--method", "sf_gabor", "--out", out]
    code, _, err = run(capsys, *base, "--encoding", "vlad", "--vocab", site["vocab"],
                       "--cells", site["cells"])
    assert code == 1 and err.startswith("edge: error: --cells are a hard-assignment search")
    assert "--encoding ha, not 'vlad'" in err

    v = Vocabulary.load(site["vocab"])
    other = tmp_path / "other.npz"
    Vocabulary(v.words[::-1].copy(), "sf_gabor", trained_on=v.trained_on, route="C1").save(other)
    code, _, err = run(capsys, *base, "--encoding", "ha", "--vocab", other, "--cells", site["cells"])
    assert code == 1 and "were made from other words" in err and "other.npz" in err

    code, _, err = run(capsys, *base, "--encoding", "ha", "--cells", tmp_path / "none.npz")
    assert code == 1 and err.startswith("edge: error: word cells") and "not found" in err

    code, _, err = run(capsys, *base, "--encoding", "ha", "--cells", site["cells"],
                       "--temporal-pad", "symmetric")  # allowed: the model records its padding
    assert code == 0, err
    from edge.graphs.runtime import load_encoder

    assert load_encoder(out).meta["temporal_pad"] == "symmetric"
    out.unlink()

    code, _, err = run(capsys, "graph", "build", "--method", "dsift", "--encoding", "ha",
                       "--cells", site["cells"], "--out", out)
    assert code == 1 and "sf_gabor descriptors, not dsift" in err
    assert not out.exists()


# ------------------------------------------------------------------ --query


def test_replay_queries(site, capsys):
    base = ["replay", site["query"], "--index", site["index"], "--model", site["models"]["fast"],
            "--json"]
    summaries = {}
    for query in ("exact", "projected", "windowed"):
        code, out, err = run(capsys, *base, "--query", query)
        assert code == 0, err
        summaries[query] = json.loads(out.splitlines()[0])
    code, out, _ = run(capsys, *base)                       # the default is the exact query
    assert code == 0 and json.loads(out.splitlines()[0])["query"] == "exact"
    for query, s in summaries.items():
        assert s["query"] == query and s["frames"] == 40 and s["route_accuracy"] == 1.0
        assert s["median_m"] < 1.0, (query, s)
    assert summaries["exact"]["full_search_share"] == 1.0
    assert summaries["projected"]["full_search_share"] == 1.0
    assert 0.0 < summaries["windowed"]["full_search_share"] < 0.8   # it did search windows

    code, out, _ = run(capsys, "replay", site["query"], "--index", site["index"], "--model",
                       site["models"]["fast"], "--query", "windowed")
    assert code == 0
    head = out.splitlines()[0]
    assert "query windowed" in head and "searched in full" in head
    assert "windowed" in out.splitlines()[3]                # the table's query column


@pytest.mark.parametrize("query", ["exact", "projected", "windowed"])
def test_localize_queries(site, capsys, query):
    code, out, err = run(capsys, "localize", "--camera", site["query"], "--index", site["index"],
                         "--model", site["models"]["fast"], "--max-frames", "30", "--query", query)
    assert code == 0, err
    lines = [json.loads(x) for x in out.splitlines()]
    assert [e["frame"] for e in lines] == list(range(30))
    assert all(e["route"] == "C1" for e in lines)
    assert f"30 frames localized, query {query}" in err
    m = re.search(r"\((\d+) of 30 searched in full\)", err)
    if query == "windowed":
        assert m and 0 < int(m.group(1)) < 30
    else:
        assert m is None


def test_query_refusals(site, capsys, tmp_path):
    loc = ["localize", "--camera", site["query"], "--index", site["index"], "--max-frames", "3"]
    code, out, err = run(capsys, *loc, "--model", site["models"]["fast"], "--query", "windowed",
                         "--no-filter")
    assert code == 1 and out == ""
    assert err.startswith("edge: error: --query windowed") and "needs the filter" in err
    assert "--no-filter" in err and "--query projected" in err

    code, _, err = run(capsys, *loc, "--model", site["models"]["lw"], "--query", "projected")
    assert code == 1
    assert err.startswith("edge: error: --query projected serves chi2-scored histograms")
    assert "and Hellinger-scored VLAD" in err
    assert "lw_color/none with euclidean scoring" in err and "--query exact" in err

    rep = ["replay", site["query"], "--index", site["index"]]
    code, _, err = run(capsys, *rep, "--model", site["models"]["lw"], "--query", "windowed")
    assert code == 1 and "lw_color/none with euclidean scoring" in err and "lw.onnx" in err
    # the exact query serves the same models; VLAD (Hellinger) has the fast queries too
    code, _, err = run(capsys, *rep, "--model", site["models"]["lw"], "--no-filter", "--json")
    assert code == 0, err
    code, _, err = run(capsys, *rep, "--model", site["models"]["vlad"], "--query", "windowed",
                       "--json")
    assert code == 0, err

    code, _, err = run(capsys, *rep, "--model", site["models"]["fast"], "--query", "windowed",
                       "--no-filter")
    assert code == 1 and "needs the filter" in err

    code, _, err = run(capsys, *rep, "--model", tmp_path / "none.onnx", "--query", "windowed")
    assert code == 1 and "none.onnx" in err and "Traceback" not in err

    code, _, err = run(capsys, "replay", site["query"], "--index", tmp_path / "none.sqlite",
                       "--model", site["models"]["fast"], "--query", "projected")
    assert code == 1 and "none.sqlite" in err

    with pytest.raises(SystemExit) as exc:                  # not a query name: argparse
        main(["localize", "--camera", str(site["query"]), "--index", str(site["index"]),
              "--model", str(site["models"]["fast"]), "--query", "fast"])
    assert exc.value.code == 2
    assert "invalid choice: 'fast'" in capsys.readouterr().err


def test_make_matcher_by_name(site):
    from edge.errors import ConfigError
    from edge.index import Matcher, make_matcher, open_index
    from edge.index.build import model_sha256
    from edge.index.choose import query_name
    from edge.index.fast import ProjectedMatcher
    from edge.index.windowed import WindowedMatcher

    with open_index(site["index"]) as ix:
        fast = ix.load_encodings(model_sha256(site["models"]["fast"]))
        vlad = ix.load_encodings(model_sha256(site["models"]["vlad"]))
        lw = ix.load_encodings(model_sha256(site["models"]["lw"]))
    made = {q: make_matcher(fast, q) for q in ("exact", "projected", "windowed")}
    assert type(made["exact"]) is Matcher
    assert type(made["projected"]) is ProjectedMatcher
    assert type(made["windowed"]) is WindowedMatcher
    assert {q: query_name(m) for q, m in made.items()} == {q: q for q in made}
    assert make_matcher(fast, "projected", dims=4).dims == 4
    q = fast.row(5)
    assert made["projected"].query(q).position_m == made["exact"].query(q).position_m
    from edge.index.vlad_compact import CompactVladMatcher, WindowedCompactVladMatcher

    assert type(make_matcher(vlad, "projected", dims=8)) is CompactVladMatcher
    assert type(make_matcher(vlad, "windowed", dims=8)) is WindowedCompactVladMatcher
    with pytest.raises(ConfigError, match="serves chi2-scored.*lw_color/none with euclidean"):
        make_matcher(lw, "projected")
    with pytest.raises(ConfigError, match="needs the filter"):
        make_matcher(fast, "windowed", use_filter=False)
    with pytest.raises(ConfigError, match="unknown query 'fast'"):
        make_matcher(fast, "fast")


# ------------------------------------------------------------------ wiring


def test_service_runs_the_windowed_query():
    from edge.cli import build_parser

    unit = (REPO / "systemd" / "edge-localize.service").read_text()
    line = next(x for x in unit.splitlines() if x.startswith("ExecStart="))
    argv = shlex.split(line.partition("=")[2])
    argv = argv[argv.index("edge") + 1:]
    args = build_parser().parse_args(argv)
    assert args.command == "localize" and args.query == "windowed" and not args.no_filter
    assert args.quiet and str(args.socket).endswith("localize.sock")


def test_cli_defaults_are_the_librarys():
    from edge.cli import build_parser
    from edge.cli.cmd_localize import QUERY_CHOICES
    from edge.index.choose import QUERIES
    from edge.vocab.cells import FAST_CELLS, FAST_SPILL

    assert QUERY_CHOICES == QUERIES
    p = build_parser()
    args = p.parse_args(["vocab", "cells", "--vocab", "v.npz", "--out", "c.npz"])
    assert (args.cells, args.spill, args.passes) == (FAST_CELLS, FAST_SPILL, [])
    assert p.parse_args(["replay", "x.pass", "--index", "i", "--model", "m"]).query == "exact"
    assert p.parse_args(["localize", "--camera", "c", "--index", "i", "--model", "m"]).query == "exact"


def test_fast_queries_keep_their_projection_beside_the_index(site):
    from edge.index.build import model_sha256
    from edge.localize.pipeline import Localizer, projection_cache_path

    sha = model_sha256(site["models"]["fast"])
    path = projection_cache_path(site["index"], sha)
    assert path.parent == site["index"].parent and sha[:12] in path.name
    path.unlink(missing_ok=True)
    first = Localizer.from_index(site["index"], site["models"]["fast"], query="projected")
    assert first.matcher.cache_status == "saved" and path.is_file()
    second = Localizer.from_index(site["index"], site["models"]["fast"], query="windowed")
    assert second.matcher.cache_status == "loaded"  # the windowed query shares the projection
    np.testing.assert_array_equal(second.matcher._z, first.matcher._z)
    one_route = Localizer.from_index(site["index"], site["models"]["fast"], query="projected",
                                     route="C1")
    assert one_route.matcher.cache_status == "saved"
    assert projection_cache_path(site["index"], sha, "C1").is_file()
    off = Localizer.from_index(site["index"], site["models"]["fast"], query="projected",
                               query_options={"cache": None})
    assert off.matcher.cache_status == "off"
