"""A small real site for the index's atomicity and integrity tests (helpers, no tests).

``make_site(root)`` records four toy passes of corridor C1 (40 frames each,
:mod:`toy_passes`), trains a 64-word SF_GABOR vocabulary on two of them and
saves two real ONNX encoders: ``ha`` (sparse rows) and ``vlad`` (dense rows).
``dump(path)`` is the canonical content of an index file: every row of every
table, without the columns that record timing or database ids.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from pathlib import Path

from toy_passes import strip, write_pass

REPO = Path(__file__).resolve().parent.parent


def make_site(root: Path) -> dict:
    from edge.graphs.build import build_model, save_model
    from edge.vocab import train_vocabulary

    root.mkdir(parents=True, exist_ok=True)
    texture = strip(13.0, 5)
    passes = [write_pass(root / "passes", texture, k) for k in (1, 2, 3, 4)]
    vocab = train_vocabulary(passes[:2], "sf_gabor", k=64, frames_per_pass=20,
                             descriptors_per_frame=60, engine="graph", show_progress=False)
    models = {"ha": root / "sf_gabor_ha64.onnx", "vlad": root / "sf_gabor_vlad64.onnx"}
    for encoding, path in models.items():
        save_model(build_model("sf_gabor", encoding, vocab), path)
    # the same pass_id as passes[1] (C1_P02), recorded again: other frames
    other = write_pass(root / "again", strip(13.0, 6), 2)
    return {"root": root, "passes": passes, "models": models, "other_p02": other}


def dump(path: Path) -> dict:
    """Every row of the index at ``path`` in a canonical order, timing and ids left out."""
    conn = sqlite3.connect(path)
    try:
        out = {
            "meta": conn.execute(
                "SELECT key, value FROM meta WHERE key NOT IN ('created_wall', 'catalog_sha256') "
                "ORDER BY key").fetchall(),
            "routes": conn.execute("SELECT * FROM routes ORDER BY route").fetchall(),
            "models": conn.execute("SELECT * FROM models ORDER BY sha256").fetchall(),
            "passes": conn.execute("SELECT * FROM passes ORDER BY pass_id").fetchall(),
            "frames": conn.execute(
                "SELECT pass_id, idx, t_mono, t_wall, position_m, device_profile FROM frames "
                "ORDER BY pass_id, idx").fetchall(),
            "encodings": conn.execute(
                "SELECT f.pass_id, f.idx, e.model_sha256, e.kind, e.nnz, e.words, e.counts, "
                "e.vector FROM encodings e JOIN frames f ON f.id = e.frame_id "
                "ORDER BY f.pass_id, f.idx, e.model_sha256").fetchall(),
            "markers": conn.execute(
                "SELECT pass_id, model_sha256, n_frames, checksum FROM indexed_passes "
                "ORDER BY pass_id, model_sha256").fetchall(),
            "orphans": conn.execute(
                "SELECT count(*) FROM encodings WHERE frame_id NOT IN (SELECT id FROM frames)"
            ).fetchall(),
        }
    finally:
        conn.close()
    return out


def edge_command(*args) -> list[str]:
    """``python -m edge ARGS`` as a subprocess argument list."""
    return [sys.executable, "-m", "edge", *map(str, args)]


def run_edge(*args, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(edge_command(*args), cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)
