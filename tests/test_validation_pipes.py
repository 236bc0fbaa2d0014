"""A closed pipe on standard output (``edge ... | head -1``) ends a command quietly, status 141.

These run ``edge`` as a real process whose standard output is a pipe that the
test closes early, as ``head`` does: nothing may be printed on standard
error (no traceback, no "Exception ignored ... BrokenPipeError" at
interpreter exit).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from toy_passes import strip, write_pass

EDGE = [sys.executable, "-m", "edge"]
QUIET = {**os.environ, "EDGE_PROGRESS": "0", "PYTHONWARNINGS": "ignore"}


def _clean(err: str) -> None:
    for text in ("Traceback", "Exception ignored", "BrokenPipeError", "internal error", "Error"):
        assert text not in err, err


def closed_at_once(argv, timeout=120) -> tuple[int, str]:
    """Run ``edge argv`` with its standard output closed before it writes anything."""
    p = subprocess.Popen(EDGE + [str(a) for a in argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=QUIET)
    p.stdout.close()
    try:
        err = p.stderr.read().decode()
        return p.wait(timeout=timeout), err
    finally:
        if p.poll() is None:
            p.kill()


def first_line_then_closed(argv, timeout=120) -> tuple[int, str, bytes]:
    """``edge argv | head -1``: read one line of its output, then close the pipe."""
    p = subprocess.Popen(EDGE + [str(a) for a in argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=QUIET)
    try:
        line = p.stdout.readline()
        p.stdout.close()
        err = p.stderr.read().decode()
        return p.wait(timeout=timeout), err, line
    finally:
        if p.poll() is None:
            p.kill()


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    from edge.graphs.build import build_model, save_model
    from edge.index import index_passes
    from edge.vocab import Vocabulary

    root = tmp_path_factory.mktemp("pipes")
    texture = strip(14.0, 2)
    passes = [write_pass(root / "passes", texture, k) for k in (1, 2, 3)]
    words = np.abs(np.random.default_rng(4).standard_normal((16, 136))).astype(np.float32)
    vocab = Vocabulary(words / np.linalg.norm(words, axis=1, keepdims=True), "sf_gabor",
                       ["C1_P01", "C1_P02"], "C1")
    model = root / "ha.onnx"
    save_model(build_model("sf_gabor", "ha", vocab), model)
    index = root / "site.sqlite"
    index_passes(index, passes[:2], model, show_progress=False)
    return {"index": index, "model": model, "query": passes[2], "vocab": vocab.save(root / "v.npz")}


def test_record_print_config_into_a_closed_pipe():
    status, err = closed_at_once(["record", "--print-config"])
    assert status == 141, err
    _clean(err)
    assert err == ""


def test_localize_head_one(site):
    status, err, line = first_line_then_closed(
        ["localize", "--camera", site["query"], "--index", site["index"], "--model", site["model"],
         "--no-filter"])
    assert line.startswith(b'{"frame":0,'), line
    assert status == 141, err
    _clean(err)


def test_localize_into_a_pipe_closed_at_once(site):
    status, err = closed_at_once(["localize", "--camera", site["query"], "--index", site["index"],
                                  "--model", site["model"]])
    assert status == 141, err
    _clean(err)


def test_vocab_info_and_replay_json_into_a_closed_pipe(site):
    status, err = closed_at_once(["vocab", "info", site["vocab"]])
    assert status == 141, err
    _clean(err)
    status, err = closed_at_once(["replay", site["query"], "--index", site["index"], "--model",
                                  site["model"], "--json"])
    assert status == 141, err
    _clean(err)


def test_an_open_pipe_still_gets_everything(site):
    """The control: with the pipe read to the end, localize writes every frame and exits 0."""
    p = subprocess.run(EDGE + ["localize", "--camera", str(site["query"]), "--index",
                               str(site["index"]), "--model", str(site["model"]), "--max-frames", "5"],
                       capture_output=True, env=QUIET, timeout=120)
    assert p.returncode == 0, p.stderr.decode()
    assert len(p.stdout.splitlines()) == 5
