"""Place recognition between two image sequences with frame correspondence (e.g. Nordland).

Sequence A is the database, B the queries; frame ``i`` of B shows the place
of frame ``i`` of A (identity correspondence, :mod:`edge.importers.sequence`).
Both are imported once as passes under ``OUT/sequences``.  Per row, the
vocabulary is trained on A's descriptor samples only (B is never seen), both
sequences are encoded with it, B's frames are scored against all of A's, and
the literature's metrics are computed (:mod:`edge.evaluate.placerec`):
recall@1 and recall@5 within ``+-tolerance`` frames, and the area under the
precision-recall curve of best-match claims.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from edge.errors import EvaluationError
from edge.evaluate import cache
from edge.evaluate.config import Preset, Row
from edge.evaluate.dataset import PassInfo, list_passes
from edge.evaluate.features import encoding_path, sample_path
from edge.evaluate.kernels import kernel
from edge.evaluate.pipeline import encode_job, method_status, sample_job, task_key
from edge.evaluate.placerec import pr_auc, recall_at_k
from edge.evaluate.vocabularies import train, vocab_ref


def import_sequences(dir_a: Path, dir_b: Path, out: Path) -> tuple[PassInfo, PassInfo]:
    """Import both folders as passes (once) and return ``(database, queries)``."""
    from edge.importers.sequence import import_sequence

    target = Path(out) / "sequences"
    infos = []
    for tag, folder in (("A", dir_a), ("B", dir_b)):
        if not Path(folder).is_dir():
            raise EvaluationError(f"sequence folder {folder} does not exist; give a folder of images")
        pid = f"{tag}_{Path(folder).resolve().name}"
        path = target / pid / f"{pid}.pass"
        if not (path / "pass.sqlite").is_file():
            import_sequence(folder, path.parent, route="sequence", pass_id=pid)
        infos.append(list_passes(path.parent)[0])
    a, b = infos
    if a.n_frames != b.n_frames:
        raise EvaluationError(
            f"sequences have {a.n_frames} and {b.n_frames} frames; identity correspondence needs "
            "the same number of frames in both (trim the longer one)"
        )
    return a, b


def evaluate_sequences(
    dir_a: Path, dir_b: Path, out: Path, rows: list[Row], preset: Preset, jobs: int = 1,
    seed: int = 0, tolerance: int = 2, backend: str = "graph", scheduler: str | None = None,
) -> Path:
    """Run every row on the pair; writes and returns ``out/sequence_results.json``.

    Samples and encodings are tasks of the batch engine (:mod:`edge.batch`)
    of ``jobs`` local workers or of ``scheduler``'s cluster.
    """
    from edge.batch import open_engine

    out = Path(out).resolve()
    with open_engine(jobs, scheduler, shared=out / "cache") as engine:
        return _sequences_on(engine, dir_a, dir_b, out, rows, preset, seed, tolerance, backend)


def _sequences_on(engine, dir_a: Path, dir_b: Path, out: Path, rows: list[Row], preset: Preset,
                  seed: int, tolerance: int, backend: str) -> Path:
    a, b = import_sequences(dir_a, dir_b, out)
    cdir = Path(out) / "cache"
    results = []
    for row in rows:
        why = method_status(row.method, backend)
        if why:
            results.append({"label": row.label, "status": why})
            continue
        if row.method == "random":
            K = kernel("random", np.zeros((b.n_frames, 1)), np.zeros((a.n_frames, 1)), seed=seed)
        else:
            refs = None
            if row.encoding in ("ha", "vlad"):
                spath = sample_path(cdir, a, row.method, preset.frames_per_pass,
                                    preset.descriptors_per_frame, seed, backend)
                smp = engine.map("samples", sample_job, [(cdir, a, row.method, preset, seed,
                                                          backend)], [task_key(spath)],
                                 desc=f"{row.label} samples", unit="pass")
                k = preset.k_ha if row.encoding == "ha" else preset.k_vlad
                ref = vocab_ref(cdir, "sequence", b.pass_id, row.method, row.encoding, k, smp,
                                preset.kmeans_iterations, seed)
                train(ref, row.method, "sequence", [a.pass_id], smp, k,
                      preset.kmeans_iterations, seed)
                refs = [ref]
            keys = [task_key(*[encoding_path(cdir, s, row.method, v, backend)
                               for v in (refs or [None])]) for s in (a, b)]
            enc_a, enc_b = engine.map("encodings", encode_job,
                                      [(cdir, a, row.method, refs, backend),
                                       (cdir, b, row.method, refs, backend)], keys,
                                      desc=f"{row.label} encodings", unit="sequence")
            K = kernel(row.scoring, np.load(enc_b[0]), np.load(enc_a[0]))
        results.append({
            "label": row.label, "status": "ok", "queries": b.n_frames, "database": a.n_frames,
            "recall@1": recall_at_k(K, 1, tolerance=tolerance),
            "recall@5": recall_at_k(K, 5, tolerance=tolerance),
            "pr_auc": pr_auc(K, tolerance=tolerance),
        })
    meta = {"database": a.to_dict(), "queries": b.to_dict(), "tolerance": tolerance,
            "preset": preset.__dict__, "seed": seed}
    return cache.save_json(Path(out) / "sequence_results.json", {"meta": meta, "rows": results})


def write_sequence_report(results_path: Path, out: Path) -> Path:
    """``out/report.md`` with the place-recognition table."""
    res = json.loads(Path(results_path).read_text())
    m = res["meta"]
    lines = [
        "# edge evaluate: place recognition between two sequences",
        "",
        f"Database A: {m['database']['pass_id']} ({m['database']['n_frames']} frames); queries B: "
        f"{m['queries']['pass_id']} ({m['queries']['n_frames']} frames); identity "
        f"correspondence, a match is correct within +-{m['tolerance']} frames. Vocabularies "
        f"(HA-{m['preset']['k_ha']}, VLAD-{m['preset']['k_vlad']}) trained on A only.",
        "",
        "| Method | recall@1 | recall@5 | PR AUC |",
        "| --- | ---: | ---: | ---: |",
    ]
    for r in res["rows"]:
        if r["status"] != "ok":
            lines.append(f"| {r['label']} | not run: {r['status']} | | |")
        else:
            lines.append(f"| {r['label']} | {r['recall@1']:.3f} | {r['recall@5']:.3f} | "
                         f"{r['pr_auc']:.3f} |")
    from edge.atomic import write_text

    return write_text(Path(out) / "report.md", "\n".join(lines) + "\n")
